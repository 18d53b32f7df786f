//! How often a reward classifier's judgement of an episode differed from the env's own judge
//! (the task's rule in simulation): counted over episodes as a run goes, and over an
//! evaluation's episodes, so the classifier's errors are seen while it is the reward.
//!
//! An episode the classifier ended as a success is a *false success* when the rule saw no
//! success at any of its steps; one the classifier never ended as a success is a *missed
//! success* when the rule saw one at some step. Episodes without a rule beside the classifier
//! (no classifier, or an arm whose success key was not pressed) are not counted.

use serde::{Deserialize, Serialize};

use crate::recording::EpisodeSummary;

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Agreement {
    /// Episodes judged by both.
    pub episodes: u64,
    /// Successes by both.
    pub both_successes: u64,
    /// The classifier's successes the rule did not see.
    pub false_successes: u64,
    /// The rule's successes the classifier did not see.
    pub missed_successes: u64,
}

impl Agreement {
    /// Counts `summary`'s episode where the rule judged it beside the classifier.
    pub fn record(&mut self, summary: &EpisodeSummary) {
        let Some(rule) = summary.rule_success else { return };
        self.episodes += 1;
        match (summary.success, rule) {
            (true, true) => self.both_successes += 1,
            (true, false) => self.false_successes += 1,
            (false, true) => self.missed_successes += 1,
            (false, false) => {}
        }
    }

    /// The rule's successes among the counted episodes.
    pub fn rule_successes(&self) -> u64 {
        self.both_successes + self.missed_successes
    }

    /// In a few words, for a progress line: `3 false, 5 missed of 40`.
    pub fn brief(&self) -> String {
        format!(
            "{} false, {} missed of {}",
            self.false_successes, self.missed_successes, self.episodes
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(success: bool, rule_success: Option<bool>) -> EpisodeSummary {
        EpisodeSummary {
            episode: 0,
            seed: 0,
            mode: crate::recording::EpisodeMode::Supervised,
            steps: 10,
            success,
            episode_return: f64::from(u8::from(success)),
            takeovers: 0,
            intervention_steps: 0,
            reset: serde_json::Value::Null,
            rule_success,
        }
    }

    /// The four cases of classifier against rule, and an episode with no rule beside it.
    #[test]
    fn each_disagreement_is_counted_once_and_unjudged_episodes_not_at_all() {
        let mut agreement = Agreement::default();
        for (success, rule) in [
            (true, Some(true)),
            (true, Some(false)),
            (false, Some(true)),
            (false, Some(true)),
            (false, Some(false)),
            (true, None),
        ] {
            agreement.record(&summary(success, rule));
        }
        assert_eq!(
            agreement,
            Agreement { episodes: 5, both_successes: 1, false_successes: 1, missed_successes: 2 }
        );
        assert_eq!(agreement.rule_successes(), 3);
        assert_eq!(agreement.brief(), "1 false, 2 missed of 5");
    }
}
