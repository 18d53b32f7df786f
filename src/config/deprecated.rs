//! Keys that moved or went away, still read from old config files and from the configs that
//! recorded runs carry. Each is rewritten (or dropped) before the text is deserialised, with a
//! one-line notice naming the key, its file and what replaces it.

use super::ConfigError;

/// What became of a key.
enum Change {
    /// The value now lives under another key.
    Moved { to: &'static str },
    /// The key is gone; `only` is the one value it could usefully hold, which is what the
    /// code now does. Any other value is refused, since the file asked for something pact no
    /// longer does.
    Removed { only: i64, why: &'static str },
}

/// Old dotted key -> what became of it.
const CHANGES: &[(&str, Change)] = &[
    (
        "pact.progress.image_feature_dim",
        Change::Removed {
            only: 0,
            why: "a state progress model reads no image features; a pixel one takes them from its encoder",
        },
    ),
    ("sac.policy_average_rate", Change::Moved { to: "extensions.policy_average_rate" }),
    ("sac.grasp_epsilon", Change::Moved { to: "extensions.grasp_epsilon" }),
    ("training.evaluate_online_policy", Change::Moved { to: "extensions.evaluate_online_policy" }),
    ("training.takeover_penalty", Change::Moved { to: "extensions.takeover_penalty" }),
    (
        "pact.gripper_preference_weight",
        Change::Moved { to: "extensions.gripper_preference_weight" },
    ),
    (
        "pact.gripper_preference_margin",
        Change::Moved { to: "extensions.gripper_preference_margin" },
    ),
];

/// The three switches `pact.algo` replaced, in their table, each `true` where a file left it out.
const SWITCHES: [&str; 3] = ["critic_correction", "preference_loss", "preference_repulsion"];

/// Rewrites `table` (one layer of config text, from `origin`) to today's keys.
pub(super) fn upgrade(table: &mut toml::Table, origin: &str) -> Result<(), ConfigError> {
    upgrade_switches(table, origin)?;
    for (old, change) in CHANGES {
        let Some(value) = take(table, old) else { continue };
        match change {
            Change::Moved { to } => {
                if get(table, to).is_some() {
                    return Err(ConfigError::Invalid {
                        origin: origin.to_string(),
                        field: old,
                        problem: format!(
                            "is the old spelling of `{to}`, which the file also sets: keep one"
                        ),
                    });
                }
                tracing::warn!("config {origin}: `{old}` is deprecated; read as `{to}`");
                put(table, to, value);
            }
            Change::Removed { only, why } => {
                if value.as_integer() != Some(*only) {
                    return Err(ConfigError::Invalid {
                        origin: origin.to_string(),
                        field: old,
                        problem: format!(
                            "was removed ({why}); only {only} was ever valid, got {value}"
                        ),
                    });
                }
                tracing::warn!("config {origin}: `{old}` is deprecated and ignored ({why})");
            }
        }
    }
    Ok(())
}

/// `pact.critic_correction`, `pact.preference_loss` and `pact.preference_repulsion` read as
/// the `pact.algo` they describe.
fn upgrade_switches(table: &mut toml::Table, origin: &str) -> Result<(), ConfigError> {
    let invalid = |field: &'static str, problem: String| ConfigError::Invalid {
        origin: origin.to_string(),
        field,
        problem,
    };
    let Some(pact) = table.get_mut("pact").and_then(toml::Value::as_table_mut) else {
        return Ok(());
    };
    if !SWITCHES.iter().any(|key| pact.contains_key(*key)) {
        return Ok(());
    }
    if pact.contains_key("algo") {
        return Err(invalid("pact.algo", "is set beside the old switches (critic_correction, preference_loss, preference_repulsion), which it replaced: keep `algo`".into()));
    }
    let mut on = [true; 3];
    for (key, value) in SWITCHES.iter().zip(&mut on) {
        if let Some(given) = pact.remove(*key) {
            *value = given.as_bool().ok_or_else(|| {
                invalid(
                    "pact.algo",
                    format!("the old switch `pact.{key}` must be true or false, got {given}"),
                )
            })?;
        }
    }
    let algo = crate::pact::Algo::from_switches(on[0], on[1], on[2]).ok_or_else(|| {
        invalid("pact.algo", "the old switches ask for the critic correction with behaviour cloning (no repulsion), which no algorithm is".into())
    })?;
    tracing::warn!(
        "config {origin}: `pact.critic_correction`, `pact.preference_loss` and `pact.preference_repulsion` are deprecated; read as `pact.algo = \"{algo}\"`"
    );
    pact.insert("algo".into(), toml::Value::String(algo.name().into()));
    Ok(())
}

fn split(key: &str) -> (Vec<&str>, &str) {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().expect("a key has a name");
    (parts, last)
}

fn table_at<'a>(
    table: &'a mut toml::Table,
    path: &[&str],
    create: bool,
) -> Option<&'a mut toml::Table> {
    let mut here = table;
    for part in path {
        if create && !here.contains_key(*part) {
            here.insert(part.to_string(), toml::Value::Table(toml::Table::new()));
        }
        here = here.get_mut(*part)?.as_table_mut()?;
    }
    Some(here)
}

