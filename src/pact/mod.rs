//! PACT (paper section 3): what it adds to the HIL-SERL learner, one concept per module.
//!
//! - [`progress`]: the progress model f_psi, trained on the demos before online RL (Eq. 2-3);
//! - [`segments`]: the suboptimal segment [t_a, t_r] before each intervention point (Eq. 4-5);
//! - [`preference`]: the preference pairs (s_th, a_h, a_pi) and the mean-space loss (Eq. 9-10);
//! - [`correction`]: the counterfactual advantage and the corrected Bellman target (Eq. 6-8).
//!
//! The data flow (Algorithm 1): at the end of every episode with an intervention the actor
//! runs f_psi over the trajectory and builds an [`EpisodeAnnotation`]: the segments with their
//! weights omega(t) and one preference pair per takeover. The learner writes the segment ids
//! and weights into that episode's replay transitions and the pairs into the preference
//! buffer; its critic step corrects targets on segment rows, its actor step adds L_pref.

pub mod config;
pub mod correction;
pub mod gripper;
pub mod preference;
pub mod progress;
pub mod segments;

use serde::{Deserialize, Serialize};

use crate::env::action::agent_action;
use crate::pact::config::{LocaliseIn, PactConfig};
use crate::recording::StepRecord;
use preference::{PreferencePair, takeover_id};
use progress::{ProgressError, ProgressModel};
use segments::{Segment, correction_weight, intervention_points, localise};

/// Which learner runs: the baseline, PACT, or one of the paper's ablations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// All PACT parts off.
    HilSerl,
    /// Critic correction and preference loss.
    Pact,
    /// C1: PACT without the critic-side correction.
    PactNoCorrection,
    /// C2: PACT without the actor-side preference loss.
    PactNoPreference,
    /// The control that separates imitation from preference: HIL-SERL plus behaviour cloning
    /// of the operator's action at takeover states (the preference loss's attraction term
    /// alone, no repulsion from the policy's action, no critic correction).
    HilSerlBc,
}

impl Algo {
    pub const ALL: [Algo; 5] = [
        Algo::Pact,
        Algo::HilSerl,
        Algo::PactNoCorrection,
        Algo::PactNoPreference,
        Algo::HilSerlBc,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Algo::HilSerl => "hil-serl",
            Algo::Pact => "pact",
            Algo::PactNoCorrection => "pact-no-correction",
            Algo::PactNoPreference => "pact-no-preference",
            Algo::HilSerlBc => "hil-serl-bc",
        }
    }

    /// (critic correction, preference loss, its repulsion term) for this algorithm.
    fn switches(self) -> (bool, bool, bool) {
        match self {
            Algo::HilSerl => (false, false, true),
            Algo::Pact => (true, true, true),
            Algo::PactNoCorrection => (false, true, true),
            Algo::PactNoPreference => (true, false, true),
            Algo::HilSerlBc => (false, true, false),
        }
    }

    /// Critic side: the counterfactual Bellman correction y - omega(t) A_cf (Eq. 6-8); off is
    /// ablation C1.
    pub fn critic_correction(self) -> bool {
        self.switches().0
    }

    /// Actor side: the mean-space preference loss lambda_pref L_pref (Eq. 9-10); off is
    /// ablation C2.
    pub fn preference_loss(self) -> bool {
        self.switches().1
    }

    /// The repulsion term 1 / (||tanh(mu) - a_pi||^2 + epsilon) of L_pref. Off, the loss is its
    /// attraction term alone: behaviour cloning of the operator's action at takeover states
    /// (`hil-serl-bc`, the control that separates imitation from preference).
    pub fn preference_repulsion(self) -> bool {
        self.switches().2
    }

    /// The algorithm three switches describe, as configs before `pact.algo` spelt it; None for
    /// the critic correction with behaviour cloning, which no arm names. A switch off makes the
    /// ones it disables irrelevant (no preference loss, no repulsion to speak of).
    pub fn from_switches(
        critic_correction: bool,
        preference_loss: bool,
        repulsion: bool,
    ) -> Option<Self> {
        match (critic_correction, preference_loss, repulsion) {
            (false, false, _) => Some(Algo::HilSerl),
            (true, true, true) => Some(Algo::Pact),
            (false, true, true) => Some(Algo::PactNoCorrection),
            (false, true, false) => Some(Algo::HilSerlBc),
            (true, false, _) => Some(Algo::PactNoPreference),
            (true, true, false) => None,
        }
    }
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A detected segment with the id of its takeover (and preference pair).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LabelledSegment {
    pub id: u64,
    #[serde(flatten)]
    pub segment: Segment,
}

