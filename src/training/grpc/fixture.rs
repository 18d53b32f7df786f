//! What the link's tests start from: one supervised insertion episode and the small policy and
//! progress model a learner of it would hand out.

use crate::config::Config;
use crate::env::Env;
use crate::env::action::AGENT_ACTION_DIM;
use crate::pact::progress::ProgressModel;
use crate::recording::Episode;
use crate::rollout::policy::ScriptedPolicy;
use crate::training::learner::{Learner, PolicySnapshot};
use crate::world::sim::SimEnv;

pub(super) struct Supervised {
    /// Insertion's default config with small networks.
    pub config: Config,
    pub spec: crate::env::EnvSpec,
    pub episode: Episode,
    pub snapshot: PolicySnapshot,
    /// Fitted for 5 steps on the episode.
    pub progress: ProgressModel,
}

/// An insertion episode of `policy` under the scripted operator, from reset seed `seed`.
pub(super) fn supervised(policy: ScriptedPolicy, seed: u64) -> Supervised {
    let mut config = Config::default();
    config.sac.hidden_dims = vec![16, 16];
    let device = crate::nn::device::cpu();
    let (mut env, expert) = SimEnv::with_expert(&config).unwrap();
    let mut operator = crate::teleop::scripted::ScriptedOperator::new(
        config.operator.clone(),
        config.control.control_hz,
        crate::teleop::scripted::Mode::Supervise,
        expert,
    );
    let mut policy = policy.build();
    let episode = crate::rollout::run_episode(
        &mut env,
        Some(policy.as_mut()),
        Some(&mut operator),
        0,
        seed,
        &|| false,
    )
    .unwrap();
    let spec = env.spec().clone();
    let snapshot =
        Learner::new(&config, spec.state_dim(), AGENT_ACTION_DIM, &[], &device).unwrap().snapshot();
    let mut progress_config = config.pact.progress.clone();
    progress_config.train_steps = 5;
    let progress =
        ProgressModel::train(&[&episode.steps], &progress_config, config.sac.gamma, 0, &device)
            .unwrap();
    Supervised { config, spec, episode, snapshot, progress }
}
