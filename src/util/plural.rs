//! Counts in what pact prints and logs: "1 episode", "3 episodes", "2 successes".

/// `n` and `noun`, plural unless n is 1 (the last word takes "s", or "es" after an "s"):
/// "1 env step", "480 env steps", "2 successes".
pub fn count<N: TryInto<u64>>(n: N, noun: &str) -> String {
    let n = n.try_into().unwrap_or(u64::MAX);
    match (n, noun.ends_with('s')) {
        (1, _) => format!("1 {noun}"),
        (_, true) => format!("{n} {noun}es"),
        (_, false) => format!("{n} {noun}s"),
    }
}

#[cfg(test)]
mod tests {
    use super::count;

    #[test]
    fn counts_are_plural_unless_one() {
        assert_eq!(count(1u32, "episode"), "1 episode");
        assert_eq!(count(0u32, "episode"), "0 episodes");
        assert_eq!(count(2u64, "success"), "2 successes");
        assert_eq!(count(1u64, "success"), "1 success");
        assert_eq!(count(1usize, "held-out seed"), "1 held-out seed");
        assert_eq!(count(480usize, "env step"), "480 env steps");
    }
}
