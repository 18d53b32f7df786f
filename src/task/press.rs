//! Press: a toaster stands on the table; press its lever fully down (paper appendix, "Press").
//!
//! The toaster is a mocap body; its lever is a paddle on a sprung, damped vertical slide joint
//! that sticks out of the face turned towards the arm. The gripper is locked closed and the
//! fingertips press the paddle. Success is latched, as a toaster's lever catches: the lever's
//! travel past `success_travel_m`.
//!
//! Task features, base frame: the press point on the paddle's top relative to the TCP (x, y, z,
//! m) and the lever's travel (m, down positive).

use std::sync::Arc;

use mujoco_rs::prelude::*;
use nalgebra::{Isometry3, Vector3};
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use super::grasp::{self, Fingers};
use super::layout::{self, StartRange};
use super::{SceneFragments, Task, TaskExpert, TaskName, TaskStatus};
use crate::env::control::ControlConfig;
use crate::env::gripper::GripperCommand;
use crate::env::{Action, EnvError, Observation};
use crate::robot::workspace::{tilt_correction_rad, tool_down_pose};
use crate::task::operator::OperatorConfig;

pub const FEATURE_NAMES: [&str; 4] = [
    "press_point_dx_from_tcp_m",
    "press_point_dy_from_tcp_m",
    "press_point_dz_from_tcp_m",
    "lever_travel_m",
];

/// The press task's table (`[press]` in a config file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PressConfig {
    /// Episode horizon T_max, env steps.
    pub horizon_steps: usize,
    /// Nominal toaster centre, base frame, m.
    pub toaster_center_in_base_m: [f64; 2],
    /// Toaster centre drawn within +- this of nominal, per axis, m.
    pub toaster_xy_range_m: [f64; 2],
    /// Toaster yaw drawn within +- this, rad.
    pub toaster_yaw_range_rad: f64,
    /// Height of the lever's top at rest above the table, m.
    pub lever_rest_height_m: f64,
    /// The lever's full travel (the slide joint's range), m.
    pub lever_travel_m: f64,
    /// Spring stiffness holding the lever up (N/m) and the slide's damping (N s/m).
    pub lever_stiffness_n_per_m: f64,
    pub lever_damping_n_s_per_m: f64,
    /// Success: lever travel at least this (latched), m.
    pub success_travel_m: f64,
    /// Where the TCP starts: height above the lever's top at rest, x/y around the press point, tool yaw.
    pub start: StartRange,
}

impl Default for PressConfig {
    /// `[press]` of the task's embedded config file, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::env::TaskName::Press.embedded_config(), "press")
    }
}

impl PressConfig {
    /// Checks the table's own rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > y)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.horizon_steps == 0 {
            return Err(("press.horizon_steps", "must be at least 1".into()));
        }
        self.start.validate([
            "press.start.height_m",
            "press.start.xy_range_m",
            "press.start.yaw_range_rad",
        ])?;
        layout::check_positive(&[
            ("press.lever_rest_height_m", self.lever_rest_height_m),
            ("press.lever_travel_m", self.lever_travel_m),
            ("press.lever_stiffness_n_per_m", self.lever_stiffness_n_per_m),
            ("press.lever_damping_n_s_per_m", self.lever_damping_n_s_per_m),
            ("press.success_travel_m", self.success_travel_m),
        ])?;
        if !(self.success_travel_m < self.lever_travel_m) {
            return Err((
                "press.success_travel_m",
                format!("must be below lever_travel_m = {}", self.lever_travel_m),
            ));
        }
        if !(self.lever_travel_m + 0.02 < self.lever_rest_height_m) {
            return Err((
                "press.lever_travel_m",
                "the pressed lever must stay 2 cm above the table".into(),
            ));
        }
        Ok(())
    }
}

/// Toaster body half sizes (m): depth (towards the arm), length, height.
const TOASTER_HALF_M: [f64; 3] = [0.05, 0.075, 0.05];
/// The lever paddle: half length (out of the toaster), half width, half thickness, m.
const PADDLE_HALF_M: [f64; 3] = [0.03, 0.025, 0.006];
/// The press point sits this far beyond the paddle's centre, away from the toaster (m), so a
/// gripper over it stays clear of the toaster's face.
const PRESS_POINT_OUT_M: f64 = 0.012;

#[derive(Debug, Clone)]
struct Ids {
    toaster_mocap: usize,
    lever_qpos: usize,
    press_site: usize,
    fingers: Fingers,
    /// The toaster body and the table: what pressing on is a mistake.
    obstacles: Vec<usize>,
}

