//! What a config section's validation returns, the upper bounds that several sections share,
//! and the first value a list repeats.

/// A section's verdict: `Err((field, problem))` names the exact dotted key (`sac.tau`) and what
/// is wrong with its value; the config layer adds where the value came from.
pub type FieldCheck = Result<(), (&'static str, String)>;

/// Upper bounds that keep a typo from passing as a setting (a learning rate of 3 instead of
/// 3e-4) or from asking for more memory than any machine has.
pub const MAX_LEARNING_RATE: f64 = 1.0;
pub const MAX_TEMPERATURE: f64 = 100.0;
pub const MAX_LOSS_WEIGHT: f64 = 1000.0;
pub const MAX_BATCH_SIZE: usize = 65_536;
pub const MAX_WIDTH: usize = 8192;
pub const MAX_REPLAY_CAPACITY: usize = 50_000_000;

/// `Err` naming `field` unless `value` is in `(0, max]`.
pub fn in_open_closed(field: &'static str, value: f64, max: f64) -> FieldCheck {
    if value > 0.0 && value <= max {
        Ok(())
    } else {
        Err((field, format!("must be in (0, {max}], got {value}")))
    }
}

/// `Err` naming `field` unless `value` is at least 1.
pub fn at_least_one(field: &'static str, value: usize) -> FieldCheck {
    if value >= 1 { Ok(()) } else { Err((field, "must be at least 1".into())) }
}

/// The first value that appears twice.
pub fn repeated<T: PartialEq>(values: &[T]) -> Option<&T> {
    values.iter().enumerate().find(|(i, v)| values[..*i].contains(v)).map(|(_, v)| v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_helpers_name_the_field_and_reject_nan() {
        assert!(in_open_closed("a.b", 0.5, 1.0).is_ok());
        assert!(in_open_closed("a.b", 1.0, 1.0).is_ok());
        assert_eq!(
            in_open_closed("a.b", 0.0, 1.0),
            Err(("a.b", "must be in (0, 1], got 0".into()))
        );
        assert!(in_open_closed("a.b", f64::NAN, 1.0).is_err());
        assert!(at_least_one("c", 1).is_ok());
        assert_eq!(at_least_one("c", 0), Err(("c", "must be at least 1".into())));
    }
}
