//! Helpers every layer may use: the process's Ctrl-C / SIGTERM flag, the wording of counts, the
//! embedded config defaults, what a config section's validation returns (and the first value a
//! list repeats), and bounded reads of
//! the files a user names.

pub mod bounded;
pub mod defaults;
pub mod interrupt;
pub mod plural;
pub mod validate;
