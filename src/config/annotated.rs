//! The resolved configuration as commented TOML (`pact config show`): the shared defaults
//! file and the task's own file give the layout and every comment, the resolved config gives
//! every value, and a value that differs from the shared default says which layer set it.
//!
//! Invariant (tested): the output parses back to the config it shows.

use std::collections::BTreeSet;
use std::fmt::Write as _;

use super::Config;
use crate::task::TaskName;

/// The shared defaults, with the comments that document every field.
const DEFAULTS: (&str, &str) =
    ("configs/defaults.toml", include_str!("../../configs/defaults.toml"));

/// `config` as commented TOML. `user` is the user's file (its name and text) when one was
/// given: a value it sets is marked as its.
pub fn annotated_toml(config: &Config, user: Option<(&str, &str)>) -> String {
    let resolved = toml::Table::try_from(config).expect("Config always serialises");
    let (task_origin, task_text) = config.task.embedded_config();
    let layers: Vec<(&str, toml::Table)> = [Some((task_origin, task_text)), user]
        .into_iter()
        .flatten()
        .filter_map(|(origin, text)| Some((origin, toml::from_str(text).ok()?)))
        .collect();
    // The last layer that gives `path` the value it has; none: the command line did.
    let setter = |path: &[String], value: &toml::Value| {
        layers
            .iter()
            .rev()
            .find(|(_, table)| lookup(table, path) == Some(value))
            .map_or("the command line", |(origin, _)| origin)
    };
    let template = template(task_text);
    let sections = shown_sections(&template);
    let mut out = format!(
        "# The resolved configuration of task {} (`pact config show`). Layers, later over earlier: {}, {task_origin}{}.\n# A value that differs from the shared default names the layer that set it.\n\n",
        config.task,
        DEFAULTS.0,
        user.map(|(origin, _)| format!(", {origin}")).unwrap_or_default()
    );
    let mut section: Vec<String> = Vec::new();
    let mut shown: BTreeSet<Vec<String>> = BTreeSet::new();
    // What the files leave out of a section, at its end, so nothing set is hidden.
    let finish_section = |section: &[String], shown: &BTreeSet<Vec<String>>, out: &mut String| {
        let Some(table) = (if section.is_empty() {
            Some(&resolved)
        } else {
            lookup(&resolved, section).and_then(toml::Value::as_table)
        }) else {
            return;
        };
        for (key, value) in table {
            let path: Vec<String> = section.iter().cloned().chain([key.clone()]).collect();
            if !value.is_table() && !shown.contains(&path) {
                let _ = writeln!(
                    out,
                    "{key} = {value}  # set by {}; not in the shared defaults",
                    setter(&path, value)
                );
            }
        }
        for (key, value) in table {
            let path: Vec<String> = section.iter().cloned().chain([key.clone()]).collect();
            if let Some(sub) = value.as_table()
                && !sections.contains(&path)
                && !sub.is_empty()
                && !(section.is_empty() && TaskName::ALL.iter().any(|t| t.config_table() == key))
            {
                let _ = writeln!(
                    out,
                    "\n# Set by {}; not in the shared defaults:\n[{}]",
                    setter(&path, value),
                    path.join(".")
                );
                let _ = write!(out, "{}", toml::to_string(sub).expect("a config table serialises"));
            }
        }
    };
    for line in template.lines() {
        let trimmed = line.trim();
        if let Some(header) = trimmed.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
            finish_section(&section, &shown, &mut out);
            section = header.split('.').map(|k| k.trim().to_string()).collect();
            out.push_str(line);
            out.push('\n');
            continue;
        }
        let Some((key, default)) = key_value(trimmed) else {
            out.push_str(line);
            out.push('\n');
            continue;
        };
        let path: Vec<String> = section.iter().cloned().chain([key.clone()]).collect();
        match lookup(&resolved, &path) {
            Some(value) => {
                let _ = write!(out, "{key} = {value}");
                if Some(value) != default.as_ref() {
                    let default = default.map_or_else(|| "none".to_string(), |d| d.to_string());
                    let _ = write!(
                        out,
                        "  # set by {}; shared default {default}",
                        setter(&path, value)
                    );
                }
                out.push('\n');
            }
            None => {
                let _ = writeln!(out, "# {key}: not set");
            }
        }
        shown.insert(path);
    }
    finish_section(&section, &shown, &mut out);
    out
}