/// What the last reset drew.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PressReset {
    pub toaster_xy_in_base_m: [f64; 2],
    pub toaster_yaw_rad: f64,
    pub tcp_start_in_base_m: [f64; 3],
    pub tool_start_yaw_rad: f64,
}

pub struct Press {
    config: PressConfig,
    ids: Option<Ids>,
    last_reset: PressReset,
    latched: bool,
}

impl Press {
    pub fn new(config: PressConfig) -> Self {
        Self { config, ids: None, last_reset: PressReset::default(), latched: false }
    }

    fn ids(&self) -> &Ids {
        self.ids.as_ref().expect("Press::bind runs when the env is built")
    }

    /// Lever travel, down positive (m).
    fn travel_m(&self, data: &MjData<Arc<MjModel>>) -> f64 {
        -data.qpos()[self.ids().lever_qpos]
    }

    /// The success rule: travel past the threshold, or already latched.
    pub fn pressed(travel_m: f64, latched: bool, config: &PressConfig) -> bool {
        latched || travel_m >= config.success_travel_m
    }
}

impl Task for Press {
    fn name(&self) -> TaskName {
        TaskName::Press
    }

    fn horizon_steps(&self) -> usize {
        self.config.horizon_steps
    }

    fn scene(&self) -> SceneFragments {
        let c = &self.config;
        let [tx, ty, tz] = TOASTER_HALF_M;
        let [px, py, pz] = PADDLE_HALF_M;
        let world = format!(
            r#"<body name="toaster" mocap="true" pos="{cx} {cy} 0">
      <geom name="toaster_body" class="world" type="box" pos="0 0 {tz}" size="{tx} {ty} {tz}" rgba="0.75 0.75 0.8 1"/>
      <body name="lever" pos="-{lever_x} 0 {lever_z}">
        <joint name="lever_slide" type="slide" axis="0 0 1" range="-{travel} 0" stiffness="{k}" springref="0" damping="{d}"/>
        <inertial pos="0 0 0" mass="0.03" diaginertia="0.00001 0.00001 0.00001"/>
        <geom name="lever_paddle" class="world" type="box" size="{px} {py} {pz}" rgba="0.1 0.1 0.1 1"/>
        <site name="press_point" pos="-{out} 0 {pz}" size="0.004" rgba="0.1 0.8 0.1 1"/>
      </body>
    </body>"#,
            cx = c.toaster_center_in_base_m[0],
            cy = c.toaster_center_in_base_m[1],
            lever_x = tx + px,
            lever_z = c.lever_rest_height_m - pz,
            travel = c.lever_travel_m,
            k = c.lever_stiffness_n_per_m,
            d = c.lever_damping_n_s_per_m,
            out = PRESS_POINT_OUT_M,
        );
        SceneFragments { world, payload: String::new() }
    }

    fn bind(&mut self, model: &MjModel) -> Result<(), EnvError> {
        let task = "press";
        let joint = grasp::find(model, task, MjtObjBase::mjOBJ_JOINT, "lever_slide")?;
        self.ids = Some(Ids {
            toaster_mocap: grasp::mocap(model, task, "toaster")?,
            lever_qpos: model.jnt_qposadr()[joint] as usize,
            press_site: grasp::find(model, task, MjtObjBase::mjOBJ_SITE, "press_point")?,
            fingers: Fingers::bind(model, task)?,
            obstacles: vec![
                grasp::find(model, task, MjtObjBase::mjOBJ_GEOM, "toaster_body")?,
                grasp::find(model, task, MjtObjBase::mjOBJ_GEOM, "table")?,
            ],
        });
        Ok(())
    }

    fn reset(&mut self, data: &mut MjData<Arc<MjModel>>, rng: &mut StdRng) -> Isometry3<f64> {
        let c = self.config.clone();
        let xy = layout::jitter(rng, c.toaster_center_in_base_m, c.toaster_xy_range_m);
        let yaw = layout::symmetric(rng, c.toaster_yaw_range_rad);
        let ids = self.ids().clone();
        grasp::place_mocap(data, ids.toaster_mocap, xy, yaw);
        data.qpos_mut()[ids.lever_qpos] = 0.0;
        self.latched = false;
        // The press point at rest, from the toaster pose (the model is not forwarded yet).
        let out = TOASTER_HALF_M[0] + PADDLE_HALF_M[0] + PRESS_POINT_OUT_M;
        let press = [xy[0] - out * yaw.cos(), xy[1] - out * yaw.sin()];
        let start = c.start.draw(rng, press, c.lever_rest_height_m);
        self.last_reset = PressReset {
            toaster_xy_in_base_m: xy,
            toaster_yaw_rad: yaw,
            tcp_start_in_base_m: start.0.into(),
            tool_start_yaw_rad: start.1,
        };
        tool_down_pose(start.0, start.1)
    }

