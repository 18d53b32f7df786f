//! `pact report --sweep KEY=V1,V2,...`: one grid per value of a config key, side by side.
//!
//! Each value gets its own directory `OUT/<KEY>=<V>/` holding the value's config overlay
//! (`sweep.toml`: the grid's config, if any, with the key set) and the ordinary grid's runs and
//! report; `OUT/report.md` sets the values' verdicts on every claim next to each other.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use crate::report::Results;

/// A config key and the values to run it at, as given.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    /// Dotted, as in a config file's tables: `operator.watcher.notice_delay_s`.
    pub key: String,
    /// Each as TOML would read it on the right of `=`; a bare word that is not TOML (`watcher`)
    /// is a string.
    pub values: Vec<String>,
}

impl Sweep {
    /// Parses `KEY=V1,V2,...`: a dotted key of letters, digits and `_`, and at least two
    /// distinct values of letters, digits and `. _ + -` (each value names a directory).
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let Some((key, values)) = text.split_once('=') else {
            bail!(
                "--sweep {text:?}: expected KEY=V1,V2,... (e.g. operator.watcher.notice_delay_s=0.3,1,2)"
            );
        };
        let key = key.trim();
        let word =
            |w: &str| !w.is_empty() && w.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !key.split('.').all(word) {
            bail!(
                "--sweep {text:?}: the key {key:?} is not a dotted config key (letters, digits, _)"
            );
        }
        let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).collect();
        for v in &values {
            if v.is_empty() || !v.chars().all(|c| c.is_ascii_alphanumeric() || "._+-".contains(c)) {
                bail!(
                    "--sweep {text:?}: the value {v:?} must be letters, digits and . _ + - (it names a directory)"
                );
            }
        }
        let mut distinct = values.clone();
        distinct.sort();
        distinct.dedup();
        if distinct.len() != values.len() || values.len() < 2 {
            bail!("--sweep {text:?}: give at least two distinct values");
        }
        Ok(Self { key: key.to_string(), values })
    }

    /// The directory of `value`'s grid under `out`.
    pub fn dir(&self, out: &Path, value: &str) -> PathBuf {
        out.join(format!("{}={value}", self.key))
    }

    /// `base` (a config file's text, or empty) with the key set to `value`.
    pub fn overlay(&self, base: &str, value: &str) -> anyhow::Result<String> {
        let mut table: toml::Table = toml::from_str(base).context("the grid's config")?;
        let parsed = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        let mut path: Vec<&str> = self.key.split('.').collect();
        let leaf = path.pop().expect("a key has at least one part");
        let mut at = &mut table;
        for part in path {
            let entry = at
                .entry(part.to_string())
                .or_insert_with(|| toml::Value::Table(Default::default()));
            at = match entry {
                toml::Value::Table(t) => t,
                _ => bail!("--sweep {}: `{part}` is a value in the config, not a table", self.key),
            };
        }
        at.insert(leaf.to_string(), parsed);
        let header =
            format!("# pact report --sweep {}: the grid at {} = {value}.\n", self.key, self.key);
        Ok(header + &toml::to_string(&table).context("writing the sweep's overlay")?)
    }
}

