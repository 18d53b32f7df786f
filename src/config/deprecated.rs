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
const CHANGES: &[(&str, Change)] = &[(
    "pact.progress.image_feature_dim",
    Change::Removed {
        only: 0,
        why: "a state progress model reads no image features; a pixel one takes them from its encoder",
    },
)];

/// Rewrites `table` (one layer of config text, from `origin`) to today's keys.
pub(super) fn upgrade(table: &mut toml::Table, origin: &str) -> Result<(), ConfigError> {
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
    fn the_helpers_move_a_value_between_tables() {
        let mut t = table("[a]\nb = 1\n");
        let value = take(&mut t, "a.b").unwrap();
        put(&mut t, "c.d.e", value);
        assert_eq!(t, table("a = {}\n[c.d]\ne = 1\n"));
        assert_eq!(get(&mut t, "c.d.e"), Some(&toml::Value::Integer(1)));
        assert!(take(&mut t, "x.y").is_none());
    }
}