/// The defaults file, then the sections of the task's own file that the defaults lack (the
/// task's table and its sub-tables), with their comments.
fn template(task_text: &str) -> String {
    let mut text = DEFAULTS.1.trim_end().to_string();
    text.push_str("\n\n");
    let mut keep = false;
    let mut pending = String::new();
    for line in task_text.lines() {
        let trimmed = line.trim();
        if let Some(header) = trimmed.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
            keep = header
                .split('.')
                .next()
                .is_some_and(|root| !DEFAULTS.1.contains(&format!("[{root}]")));
        }
        if trimmed.starts_with('#') || trimmed.is_empty() {
            // A comment block belongs to what follows it.
            pending.push_str(line);
            pending.push('\n');
            continue;
        }
        if keep {
            text.push_str(&pending);
            text.push_str(line);
            text.push('\n');
        }
        pending.clear();
    }
    text
}

/// The table paths the template has a header for.
fn shown_sections(template: &str) -> BTreeSet<Vec<String>> {
    let mut sections: BTreeSet<Vec<String>> = template
        .lines()
        .filter_map(|l| l.trim().strip_prefix('[').and_then(|h| h.strip_suffix(']')))
        .map(|h| h.split('.').map(|k| k.trim().to_string()).collect())
        .collect();
    sections.insert(Vec::new());
    sections
}

/// `key = value` of a TOML line, with the value parsed (None when it does not parse alone).
fn key_value(line: &str) -> Option<(String, Option<toml::Value>)> {
    if line.starts_with('#') || !line.contains('=') {
        return None;
    }
    let key = line.split('=').next()?.trim();
    if key.is_empty() || !key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
        return None;
    }
    let value = toml::from_str::<toml::Table>(line).ok().and_then(|mut t| t.remove(key));
    Some((key.to_string(), value))
}

fn lookup<'a>(table: &'a toml::Table, path: &[String]) -> Option<&'a toml::Value> {
    let (last, tables) = path.split_last()?;
    let mut current = table;
    for key in tables {
        current = current.get(key)?.as_table()?;
    }
    current.get(last)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shown_config_parses_back_to_itself_for_every_task() {
        for task in TaskName::ALL {
            let config = Config::for_task(task).unwrap();
            let text = annotated_toml(&config, None);
            let back = Config::from_toml_str(&text, "shown")
                .unwrap_or_else(|e| panic!("{task}: {e}\n{text}"));
            assert_eq!(back, config, "{task}");
            // The shared comments are kept, and the task's own table is there with its own.
            assert!(text.contains("# Discount gamma and target update rate tau."), "{task}");
            assert!(text.contains(&format!("task = \"{task}\"")), "{task}");
            // The defaults file spells out every field: only an option a task file sets is
            // shown as beyond it.
            for line in text.lines().filter(|l| l.contains("not in the shared defaults")) {
                assert!(line.starts_with("pixel_max_env_steps = "), "{task}: {line}");
            }
        }
        let pick = annotated_toml(&Config::for_task(TaskName::Pick).unwrap(), None);
        assert!(pick.contains("[pick.start]") && pick.contains("# Episode horizon, env steps"));
        assert!(!pick.contains("[assembly]"), "only the task's own table is shown");
    }

    #[test]
    fn a_value_that_differs_from_the_default_names_its_layer() {
        let user = "task = \"pick\"\n[sac]\nbatch_size = 128\n";
        let config = Config::from_toml_str(user, "my.toml").unwrap();
        let text = annotated_toml(&config, Some(("my.toml", user)));
        let line = |key: &str| {
            text.lines().find(|l| l.starts_with(&format!("{key} ="))).unwrap().to_string()
        };
        assert_eq!(line("batch_size"), "batch_size = 128  # set by my.toml; shared default 256");
        assert_eq!(
            line("max_env_steps"),
            "max_env_steps = 30000  # set by configs/pick.toml (embedded); shared default 15000"
        );
        assert_eq!(line("gamma"), "gamma = 0.98");
        assert_eq!(Config::from_toml_str(&text, "shown").unwrap(), config);
        // A seed from the command line is no file's.
        let mut seeded = config.clone();
        seeded.seed = 7;
        assert!(
            annotated_toml(&seeded, Some(("my.toml", user)))
                .contains("seed = 7  # set by the command line; shared default 0")
        );
    }
}
