//! Env step throughput against raw MuJoCo physics of the same model, measured in the same run.
//!
//! `cargo bench --bench env_step` prints:
//! - raw physics steps/s (`mj_step` only, the arm holding its pose);
//! - env steps/s at the control rate, holding still (the same physics plus action handling,
//!   workspace clipping, IK, forward kinematics and the observation);
//! - the env's overhead per physics step: (env step time / substeps) / physics step time - 1;
//! - env steps/s replaying a recorded demonstration (contacts included), for reference.
//!
//! Rounds alternate between the measurements and the median is reported, so a noisy machine
//! shifts both sides alike. Target: overhead at most 10%.

use std::hint::black_box;
use std::time::Instant;

use pact::config::Config;
use pact::env::sim::SimEnv;
use pact::env::{ACTION_DIM, Action, Env};
use pact::rollout::run_episode;
use pact::teleop::scripted::{Mode, ScriptedOperator};

/// The same allocator as the binary, so the figures are the binary's.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const ROUNDS: usize = 7;
const ENV_STEPS_PER_ROUND: usize = 400;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn main() {
    let config = Config::default();
    let substeps = config.control.substeps();
    let (mut env, expert) = SimEnv::with_expert(&config).unwrap();

    // A recorded demonstration to replay.
    let mut operator = ScriptedOperator::new(config.operator.clone(), Mode::Demonstrate, expert);
    let demo = run_episode(&mut env, None, Some(&mut operator), 0, 0, &|| false).unwrap();
    let demo_actions: Vec<Action> =
        demo.steps.iter().map(|s| Action(<[f64; ACTION_DIM]>::try_from(&s.executed_action[..]).unwrap())).collect();
    let hold = Action([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);

    let (mut physics, mut env_hold, mut env_demo) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        env.reset(0).unwrap();
        let start = Instant::now();
        env.physics_steps(ENV_STEPS_PER_ROUND * substeps);
        physics.push((ENV_STEPS_PER_ROUND * substeps) as f64 / start.elapsed().as_secs_f64());

        env.reset(0).unwrap();
        let start = Instant::now();
        for _ in 0..ENV_STEPS_PER_ROUND {
            black_box(env.step(&hold).unwrap());
        }
        env_hold.push(ENV_STEPS_PER_ROUND as f64 / start.elapsed().as_secs_f64());

        let (mut steps, mut seconds) = (0usize, 0.0);
        while steps < ENV_STEPS_PER_ROUND {
            env.reset(0).unwrap();
            let start = Instant::now();
            for action in &demo_actions {
                black_box(env.step(action).unwrap());
            }
            seconds += start.elapsed().as_secs_f64();
            steps += demo_actions.len();
        }
        env_demo.push(steps as f64 / seconds);
    }

    let physics = median(physics);
    let env_hold = median(env_hold);
    let env_demo = median(env_demo);
    let overhead = physics / (env_hold * substeps as f64) - 1.0;
    println!("env_step benchmark ({ROUNDS} interleaved rounds, medians; {substeps} physics steps per env step)");
    println!("  raw physics            {physics:>10.0} physics steps/s");
    println!("  env step, holding      {env_hold:>10.1} env steps/s  = {:.0} physics steps/s", env_hold * substeps as f64);
    println!("  env step, demo replay  {env_demo:>10.1} env steps/s  (with contacts)");
    println!("  env overhead per physics step: {:+.1}% (target <= +10%)", 100.0 * overhead);
    println!(
        "  real-time factor at {} Hz: {:.0}x",
        config.control.control_hz,
        env_hold / config.control.control_hz
    );
}
