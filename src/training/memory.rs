//! What a training run will hold in memory, against what the machine has: checked before
//! anything is recorded or allocated, so a replay capacity the machine cannot hold is a clear
//! error at the start rather than an out-of-memory kill hours into a run (which loses the
//! episodes since the last checkpoint).
//!
//! The replay buffers grow as transitions arrive (flat `Vec` columns), so the estimate is
//! for both buffers full, with headroom for a `Vec`'s growth; the networks are counted with
//! their target copies and Adam's two moments.

use crate::config::Config;

/// Headroom on the replay estimate: a growing `Vec` may hold up to twice its length, and a
/// resume reads each buffer's JSON text beside the parsed buffer.
const REPLAY_HEADROOM: f64 = 1.5;
/// The share of the machine's available memory a run may plan to use.
const USABLE_FRACTION: f64 = 0.9;

/// Bytes one replay transition takes in its buffer's columns (see `replay::ReplayBuffer`):
/// state and next state, action and the policy's action as f32, and the bookkeeping (reward,
/// terminal and omega f32, episode and segment id u64, step u32, five one-byte flags).
pub fn replay_bytes_per_transition(state_dim: usize, action_dim: usize) -> u64 {
    (2 * 4 * state_dim + 2 * 4 * action_dim + 3 * 4 + 2 * 8 + 4 + 5) as u64
}

/// Parameters of an MLP `input -> hidden... -> output` (weights and biases; LayerNorm adds two
/// vectors per hidden layer).
fn mlp_parameters(input: usize, hidden: &[usize], output: usize) -> u64 {
    let mut widths = vec![input];
    widths.extend(hidden);
    widths.push(output);
    let linear: usize = widths.windows(2).map(|w| w[0] * w[1] + w[1]).sum();
    (linear + 2 * hidden.iter().sum::<usize>()) as u64
}

/// What a run of `config` on a state of `state_dim` and an action of `action_dim` plans to hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemoryPlan {
    /// Both replay buffers full (online and demo, `training.replay_capacity` each), with headroom.
    pub replay_bytes: u64,
    /// Actor, critic ensemble, grasp critic: parameters, target copies and Adam's moments.
    pub network_bytes: u64,
}

impl MemoryPlan {
    pub fn of(config: &Config, state_dim: usize, action_dim: usize) -> Self {
        let capacity = config.training.replay_capacity as u64;
        let replay = 2.0
            * capacity as f64
            * replay_bytes_per_transition(state_dim, action_dim) as f64
            * REPLAY_HEADROOM;
        let hidden = &config.sac.hidden_dims;
        let actor = mlp_parameters(state_dim, hidden, 2 * action_dim);
        let critics = config.sac.critic_ensemble_size as u64
            * mlp_parameters(state_dim + action_dim, hidden, 1);
        let grasp =
            if config.task.learned_gripper() { mlp_parameters(state_dim, hidden, 3) } else { 0 };
        // Online networks: value + two Adam moments; critics and grasp critic: a target copy.
        let floats = 3 * (actor + critics + grasp) + critics + grasp;
        Self { replay_bytes: replay as u64, network_bytes: 4 * floats }
    }

    pub fn total_bytes(&self) -> u64 {
        self.replay_bytes + self.network_bytes
    }

    /// Whether the plan fits in `available_bytes`: an error saying what to lower otherwise.
    pub fn check(&self, available_bytes: u64) -> Result<(), MemoryError> {
        let usable = (available_bytes as f64 * USABLE_FRACTION) as u64;
        if self.total_bytes() <= usable {
            return Ok(());
        }
        let field = if self.replay_bytes >= self.network_bytes {
            "training.replay_capacity"
        } else {
            "sac.hidden_dims"
        };
        Err(MemoryError::TooLarge {
            needed_bytes: self.total_bytes(),
            usable_bytes: usable,
            field,
            plan: *self,
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum MemoryError {
    #[error(
        "this run would need about {:.1} GiB (replay {:.1} GiB, networks {:.1} GiB) but the machine has {:.1} GiB to spare; lower {field}",
        gib(*needed_bytes), gib(plan.replay_bytes), gib(plan.network_bytes), gib(*usable_bytes)
    )]
    TooLarge { needed_bytes: u64, usable_bytes: u64, field: &'static str, plan: MemoryPlan },
}

fn gib(bytes: u64) -> f64 {
    bytes as f64 / (1u64 << 30) as f64
}

/// `MemAvailable` of a `/proc/meminfo` text, in bytes.
pub fn parse_mem_available(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let mut words = line.split_whitespace().skip(1);
    let value: u64 = words.next()?.parse().ok()?;
    match words.next() {
        Some("kB") => value.checked_mul(1024),
        _ => None,
    }
}

/// The memory the machine can give a new process now (Linux's `MemAvailable`); `None` where
/// it cannot be read (another OS), and then no check is made.
pub fn available_bytes() -> Option<u64> {
    parse_mem_available(&std::fs::read_to_string("/proc/meminfo").ok()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_transition_and_an_mlp_by_hand() {
        // state 3, action 2: 24 + 16 + 12 + 16 + 4 + 5 = 77 bytes.
        assert_eq!(replay_bytes_per_transition(3, 2), 77);
        // 3 -> 4 -> 1: (12 + 4) + (4 + 1) = 21, LayerNorm 2 * 4 = 8: 29.
        assert_eq!(mlp_parameters(3, &[4], 1), 29);
    }

    #[test]
    fn the_default_run_fits_and_a_huge_capacity_is_refused_naming_it() {
        let mut config = Config::default();
        let plan = MemoryPlan::of(&config, 28, 6);
        // 224 + 48 + 12 + 16 + 4 + 5 = 309 bytes; 200,000 x 2 buffers x 309 x 1.5 = 185 MB.
        assert_eq!(replay_bytes_per_transition(28, 6), 309);
        assert!(plan.replay_bytes > 180_000_000 && plan.replay_bytes < 190_000_000, "{plan:?}");
        plan.check(1 << 30).unwrap();
        config.training.replay_capacity = 50_000_000;
        let err = MemoryPlan::of(&config, 28, 6).check(24 << 30).unwrap_err().to_string();
        assert!(err.contains("training.replay_capacity") && err.contains("GiB"), "{err}");
        // Wide networks: the networks are what to lower.
        let mut wide = Config::default();
        wide.sac.hidden_dims = vec![8192, 8192];
        wide.sac.critic_ensemble_size = 16;
        let err = MemoryPlan::of(&wide, 28, 6).check(4 << 30).unwrap_err().to_string();
        assert!(err.contains("sac.hidden_dims"), "{err}");
    }

    #[test]
    fn meminfo_is_read_in_bytes_and_odd_text_is_none() {
        let text = "MemTotal:       24000000 kB\nMemFree:  100 kB\nMemAvailable:   23000000 kB\n";
        assert_eq!(parse_mem_available(text), Some(23_000_000 * 1024));
        assert_eq!(parse_mem_available("MemTotal: 5 kB\n"), None);
        assert_eq!(parse_mem_available("MemAvailable: lots\n"), None);
        assert_eq!(parse_mem_available("MemAvailable: 5 MB\n"), None);
    }
}
