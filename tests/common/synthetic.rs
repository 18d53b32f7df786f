//! Synthetic replay data for tests and benchmarks: random states and actions in [-1, 1],
//! episodes of a fixed length whose last step is a terminal with reward 1. Shared by
//! `tests/sac.rs`, `tests/backends.rs` and `benches/learner.rs` (included by path; not a test
//! target itself, and not every includer uses every function).
#![allow(dead_code)]

use pact::pact::preference::{PreferencePair, takeover_id};
use pact::pact::segments::{Segment, SegmentKind};
use pact::pact::{EpisodeAnnotation, LabelledSegment};
use pact::rl::replay::Transition;
use pact::training::learner::Learner;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// The shape of the data.
pub struct Shape {
    pub state_dim: usize,
    pub action_dim: usize,
    pub episode_steps: usize,
    /// Every this many transitions one is an intervention; with `Some`, every transition also
    /// carries a policy action (0.5 in each component).
    pub intervention_every: Option<usize>,
}

/// `n` transitions, the same for the same seed.
pub fn transitions(shape: &Shape, n: usize, seed: u64) -> Vec<Transition> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut uniform =
        |dim: usize| -> Vec<f32> { (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect() };
    (0..n)
        .map(|i| {
            let last = i % shape.episode_steps == shape.episode_steps - 1;
            Transition {
                state: uniform(shape.state_dim),
                action: uniform(shape.action_dim),
                reward: last as u8 as f32,
                next_state: uniform(shape.state_dim),
                terminal: last,
                episode: (i / shape.episode_steps) as u64,
                step: (i % shape.episode_steps) as u32,
                intervention: shape.intervention_every.is_some_and(|k| i % k == 0),
                policy_action: shape.intervention_every.map(|_| vec![0.5; shape.action_dim]),
                // A gripper command cycling close, stay, open; toggling on every third step.
                grasp_action: (i % 3) as u8,
                gripper_toggled: i % 3 == 0,
                // Every intervention step prefers its command to the next one round.
                dispreferred_grasp_actions: if shape.intervention_every.is_some_and(|k| i % k == 0)
                {
                    1 << ((i + 1) % 3)
                } else {
                    0
                },
            }
        })
        .collect()
}

/// Online episodes of 20 steps, each with one takeover at step 10 and its segment [5, 9], added
/// and annotated as the actor would.
pub fn add_annotated(learner: &mut Learner, online: &[Transition]) {
    for episode in online.chunks(20) {
        for t in episode {
            learner.add(t).unwrap();
        }
        let id = episode[0].episode;
        let at = &episode[10.min(episode.len() - 1)];
        learner.annotate(&EpisodeAnnotation {
            episode: id,
            progress: Vec::new(),
            segments: vec![LabelledSegment {
                id: takeover_id(id, 0),
                segment: Segment {
                    start: 5,
                    end: 9,
                    intervention_step: 10,
                    kind: SegmentKind::Unrecovered,
                },
            }],
            pairs: vec![PreferencePair {
                id: takeover_id(id, 0),
                state: at.state.clone(),
                human: at.action.clone(),
                policy: at.action.iter().map(|a| -a).collect(),
            }],
        });
    }
}
