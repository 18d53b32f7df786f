//! Helpers every layer may use: the process's Ctrl-C / SIGTERM flag, the wording of counts, the
//! embedded config defaults, and what a config section's validation returns.

pub mod defaults;
pub mod interrupt;
pub mod plural;
pub mod validate;