/// `OUT/report.md` of a sweep: every claim's verdict and estimate at each value, in a row.
pub fn side_by_side(sweep: &Sweep, results: &[(String, Results)], command: &str) -> String {
    let mut md = format!(
        "# PACT reproduction: the grid swept over `{}`\n\n`{command}`\n\nOne full grid per value; each has its own report (`{}=<value>/report.md`) with every table and figure. A verdict reads as in those reports: **holds** when the paired difference's 95% interval lies wholly on the claimed side and p_perm < 0.05, **reversed** when both say the other side (with n seeds p_perm cannot go below 2 / 2^n, so fewer than 6 seeds never show a claim).\n\n",
        sweep.key, sweep.key
    );
    let values: Vec<&str> = results.iter().map(|(v, _)| v.as_str()).collect();
    let _ = writeln!(
        md,
        "| table | task | claim | {} |\n|---|---|---|{}",
        values.iter().map(|v| format!("{} = {v}", sweep.key)).collect::<Vec<_>>().join(" | "),
        "---|".repeat(values.len())
    );
    // Claims in the order of their first appearance over the values.
    let mut rows: Vec<(&str, &str, &str)> = Vec::new();
    for (_, r) in results {
        for c in &r.claims {
            let row = (c.table, c.task.as_str(), c.claim.as_str());
            if !rows.contains(&row) {
                rows.push(row);
            }
        }
    }
    for (table, task, claim) in rows {
        let cells: Vec<String> = results
            .iter()
            .map(|(_, r)| {
                r.claims
                    .iter()
                    .find(|c| c.table == table && c.task == task && c.claim == claim)
                    .map_or("–".to_string(), |c| {
                        format!("**{}** {} (p {:.3})", c.verdict.as_str(), c.evidence, c.p_value)
                    })
            })
            .collect();
        let _ = writeln!(md, "| {table} | {task} | {claim} | {} |", cells.join(" | "));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sweep_is_a_dotted_key_and_two_or_more_values() {
        let s = Sweep::parse("operator.watcher.notice_delay_s=0.3,1,2").unwrap();
        assert_eq!(s.key, "operator.watcher.notice_delay_s");
        assert_eq!(s.values, ["0.3", "1", "2"]);
        assert_eq!(
            s.dir(Path::new("out"), "0.3"),
            Path::new("out/operator.watcher.notice_delay_s=0.3")
        );
        for (bad, says) in [
            ("notice_delay_s", "expected KEY=V1,V2"),
            ("=1,2", "not a dotted config key"),
            ("a..b=1,2", "not a dotted config key"),
            ("a.b=1", "at least two distinct values"),
            ("a.b=1,1", "at least two distinct values"),
            ("a.b=1,,2", "the value \"\""),
            ("a.b=1,../x", "names a directory"),
        ] {
            let err = Sweep::parse(bad).unwrap_err().to_string();
            assert!(err.contains(says), "{bad}: {err}");
        }
    }

    #[test]
    fn the_overlay_sets_the_key_over_the_grids_config() {
        let s = Sweep::parse("operator.watcher.notice_delay_s=0.3,1").unwrap();
        let base = "[training]\neval_episodes = 2\n[operator]\nprofile = \"watcher\"\n";
        let text = s.overlay(base, "0.3").unwrap();
        let table: toml::Table = toml::from_str(&text).unwrap();
        assert_eq!(table["training"]["eval_episodes"].as_integer(), Some(2), "kept");
        assert_eq!(table["operator"]["profile"].as_str(), Some("watcher"), "kept");
        assert_eq!(table["operator"]["watcher"]["notice_delay_s"].as_float(), Some(0.3));
        // An integer stays an integer, a bare word is a string, an existing value is replaced.
        let algo = Sweep::parse("operator.profile=expert,watcher").unwrap();
        let text = algo.overlay(base, "expert").unwrap();
        assert!(text.contains("profile = \"expert\"") && !text.contains("\"watcher\""), "{text}");
        let steps = Sweep::parse("operator.stall_window_steps=5,10").unwrap();
        let table: toml::Table = toml::from_str(&steps.overlay("", "5").unwrap()).unwrap();
        assert_eq!(table["operator"]["stall_window_steps"].as_integer(), Some(5));
        // A key that runs through a value is refused, naming it.
        let through = Sweep::parse("training.eval_episodes.x=1,2").unwrap();
        let err = through.overlay(base, "1").unwrap_err().to_string();
        assert!(err.contains("`eval_episodes` is a value"), "{err}");
        // A malformed base config is named.
        assert!(s.overlay("[training", "1").unwrap_err().to_string().contains("the grid's config"));
    }

    #[test]
    fn side_by_side_sets_each_claim_in_one_row() {
        use crate::report::Claim;
        use crate::report::tables::Verdict;
        let claim = |task: &str, verdict, evidence: &str| Claim {
            table: "Table 1",
            task: task.into(),
            claim: "PACT wins".into(),
            verdict,
            evidence: evidence.into(),
            p_value: 0.01,
        };
        let results = |claims| Results {
            command: "c".into(),
            eval_episodes: "50".into(),
            sources: Vec::new(),
            tasks: Vec::new(),
            claims,
        };
        let s = Sweep::parse("operator.watcher.notice_delay_s=0.3,1").unwrap();
        let md = side_by_side(
            &s,
            &[
                ("0.3".into(), results(vec![claim("pick", Verdict::Holds, "5.0 [1.0, 9.0]")])),
                (
                    "1".into(),
                    results(vec![
                        claim("pick", Verdict::NotShown, "1.0 [-2.0, 4.0]"),
                        claim("insertion", Verdict::Reversed, "-3.0 [-5.0, -1.0]"),
                    ]),
                ),
            ],
            "pact report --sweep operator.watcher.notice_delay_s=0.3,1",
        );
        assert!(md.contains("| table | task | claim | operator.watcher.notice_delay_s = 0.3 | operator.watcher.notice_delay_s = 1 |"), "{md}");
        assert!(md.contains("| Table 1 | pick | PACT wins | **holds** 5.0 [1.0, 9.0] (p 0.010) | **not shown** 1.0 [-2.0, 4.0] (p 0.010) |"), "{md}");
        assert!(
            md.contains(
                "| Table 1 | insertion | PACT wins | – | **reversed** -3.0 [-5.0, -1.0] (p 0.010) |"
            ),
            "{md}"
        );
    }
}