fn take(table: &mut toml::Table, key: &str) -> Option<toml::Value> {
    let (path, last) = split(key);
    table_at(table, &path, false)?.remove(last)
}

fn get<'a>(table: &'a mut toml::Table, key: &str) -> Option<&'a toml::Value> {
    let (path, last) = split(key);
    table_at(table, &path, false)?.get(last)
}

fn put(table: &mut toml::Table, key: &str, value: toml::Value) {
    let (path, last) = split(key);
    if let Some(here) = table_at(table, &path, true) {
        here.insert(last.to_string(), value);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> toml::Table {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn a_removed_key_at_its_only_value_is_dropped_and_any_other_refused() {
        let mut t = table("[pact.progress]\nimage_feature_dim = 0\ntrain_steps = 5\n");
        upgrade(&mut t, "old.toml").unwrap();
        assert_eq!(t, table("[pact.progress]\ntrain_steps = 5\n"));
        let err = upgrade(&mut table("[pact.progress]\nimage_feature_dim = 8\n"), "old.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("old.toml")
                && err.contains("pact.progress.image_feature_dim")
                && err.contains("got 8"),
            "{err}"
        );
    }

    #[test]
    fn a_moved_key_is_read_at_its_new_place_unless_both_are_set() {
        let mut t = table("[sac]\ngamma = 0.9\npolicy_average_rate = 0.01\n");
        upgrade(&mut t, "old.toml").unwrap();
        assert_eq!(t, table("[sac]\ngamma = 0.9\n[extensions]\npolicy_average_rate = 0.01\n"));
        let mut both =
            table("[sac]\npolicy_average_rate = 0.01\n[extensions]\npolicy_average_rate = 0.02\n");
        let err = upgrade(&mut both, "old.toml").unwrap_err().to_string();
        assert!(err.contains("sac.policy_average_rate") && err.contains("keep one"), "{err}");
    }

    #[test]
    fn the_old_switches_read_as_the_algorithm_they_name() {
        let read = |text: &str| {
            let mut t = table(text);
            upgrade(&mut t, "old.toml").map(|()| t["pact"]["algo"].as_str().unwrap().to_string())
        };
        assert_eq!(
            read("[pact]\ncritic_correction = false\npreference_loss = false\n").unwrap(),
            "hil-serl"
        );
        assert_eq!(read("[pact]\ncritic_correction = false\n").unwrap(), "pact-no-correction");
        assert_eq!(read("[pact]\npreference_loss = false\n").unwrap(), "pact-no-preference");
        assert_eq!(
            read("[pact]\ncritic_correction = false\npreference_repulsion = false\n").unwrap(),
            "hil-serl-bc"
        );
        assert_eq!(read("[pact]\ncritic_correction = true\npreference_loss = true\npreference_repulsion = true\n").unwrap(), "pact");
        let err = read("[pact]\npreference_repulsion = false\n").unwrap_err().to_string();
        assert!(err.contains("old.toml") && err.contains("no algorithm"), "{err}");
        let err =
            read("[pact]\nalgo = \"pact\"\npreference_loss = false\n").unwrap_err().to_string();
        assert!(err.contains("keep `algo`"), "{err}");
        let mut untouched = table("[pact]\nalgo = \"hil-serl\"\n");
        upgrade(&mut untouched, "new.toml").unwrap();
        assert_eq!(untouched, table("[pact]\nalgo = \"hil-serl\"\n"));
    }

    #[test]
    fn the_helpers_move_a_value_between_tables() {
        let mut t = table("[a]\nb = 1\n");
        let value = take(&mut t, "a.b").unwrap();
        put(&mut t, "c.d.e", value);
        assert_eq!(t, table("a = {}\n[c.d]\ne = 1\n"));
        assert_eq!(get(&mut t, "c.d.e"), Some(&toml::Value::Integer(1)));
        assert!(take(&mut t, "x.y").is_none());
    }
}
