//! Watching the simulation: MuJoCo's viewer (mujoco-rs's passive viewer, feature `viewer`)
//! on a [`SimEnv`], synced after every reset and step and paced to the control rate, so a
//! person sees the episode at the speed the arm would move. Closing the window ends the run as
//! Ctrl-C does. The viewer's own mouse perturbations (Ctrl + drag) reach the physics: it is the
//! same `MjData`.

use std::time::{Duration, Instant};

use mujoco_rs::viewer::MjViewer;

use crate::env::bodies::{BodyPoses, BodyShapes};
use crate::env::{Action, Env, EnvError, EnvSpec, Observation, StepOutcome};
use crate::world::sim::SimEnv;

#[derive(Debug, thiserror::Error)]
#[error("cannot open the MuJoCo viewer (is there a display? DISPLAY={display}): {detail}")]
pub struct ViewerError {
    display: String,
    detail: String,
}

/// A [`SimEnv`] shown in a viewer window.
pub struct ViewedEnv {
    env: SimEnv,
    viewer: MjViewer,
    /// The pace of the frames; `None` when something else paces the loop (a person's clock).
    period: Option<Duration>,
    next_frame: Instant,
}

impl ViewedEnv {
    /// Opens a window titled `title` on `env`'s model. `speed` scales real time (2.0 shows an
    /// episode twice as fast as the arm would move).
    pub fn open(env: SimEnv, title: &str, speed: f64) -> Result<Self, ViewerError> {
        let viewer = MjViewer::builder()
            .window_name(title.to_string())
            .build_passive(env.model())
            .map_err(|e| ViewerError {
                display: std::env::var("DISPLAY").unwrap_or_else(|_| "(unset)".into()),
                detail: e.to_string(),
            })?;
        let period = Duration::from_secs_f64(1.0 / (env.spec().control_hz * speed.max(1e-3)));
        Ok(Self { env, viewer, period: Some(period), next_frame: Instant::now() })
    }

    /// Shows each frame as soon as it is stepped: the loop's own clock paces it.
    pub fn unpaced(mut self) -> Self {
        self.period = None;
        self
    }

    /// Draws `lines()` in a small window over the scene, every frame (the person's session:
    /// who has the arm, the episode, the time left, takeovers, the last outcome).
    pub fn with_overlay(mut self, lines: impl Fn() -> Vec<String> + 'static) -> Self {
        self.viewer.add_ui_callback(move |ui, _| {
            use mujoco_rs::viewer::egui;
            egui::Window::new("pact")
                .anchor(egui::Align2::RIGHT_TOP, [-12.0, 12.0])
                .resizable(false)
                .collapsible(false)
                .show(ui.ctx(), |ui| {
                    for line in lines() {
                        ui.label(line);
                    }
                });
        });
        self
    }

    /// Syncs the window with the physics and draws it, then waits out the rest of the control
    /// period; a closed window is [`EnvError::Interrupted`].
    fn show(&mut self) -> Result<(), EnvError> {
        if !self.viewer.running() {
            return Err(EnvError::Interrupted);
        }
        self.viewer.sync_data(self.env.data_mut());
        self.viewer.render().map_err(|e| EnvError::Model(format!("viewer: {e}")))?;
        let Some(period) = self.period else { return Ok(()) };
        self.next_frame += period;
        let now = Instant::now();
        match self.next_frame.checked_duration_since(now) {
            Some(wait) => std::thread::sleep(wait),
            // Behind (a slow policy): start the pace again from now rather than rush.
            None => self.next_frame = now,
        }
        Ok(())
    }
}

impl Env for ViewedEnv {
    fn spec(&self) -> &EnvSpec {
        self.env.spec()
    }

    fn reset(&mut self, seed: u64) -> Result<Observation, EnvError> {
        let observation = self.env.reset(seed)?;
        self.next_frame = Instant::now();
        self.show()?;
        Ok(observation)
    }

    fn step(&mut self, action: &Action) -> Result<StepOutcome, EnvError> {
        let outcome = self.env.step(action)?;
        self.show()?;
        Ok(outcome)
    }

    fn reset_summary(&self) -> serde_json::Value {
        Env::reset_summary(&self.env)
    }

    fn safety_counts(&self) -> Option<crate::robot::safety::SafetyCounts> {
        Env::safety_counts(&self.env)
    }

    fn body_shapes(&self) -> Option<std::sync::Arc<BodyShapes>> {
        Env::body_shapes(&self.env)
    }

    fn attach_cameras(
        &mut self,
        cameras: &[crate::camera::CameraName],
        size_px: u32,
    ) -> Result<(), EnvError> {
        Env::attach_cameras(&mut self.env, cameras, size_px)
    }

    fn body_poses_in_world(&self) -> Option<BodyPoses> {
        Env::body_poses_in_world(&self.env)
    }
}
