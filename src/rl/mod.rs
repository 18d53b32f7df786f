//! Reinforcement learning without PACT: RLPD-style SAC with HIL-SERL's grasp critic, and the
//! replay buffers it samples from; the options beyond the paper, fenced (`extensions`).

pub mod extensions;
pub mod replay;
pub mod sac;
pub mod transitions;
