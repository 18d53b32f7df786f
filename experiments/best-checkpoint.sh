#!/usr/bin/env bash
# The end-of-training rule for best/ (the best periodic evaluation's checkpoint stays only
# where it beats the final checkpoint on fresh validation seeds), measured on finished runs
# trained before the rule: for each run under ROOT whose best came before its end, both
# checkpoints run EPISODES episodes on seeds no evaluation of the run drew (`pact eval --seed
# 100000+SEED`: the test stream of another master seed), the rule chooses, and the chosen
# checkpoint's score on the run's own test seeds (report.json) is set against the final one's
# and against always taking best/. Resumable: a run already in OUT is skipped.
# Usage: experiments/best-checkpoint.sh ROOT OUT.tsv [EPISODES]
set -euo pipefail
cd "$(dirname "$0")/.."
root="$1"
out="$2"
episodes="${3:-50}"
pact=target/release/pact
[ -x "$pact" ] || cargo build --release
[ -s "$out" ] || printf 'run\tbest_env_steps\tenv_steps\tbest_fresh\tfinal_fresh\tbest_test\tfinal_test\tchosen_test\n' > "$out"
# The success rate pact eval prints: "success rate 62.0% (31/50)" -> 0.62.
rate() { sed -n 's/.*success rate [0-9.]*% (\([0-9]*\)\/\([0-9]*\)).*/\1 \2/p' | awk '{ print $1 / $2 }'; }
find "$root" -name report.json -path '*seed*' | sort | while read -r report; do
    run="$(dirname "$report")"
    grep -q "^$run	" "$out" && continue
    best_steps="$(jq -r '.best_eval.env_steps // empty' "$report")"
    steps="$(jq -r '.env_steps' "$report")"
    # No best, or the best is the final checkpoint: nothing for the rule to choose.
    [ -n "$best_steps" ] && [ "$best_steps" -lt "$steps" ] || continue
    seed="$(jq -r '.seed' "$report")"
    fresh=$((100000 + seed))
    best_fresh="$("$pact" eval --checkpoint "$run/best" --episodes "$episodes" --seed "$fresh" | rate)"
    final_fresh="$("$pact" eval --checkpoint "$run/checkpoint" --episodes "$episodes" --seed "$fresh" | rate)"
    best_test="$(jq -r '.best_eval.test.success_rate' "$report")"
    final_test="$(jq -r '.final_eval.success_rate' "$report")"
    chosen="$(awk -v b="$best_fresh" -v f="$final_fresh" -v bt="$best_test" -v ft="$final_test" \
        'BEGIN { print (b > f) ? bt : ft }')"
    printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$run" "$best_steps" "$steps" "$best_fresh" \
        "$final_fresh" "$best_test" "$final_test" "$chosen" >> "$out"
done
# Summary: test-seed differences against the final checkpoint, in points.
awk -F'\t' 'NR > 1 {
    n++; rule = 100 * ($8 - $7); always = 100 * ($6 - $7);
    r += rule; a += always
    if (n == 1 || rule < rmin) rmin = rule; if (n == 1 || always < amin) amin = always
    kept += ($4 > $5)
} END {
    if (n == 0) { print "no run with a best before its end"; exit }
    printf "%d runs with a best before their end; the rule kept best/ in %d\n", n, kept;
    printf "test success minus the final checkpoint'"'"'s (points): the rule mean %+.1f (worst %+.1f), always best/ mean %+.1f (worst %+.1f)\n", r / n, rmin, a / n, amin
}' "$out"
