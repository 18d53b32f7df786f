//! Helpers every layer may use: the process's Ctrl-C / SIGTERM flag, the wording of counts, and
//! what a config section's validation returns.

pub mod interrupt;
pub mod plural;
pub mod validate;
