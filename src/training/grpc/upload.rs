//! What an uploaded episode must be before anything of it is stored. An actor is a process on
//! another machine: its episode is outside input like a file, and one bad number in replay
//! (a reward that overflows f32, a state of the wrong length) would stop the learner later,
//! far from its cause. Every length, count and number is checked here against the run, and
//! the summary is recomputed from the steps, never taken from the actor.

use crate::camera::CameraName;
use crate::env::{ACTION_DIM, EnvSpec, PROPRIO_DIM};
use crate::recording::{Episode, EpisodeSummary, StepRecord};

/// What the run's episodes are.
#[derive(Debug, Clone)]
pub struct UploadSpec {
    /// The policy's state size (pixel runs: the robot's state and the encoder's features).
    pub state_dim: usize,
    pub horizon_steps: usize,
    /// The cameras every step carries and their frames' size (a pixel run); `None`: no frames.
    pub frames: Option<FrameSpec>,
}

#[derive(Debug, Clone)]
pub struct FrameSpec {
    pub cameras: Vec<CameraName>,
    pub size_px: u32,
}

impl UploadSpec {
    pub fn new(spec: &EnvSpec, state_dim: usize, frames: Option<FrameSpec>) -> Self {
        Self { state_dim, horizon_steps: spec.horizon_steps, frames }
    }
}

/// Why an upload is refused: the step (if one) and the field, as the wire names it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}`{field}` {problem}", step.map_or(String::new(), |s| format!("step {s}: ")))]
pub struct UploadProblem {
    pub step: Option<usize>,
    pub field: &'static str,
    pub problem: String,
}

fn problem(step: Option<usize>, field: &'static str, problem: impl Into<String>) -> UploadProblem {
    UploadProblem { step, field, problem: problem.into() }
}

/// The step count, checked before any frame is decoded: it bounds the decoding's work.
pub fn check_length(summary: &EpisodeSummary, spec: &UploadSpec) -> Result<(), UploadProblem> {
    match summary.steps as usize {
        0 => Err(problem(None, "summary.steps", "is 0: an episode has at least one step")),
        n if n > spec.horizon_steps => Err(problem(
            None,
            "summary.steps",
            format!("is {n}, past the task's horizon of {} steps", spec.horizon_steps),
        )),
        _ => Ok(()),
    }
}

/// A frame's size read from its JPEG header, before it is decoded, against the run's.
pub fn check_frame(
    step: usize,
    camera: CameraName,
    width_px: u32,
    height_px: u32,
    spec: &UploadSpec,
) -> Result<(), UploadProblem> {
    let Some(frames) = &spec.frames else {
        return Err(problem(Some(step), "frames", "are sent, and this run has no cameras"));
    };
    if !frames.cameras.contains(&camera) {
        return Err(problem(
            Some(step),
            "frames",
            format!("include the {} camera, which this run does not use", camera.as_str()),
        ));
    }
    if (width_px, height_px) != (frames.size_px, frames.size_px) {
        return Err(problem(
            Some(step),
            "frames",
            format!(
                "of the {} camera are {width_px} x {height_px} px; this run's are {} px square",
                camera.as_str(),
                frames.size_px
            ),
        ));
    }
    Ok(())
}

/// Every step of a decoded episode against the run, and its summary against its steps.
pub fn check_episode(episode: &Episode, spec: &UploadSpec) -> Result<(), UploadProblem> {
    check_length(&episode.summary, spec)?;
    let last = episode.steps.len() - 1;
    for (t, step) in episode.steps.iter().enumerate() {
        check_step(t, step, t == last, spec)?;
    }
    check_summary(episode)
}

