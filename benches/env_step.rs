//! Env step throughput against raw MuJoCo physics of the same model, measured in the same run,
//! for every task.
//!
//! `cargo bench --bench env_step` prints:
//! - raw physics steps/s (`mj_step` only, the arm holding its pose);
//! - env steps/s at the control rate, holding still (the same physics plus action handling,
//!   workspace clipping, IK, forward kinematics and the observation);
//! - the env's overhead per physics step: (env step time / substeps) / physics step time - 1;
//! - env steps/s replaying a recorded demonstration (contacts included), for reference.
//!
//! One line per task. Rounds alternate between the measurements and the median is reported, so a noisy machine
//! shifts both sides alike. Target: overhead at most 10%.

use std::hint::black_box;
use std::time::Instant;

use pact::config::Config;
use pact::env::{ACTION_DIM, Action, Env};
use pact::rollout::run_episode;
use pact::task::TaskName;
use pact::teleop::scripted::{Mode, ScriptedOperator};
use pact::world::sim::SimEnv;

/// The same allocator as the binary, so the figures are the binary's.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const ROUNDS: usize = 5;
const ENV_STEPS_PER_ROUND: usize = 300;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// Medians over the rounds: (raw physics steps/s, env steps/s holding, env steps/s replaying).
fn measure(task: TaskName) -> (f64, f64, f64) {
    let config = Config::for_task(task).unwrap();
    let substeps = config.control.substeps();
    let (mut env, expert) = SimEnv::with_expert(&config).unwrap();

    // A recorded demonstration to replay (grasps and contacts included).
    let mut operator = ScriptedOperator::new(
        config.operator.clone(),
        config.control.control_hz,
        Mode::Demonstrate,
        expert,
    );
    let demo = run_episode(&mut env, None, Some(&mut operator), 0, 0, &|| false).unwrap();
    let demo_actions: Vec<Action> = demo
        .steps
        .iter()
        .map(|s| Action(<[f64; ACTION_DIM]>::try_from(&s.executed_action[..]).unwrap()))
        .collect();
    let hold = Action::ZERO;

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
    (median(physics), median(env_hold), median(env_demo))
}

fn main() {
    let substeps = Config::default().control.substeps();
    println!(
        "env_step benchmark ({ROUNDS} interleaved rounds per task, medians; {substeps} physics steps per env step)"
    );
    println!(
        "  {:<11} {:>14} {:>14} {:>16} {:>10} {:>10}",
        "task", "physics st/s", "env st/s hold", "env st/s replay", "overhead", "real-time"
    );
    for task in TaskName::ALL {
        let (physics, env_hold, env_demo) = measure(task);
        let overhead = physics / (env_hold * substeps as f64) - 1.0;
        let control_hz = Config::for_task(task).unwrap().control.control_hz;
        println!(
            "  {:<11} {physics:>14.0} {env_hold:>14.1} {env_demo:>16.1} {:>+9.1}% {:>9.0}x",
            task.as_str(),
            100.0 * overhead,
            env_hold / control_hz
        );
    }
    println!(
        "  overhead: (env step time / substeps) / physics step time - 1, holding still (target <= +10%)"
    );
}
