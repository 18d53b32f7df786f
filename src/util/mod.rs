//! Helpers every layer may use: the process's Ctrl-C / SIGTERM flag, the wording of counts, the
//! embedded config defaults, what a config section's validation returns (and the first value a
//! list repeats), bounded reads of the files a user names, and the source revision of the build.

/// The git commit this build's sources are, with `+changes` where they differ from it, or
/// `unknown` outside a git checkout (found by `build.rs`). Every run's `report.json` records it,
/// and a report says which sources its runs were trained by.
pub const SOURCE_REVISION: &str = env!("PACT_SOURCE_REVISION");

/// What `pact --version` prints: the crate's version and [`SOURCE_REVISION`].
pub const LONG_VERSION: &str =
    concat!(env!("CARGO_PKG_VERSION"), " (", env!("PACT_SOURCE_REVISION"), ")");

pub mod bounded;
pub mod defaults;
pub mod interrupt;
pub mod plural;
pub mod validate;