    fn feature_names(&self) -> &'static [&'static str] {
        &FEATURE_NAMES
    }

    fn features(&self, data: &MjData<Arc<MjModel>>) -> Vec<f64> {
        let ids = self.ids();
        let tcp = ids.fingers.tcp_in_base(data).translation.vector;
        let press = Vector3::from(data.site_xpos()[ids.press_site]);
        let d = press - tcp;
        vec![d.x, d.y, d.z, self.travel_m(data)]
    }

    fn status(&mut self, data: &MjData<Arc<MjModel>>, _gripper_closed: bool) -> TaskStatus {
        let ids = self.ids().clone();
        self.latched = Self::pressed(self.travel_m(data), self.latched, &self.config);
        // The scan's object is empty: only the arm against the toaster's body and the table.
        let scan = grasp::scan_contacts(data, &ids.fingers, &[], &ids.obstacles);
        TaskStatus { success: self.latched, contact_force_n: scan.arm_on_obstacles_n }
    }

    fn reset_summary(&self) -> serde_json::Value {
        serde_json::to_value(self.last_reset).expect("the reset summary serialises")
    }
}

/// The fingertips sit this far below the TCP along the tool axis (assets/a1x.xml: the finger
/// boxes end 16 mm beyond the TCP site).
const FINGERTIP_BELOW_TCP_M: f64 = 0.016;

/// How a skilled operator presses the lever: line up above the press point, descend, and keep
/// pushing the fingertips a little below the paddle's top until the lever catches.
pub struct PressExpert {
    hover_height_m: f64,
    align_tolerance_m: f64,
    push_depth_m: f64,
    lever_travel_m: f64,
    translation_gain: f64,
    rotation_gain: f64,
    /// The action scaling (per-step maxima).
    control: ControlConfig,
}

struct Features {
    press: Vector3<f64>,
    travel_m: f64,
}

impl Features {
    fn of(observation: &Observation) -> Self {
        let f = &observation.task_features;
        Self { press: Vector3::new(f[0], f[1], f[2]), travel_m: f[3] }
    }

    fn lateral_m(&self) -> f64 {
        self.press.x.hypot(self.press.y)
    }

    /// Fingertip height above the press point.
    fn tip_height_m(&self) -> f64 {
        -self.press.z - FINGERTIP_BELOW_TCP_M
    }
}

impl PressExpert {
    pub fn new(config: &PressConfig, operator: &OperatorConfig, control: &ControlConfig) -> Self {
        Self {
            hover_height_m: 0.03,
            align_tolerance_m: 0.006,
            push_depth_m: 0.012,
            lever_travel_m: config.lever_travel_m,
            translation_gain: operator.translation_gain,
            rotation_gain: operator.rotation_gain,
            control: control.clone(),
        }
    }
}

impl TaskExpert for PressExpert {
    fn action(&self, observation: &Observation) -> Action {
        let f = Features::of(observation);
        // Off to the side and low: rise first rather than sweep into the paddle.
        let target_tip_height = if f.lateral_m() > self.align_tolerance_m {
            self.hover_height_m
        } else {
            -self.push_depth_m
        };
        let mut translation =
            Vector3::new(f.press.x, f.press.y, target_tip_height - f.tip_height_m());
        if f.lateral_m() > 2.0 * self.align_tolerance_m
            && f.tip_height_m() < 0.5 * self.hover_height_m
        {
            translation.x = 0.0;
            translation.y = 0.0;
        }
        let translation = translation * self.translation_gain;
        let rotation = tilt_correction_rad(&observation.tcp_in_base.rotation) * self.rotation_gain;
        super::scaled_action(&translation, &rotation, GripperCommand::Close, &self.control)
    }

    fn goal_distance_m(&self, observation: &Observation) -> f64 {
        let f = Features::of(observation);
        f.lateral_m() + f.tip_height_m().max(0.0) + (self.lever_travel_m - f.travel_m).max(0.0)
    }

    fn on_track(&self, observation: &Observation) -> bool {
        Features::of(observation).lateral_m() < 1.5 * self.align_tolerance_m
    }

    fn fine_phase(&self, observation: &Observation) -> bool {
        let f = Features::of(observation);
        f.lateral_m() < 2.0 * self.align_tolerance_m && f.tip_height_m() < self.hover_height_m
    }
}
