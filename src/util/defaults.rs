//! The one place every config default is written: `configs/defaults.toml` for the shared
//! sections and each task's `configs/<task>.toml` for its own, both compiled in. A section's
//! `Default` reads its table from there, and the config layers every file over the same text,
//! so no default is spelt twice.

use std::cell::RefCell;

use serde::de::DeserializeOwned;

/// `configs/defaults.toml`: its name in messages, and its text.
pub const SHARED: (&str, &str) =
    ("configs/defaults.toml", include_str!("../../configs/defaults.toml"));

thread_local! {
    /// The sections being read now, to name a file that lacks a key instead of recursing.
    static READING: RefCell<Vec<String>> = const { RefCell::new(Vec::new()) };
}

/// The table at dotted `path` of `file` (name, text), deserialised. The embedded files are
/// complete and parse (tested), so a failure here is a bug in them, named.
pub fn section<T: DeserializeOwned>(file: (&str, &str), path: &str) -> T {
    let (name, text) = file;
    let key = format!("{name} [{path}]");
    READING.with(|reading| {
        assert!(
            !reading.borrow().contains(&key),
            "{key} lacks a key: the embedded files hold every default"
        );
        reading.borrow_mut().push(key.clone());
    });
    let mut value = toml::Value::Table(
        toml::from_str(text).unwrap_or_else(|e| panic!("{name} does not parse: {e}")),
    );
    for part in path.split('.') {
        value = match value {
            toml::Value::Table(mut table) => {
                table.remove(part).unwrap_or_else(|| panic!("{name} has no [{path}]"))
            }
            _ => panic!("{name}: [{path}] is not a table"),
        };
    }
    let section = value.try_into().unwrap_or_else(|e| panic!("{key} does not parse: {e}"));
    READING.with(|reading| reading.borrow_mut().pop());
    section
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Inner {
        a: i64,
    }

    #[test]
    fn a_section_is_read_from_its_table() {
        let file = ("test.toml", "[outer.inner]\na = 3\n");
        assert_eq!(section::<Inner>(file, "outer.inner"), Inner { a: 3 });
    }

    #[test]
    #[should_panic(expected = "test.toml has no [outer.missing]")]
    fn a_missing_table_is_named() {
        section::<Inner>(("test.toml", "[outer.inner]\na = 3\n"), "outer.missing");
    }
}