fn check_step(
    t: usize,
    step: &StepRecord,
    last: bool,
    spec: &UploadSpec,
) -> Result<(), UploadProblem> {
    let at = Some(t);
    let vector = |field: &'static str, values: &[f32], len: usize| {
        if values.len() != len {
            return Err(problem(at, field, format!("has {} entries, not {len}", values.len())));
        }
        match values.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(problem(at, field, format!("entry {i} is {}", values[i]))),
            None => Ok(()),
        }
    };
    vector("state", &step.state, spec.state_dim)?;
    vector("next_state", &step.next_state, spec.state_dim)?;
    vector("proprio", &step.proprio, PROPRIO_DIM)?;
    vector("next_proprio", &step.next_proprio, PROPRIO_DIM)?;
    let action = |field: &'static str, values: &[f64]| {
        if values.len() != ACTION_DIM {
            return Err(problem(
                at,
                field,
                format!("has {} entries, not {ACTION_DIM}", values.len()),
            ));
        }
        match values.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(problem(at, field, format!("entry {i} is {}", values[i]))),
            None => Ok(()),
        }
    };
    action("executed_action", &step.executed_action)?;
    if let Some(policy) = &step.policy_action {
        action("policy_action", policy)?;
    }
    // Replay keeps rewards as f32: a finite f64 past its range would become infinite there.
    if !step.reward.is_finite() || step.reward.abs() > f64::from(f32::MAX) {
        return Err(problem(at, "reward", format!("is {:?}, not a finite f32", step.reward)));
    }
    if !step.contact_force_n.is_finite() {
        return Err(problem(at, "contact_force_n", format!("is {}", step.contact_force_n)));
    }
    if (step.terminated || step.truncated) && !last {
        return Err(problem(at, "terminated", "ends the episode before its last step"));
    }
    if step.takeover_start && !step.intervention {
        return Err(problem(at, "takeover_start", "is set on a step the operator did not control"));
    }
    if let Some(onset) = step.deviation_onset_step
        && onset as usize > t
    {
        return Err(problem(at, "deviation_onset_step", format!("is {onset}, after the takeover")));
    }
    Ok(())
}

