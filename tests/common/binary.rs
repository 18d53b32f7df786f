//! The `pact` binary as the end-to-end tests run it: a command in a directory, and everything
//! it printed. Shared by `tests/cli.rs`, `tests/person.rs` and `tests/training.rs` (included by
//! path; not a test target itself).

use std::path::Path;
use std::process::{Command, Output};

/// `pact ARGS` run in `cwd`, to its end.
pub fn pact(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("the binary runs")
}

/// Standard output then standard error, as text.
pub fn text(output: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}