/// What the actor adds to an intervention episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeAnnotation {
    pub episode: u64,
    /// p_t per step.
    pub progress: Vec<f32>,
    pub segments: Vec<LabelledSegment>,
    pub pairs: Vec<PreferencePair>,
}

impl EpisodeAnnotation {
    /// The segment step `t` lies in (the latest one wins; the segments of one episode never
    /// overlap, each lies in its own policy run).
    pub fn segment_at(&self, t: usize) -> Option<&LabelledSegment> {
        self.segments.iter().rev().find(|s| s.segment.contains(t))
    }

    /// (segment id, omega(t)) of step `t`, if it lies in a segment.
    pub fn weight(&self, t: usize, beta: f64) -> Option<(u64, f32)> {
        self.segment_at(t).map(|s| (s.id, correction_weight(&s.segment, t, beta) as f32))
    }
}

/// Runs f_psi over an episode and localises its segments (in every episode with a takeover,
/// or only in successful ones, as `config.localise_in` says); `None` for an episode without a
/// takeover (nothing to annotate).
pub fn annotate(
    steps: &[StepRecord],
    model: &ProgressModel,
    config: &PactConfig,
) -> Result<Option<EpisodeAnnotation>, ProgressError> {
    let intervening: Vec<bool> = steps.iter().map(|s| s.intervention).collect();
    let points = intervention_points(&intervening);
    if points.is_empty() {
        return Ok(None);
    }
    let episode = steps[0].episode;
    let progress = model.predict(steps)?;
    let index_of = |t_h: usize| {
        points.iter().position(|&p| p == t_h).expect("segments start at intervention points") as u32
    };
    let successful = steps.last().is_some_and(|s| s.terminated);
    let localised = match config.localise_in {
        LocaliseIn::AnyIntervention => true,
        LocaliseIn::Successful => successful,
    };
    let segments =
        if localised { localise(&progress, &intervening, &config.segments) } else { Vec::new() };
    let segments = segments
        .into_iter()
        .map(|segment| LabelledSegment {
            id: takeover_id(episode, index_of(segment.intervention_step)),
            segment,
        })
        .collect();
    let pairs = points
        .iter()
        .enumerate()
        .filter_map(|(k, &t_h)| {
            let step = &steps[t_h];
            // A policy ran at every supervised step; a demonstration has no pair to offer.
            let policy = step.policy_action.as_deref()?;
            Some(PreferencePair {
                id: takeover_id(episode, k as u32),
                state: step.state.clone(),
                human: agent_action(&step.executed_action),
                policy: agent_action(policy),
            })
        })
        .collect();
    Ok(Some(EpisodeAnnotation { episode, progress, segments, pairs }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_algorithm_has_its_switches_and_is_read_back_from_them() {
        let switches =
            |a: Algo| (a.critic_correction(), a.preference_loss(), a.preference_repulsion());
        assert_eq!(switches(Algo::Pact), (true, true, true));
        assert_eq!((switches(Algo::HilSerl).0, switches(Algo::HilSerl).1), (false, false));
        assert_eq!(switches(Algo::PactNoCorrection), (false, true, true));
        assert_eq!(
            (switches(Algo::PactNoPreference).0, switches(Algo::PactNoPreference).1),
            (true, false)
        );
        // Behaviour cloning: the preference loss's attraction alone, no critic correction.
        assert_eq!(switches(Algo::HilSerlBc), (false, true, false));
        for algo in Algo::ALL {
            let (c, p, r) = switches(algo);
            assert_eq!(Algo::from_switches(c, p, r), Some(algo), "{algo}");
        }
        // The switches a disabled part makes irrelevant, and the one state no arm names.
        assert_eq!(Algo::from_switches(false, false, false), Some(Algo::HilSerl));
        assert_eq!(Algo::from_switches(true, false, false), Some(Algo::PactNoPreference));
        assert_eq!(Algo::from_switches(true, true, false), None);
    }
}