/// The summary as the steps make it.
fn check_summary(episode: &Episode) -> Result<(), UploadProblem> {
    let (summary, steps) = (&episode.summary, &episode.steps);
    let success = steps.last().is_some_and(|s| s.terminated);
    if summary.success != success {
        return Err(problem(
            None,
            "summary.success",
            format!("is {}, and the last step says {success}", summary.success),
        ));
    }
    let count = |f: fn(&StepRecord) -> bool| steps.iter().filter(|s| f(s)).count() as u32;
    for (field, claimed, counted) in [
        ("summary.takeovers", summary.takeovers, count(|s| s.takeover_start)),
        ("summary.intervention_steps", summary.intervention_steps, count(|s| s.intervention)),
    ] {
        if claimed != counted {
            return Err(problem(None, field, format!("is {claimed}, the steps hold {counted}")));
        }
    }
    let episode_return: f64 = steps.iter().map(|s| s.reward).sum();
    if (summary.episode_return - episode_return).abs() > 1e-6 * episode_return.abs().max(1.0) {
        return Err(problem(
            None,
            "summary.return",
            format!("is {}, the steps' rewards add to {episode_return}", summary.episode_return),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::EpisodeMode;

    const STATE_DIM: usize = 5;

    fn spec() -> UploadSpec {
        UploadSpec { state_dim: STATE_DIM, horizon_steps: 60, frames: None }
    }

    fn step(t: u32, last: bool) -> StepRecord {
        StepRecord {
            policy_action: Some(vec![0.0; ACTION_DIM]),
            intervention: t == 1,
            takeover_start: t == 1,
            deviation_onset_step: (t == 1).then_some(0),
            reward: if last { 1.0 } else { 0.0 },
            terminated: last,
            next_state: vec![0.2; STATE_DIM],
            ..StepRecord::still(3, t, vec![0.1; STATE_DIM])
        }
    }

    fn episode(steps: u32) -> Episode {
        let steps: Vec<StepRecord> = (0..steps).map(|t| step(t, t + 1 == steps)).collect();
        Episode {
            summary: EpisodeSummary {
                episode: 3,
                seed: 9,
                mode: EpisodeMode::Supervised,
                steps: steps.len() as u32,
                success: true,
                episode_return: 1.0,
                takeovers: 1,
                intervention_steps: 1,
                reset: serde_json::Value::Null,
                rule_success: None,
            },
            steps,
        }
    }

    #[test]
    fn a_well_formed_episode_passes() {
        assert_eq!(check_episode(&episode(4), &spec()), Ok(()));
    }

    #[test]
    fn each_bad_field_is_named_with_its_step() {
        type Mutation = fn(&mut Episode);
        let cases: [(Mutation, &str); 14] = [
            (
                |e| e.steps[3].executed_action.truncate(1),
                "step 3: `executed_action` has 1 entries, not 7",
            ),
            (
                |e| e.steps[0].policy_action = Some(vec![0.0; 10]),
                "step 0: `policy_action` has 10 entries, not 7",
            ),
            (
                |e| e.steps[2].next_state.pop().map(drop).unwrap_or(()),
                "step 2: `next_state` has 4 entries, not 5",
            ),
            (|e| e.steps[1].state[2] = f32::NAN, "step 1: `state` entry 2 is NaN"),
            (|e| e.steps[0].proprio.clear(), "step 0: `proprio` has 0 entries, not 7"),
            (|e| e.steps[2].reward = 1e300, "step 2: `reward` is 1e300, not a finite f32"),
            (
                |e| e.steps[1].executed_action[6] = f64::INFINITY,
                "step 1: `executed_action` entry 6 is inf",
            ),
            (|e| e.steps[0].contact_force_n = f64::NAN, "step 0: `contact_force_n` is NaN"),
            (
                |e| e.steps[1].terminated = true,
                "step 1: `terminated` ends the episode before its last step",
            ),
            (
                |e| e.steps[2].takeover_start = true,
                "step 2: `takeover_start` is set on a step the operator did not control",
            ),
            (
                |e| e.steps[1].deviation_onset_step = Some(3),
                "step 1: `deviation_onset_step` is 3, after the takeover",
            ),
            (|e| e.summary.takeovers = 0, "`summary.takeovers` is 0, the steps hold 1"),
            (
                |e| e.summary.episode_return = 5.0,
                "`summary.return` is 5, the steps' rewards add to 1",
            ),
            (
                |e| e.summary.intervention_steps = 4,
                "`summary.intervention_steps` is 4, the steps hold 1",
            ),
        ];
        for (mutate, says) in cases {
            let mut bad = episode(4);
            mutate(&mut bad);
            assert_eq!(check_episode(&bad, &spec()).unwrap_err().to_string(), says);
        }
    }

    #[test]
    fn a_claimed_success_without_a_terminal_step_is_refused() {
        let mut claimed = episode(4);
        claimed.steps[3].terminated = false;
        claimed.steps[3].truncated = true;
        assert_eq!(
            check_episode(&claimed, &spec()).unwrap_err().to_string(),
            "`summary.success` is true, and the last step says false"
        );
    }

    #[test]
    fn lengths_are_bounded_by_the_horizon_before_frames_are_decoded() {
        let mut summary = episode(1).summary;
        summary.steps = 0;
        assert!(check_length(&summary, &spec()).unwrap_err().to_string().contains("is 0"));
        summary.steps = 600;
        assert_eq!(
            check_length(&summary, &spec()).unwrap_err().to_string(),
            "`summary.steps` is 600, past the task's horizon of 60 steps"
        );
        summary.steps = 60;
        assert!(check_length(&summary, &spec()).is_ok());
    }

    #[test]
    fn frames_must_be_the_runs_cameras_at_its_size() {
        let pixels = UploadSpec {
            frames: Some(FrameSpec { cameras: vec![CameraName::Wrist], size_px: 64 }),
            ..spec()
        };
        assert!(check_frame(0, CameraName::Wrist, 64, 64, &pixels).is_ok());
        assert_eq!(
            check_frame(2, CameraName::Wrist, 8, 8, &pixels).unwrap_err().to_string(),
            "step 2: `frames` of the wrist camera are 8 x 8 px; this run's are 64 px square"
        );
        assert!(check_frame(0, CameraName::Side, 64, 64, &pixels).is_err());
        assert!(check_frame(0, CameraName::Wrist, 64, 64, &spec()).is_err());
    }
}
