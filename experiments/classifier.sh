#!/usr/bin/env bash
# Success classifiers for the five tasks in simulation, with the defaults of [classifier]:
# each trained on classifier.episodes expert demonstrations and classifier.rollouts random-
# policy rollouts, each held classifier.hold_steps_after_success steps past its first success
# (threshold chosen on the last 30% of them for precision >= classifier.min_precision), then
# measured against the task's rule on 50 demonstrations and 25 rollouts from seeds its
# training never drew. Resumable: a task whose results exist is skipped.
# Usage: [CONFIG=FILE] experiments/classifier.sh [OUT_DIR] [TASK ...]  (CONFIG: a config file
# layered over each task's, for training and evaluation alike; models go to
# runs/classifier-<OUT_DIR's name>-<task>).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-docs/results/classifier}"
shift || true
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(press insertion pick pick-place assembly)
pact=target/release/pact
config=()
[ -n "${CONFIG:-}" ] && config=(--config "$CONFIG")
[ -x "$pact" ] || cargo build --release
mkdir -p "$out"
for task in "${tasks[@]}"; do
    result="$out/$task.txt"
    [ -s "$result" ] && { echo "$task: done ($result)"; continue; }
    model="runs/classifier-$task"
    [ -n "${CONFIG:-}" ] && model="runs/classifier-$(basename "$out")-$task"
    # A training that reaches no threshold is a result too: its error is kept.
    {
        echo "\$ pact classifier train --task $task ${config[*]} --out $model --force"
        if "$pact" classifier train --task "$task" "${config[@]}" --out "$model" --force; then
            echo "\$ pact classifier eval --model $model --task $task ${config[*]} --episodes 50 --rollouts 25"
            "$pact" classifier eval --model "$model" --task "$task" "${config[@]}" --episodes 50 --rollouts 25
        fi
    } > "$result.partial" 2>&1
    mv "$result.partial" "$result"
    echo "$task: $(tail -1 "$result")"
done
