//! The policy average (`extensions.policy_average_rate`, beyond the paper; `rl::extensions`
//! says why): an exponential moving average of the actor's and the grasp critic's parameters,
//! `avg <- rate * online + (1 - rate) * avg` after every actor step, which evaluations, the best
//! checkpoint and `pact eval` run while training acts with the online networks. Without it the
//! deployed policy is the online one, as in the paper and HIL-SERL.

use burn::module::Module;

use super::grasp::GraspQNetwork;
use super::networks::Actor;
use super::{Sac, polyak_module};

/// The averaged networks (inner device, the online networks' parameter ids) and their rate.
#[derive(Clone)]
pub struct PolicyAverage {
    pub rate: f64,
    pub actor: Actor,
    pub grasp: Option<GraspQNetwork>,
}

impl Sac {
    /// Keeps a policy average at `rate` from now on (0: none), starting from the online
    /// networks. Call it after [`Sac::with_grasp_critic`], so the average holds the grasp critic too.
    pub fn with_policy_average(mut self, rate: f64) -> Self {
        self.policy_average = (rate > 0.0).then(|| PolicyAverage {
            rate,
            actor: self.actor.valid(),
            grasp: self.grasp.as_ref().map(|critic| critic.network.valid()),
        });
        self
    }

    /// One step of the policy average towards the online actor and grasp critic (nothing
    /// without an average).
    pub fn update_policy_average(&mut self) {
        let Some(average) = self.policy_average.take() else { return };
        let rate = average.rate;
        let actor = polyak_module(average.actor, &self.actor.valid(), rate);
        let grasp = match (average.grasp, &self.grasp) {
            (Some(avg), Some(critic)) => Some(polyak_module(avg, &critic.network.valid(), rate)),
            (avg, _) => avg,
        };
        self.policy_average = Some(PolicyAverage { rate, actor, grasp });
    }

    /// The networks evaluations and deployment run (inner device): the policy average where
    /// there is one, else the online actor and grasp critic.
    pub fn deployed_policy(&self) -> (Actor, Option<GraspQNetwork>) {
        match &self.policy_average {
            Some(average) => (average.actor.clone(), average.grasp.clone()),
            None => (self.actor.valid(), self.grasp.as_ref().map(|g| g.network.valid())),
        }
    }
}
