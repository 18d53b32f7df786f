//! Reinforcement learning without PACT: RLPD-style SAC with HIL-SERL's grasp critic, and the
//! replay buffers it samples from.

pub mod replay;
pub mod sac;
pub mod transitions;
