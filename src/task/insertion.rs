//! Insertion: a square peg held in the gripper goes into a square hole in a board.
//!
//! The peg is rigidly attached to gripper_link (the real task holds the block in a firm grasp
//! for the whole episode; grasp slip is not what this task is about), so the gripper is locked
//! closed. The board is a mocap body: static for physics, re-posed at every reset.
//!
//! Task features (end of the state vector), all in the base frame:
//! `peg_tip - hole_top_centre` (x, y, z, m) and the peg's yaw error about the vertical (rad,
//! wrapped to [-pi/4, pi/4) by the square's symmetry).

use serde::{Deserialize, Serialize};
use std::sync::Arc;

use mujoco_rs::prelude::*;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand::rngs::StdRng;

use super::{SceneFragments, Task, TaskExpert, TaskName, TaskStatus};
use crate::env::control::ControlConfig;
use crate::env::gripper::GripperCommand;
use crate::env::{Action, EnvError, Observation};
use crate::robot::workspace::{
    tilt_correction_rad, tool_down_pose, tool_yaw_rad, wrap_quarter_turn,
};
use crate::task::operator::OperatorConfig;

pub const FEATURE_NAMES: [&str; 4] = [
    "peg_tip_dx_from_hole_m",
    "peg_tip_dy_from_hole_m",
    "peg_tip_dz_from_board_top_m",
    "peg_yaw_error_rad",
];

const WALLS: [&str; 4] = ["board_wall_px", "board_wall_nx", "board_wall_py", "board_wall_ny"];

#[derive(Debug, Clone)]
struct Ids {
    board_mocap: usize,
    hole_site: usize,
    peg_tip_site: usize,
    peg_geom: usize,
    /// Board walls and the table: what the peg can press against.
    obstacle_geoms: Vec<usize>,
}

/// What the last reset drew.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct InsertionReset {
    pub board_xy_in_base_m: [f64; 2],
    pub board_yaw_rad: f64,
    pub tip_start_in_base_m: [f64; 3],
    pub tool_start_yaw_rad: f64,
}

pub struct Insertion {
    config: InsertionConfig,
    ids: Option<Ids>,
    last_reset: InsertionReset,
}

impl Insertion {
    pub fn new(config: InsertionConfig) -> Self {
        Self { config, ids: None, last_reset: InsertionReset::default() }
    }

    pub fn last_reset(&self) -> InsertionReset {
        self.last_reset
    }

    fn ids(&self) -> &Ids {
        self.ids.as_ref().expect("Insertion::bind runs when the env is built")
    }

    /// Peg tip relative to the hole's top centre, in the board frame.
    fn tip_in_hole_frame(&self, data: &MjData<Arc<MjModel>>) -> Vector3<f64> {
        let ids = self.ids();
        let tip = Vector3::from(data.site_xpos()[ids.peg_tip_site]);
        let hole = Vector3::from(data.site_xpos()[ids.hole_site]);
        let board_rotation = Matrix3::from_row_slice(&data.site_xmat()[ids.hole_site]);
        board_rotation.transpose() * (tip - hole)
    }
}

impl Task for Insertion {
    fn name(&self) -> TaskName {
        TaskName::Insertion
    }

    fn horizon_steps(&self) -> usize {
        self.config.horizon_steps
    }

    fn scene(&self) -> SceneFragments {
        let c = &self.config;
        let h = hole_half_m(&self.config);
        let b = c.board_half_size_m;
        let t = 0.5 * c.board_thickness_m;
        let peg_half = 0.5 * c.peg_side_m;
        let tip_x = crate::robot::arm::TCP_IN_GRIPPER_M[0] + c.peg_tip_beyond_tcp_m;
        let peg_center_x = tip_x - 0.5 * c.peg_length_m;
        let side_center = 0.5 * (h + b);
        let side_half = 0.5 * (b - h);
        let world = format!(
            r#"<body name="board" mocap="true" pos="{x} {y} 0">
      <geom name="board_wall_px" class="world" type="box" pos="{side_center} 0 {t}" size="{side_half} {b} {t}"/>
      <geom name="board_wall_nx" class="world" type="box" pos="-{side_center} 0 {t}" size="{side_half} {b} {t}"/>
      <geom name="board_wall_py" class="world" type="box" pos="0 {side_center} {t}" size="{h} {side_half} {t}"/>
      <geom name="board_wall_ny" class="world" type="box" pos="0 -{side_center} {t}" size="{h} {side_half} {t}"/>
      <site name="hole" pos="0 0 {top}" size="0.003" rgba="0.1 0.8 0.1 1"/>
    </body>"#,
            x = c.board_center_in_base_m[0],
            y = c.board_center_in_base_m[1],
            top = c.board_thickness_m,
        );
        let payload = format!(
            r#"<body name="peg" pos="{peg_center_x} 0 0">
                      <inertial pos="0 0 0" mass="0.05" diaginertia="0.00002 0.00002 0.00002"/>
                      <geom name="peg" type="box" size="{half_length} {peg_half} {peg_half}" rgba="0.9 0.5 0.1 1"/>
                      <site name="peg_tip" pos="{half_length} 0 0" size="0.003"/>
                    </body>"#,
            half_length = 0.5 * c.peg_length_m,
        );
        SceneFragments { world, payload }
    }

    fn bind(&mut self, model: &MjModel) -> Result<(), EnvError> {
        let find = |kind, name: &str| {
            model
                .name_to_id(kind, name)
                .ok_or_else(|| EnvError::Model(format!("insertion scene has no `{name}`")))
        };
        let board_body = find(MjtObjBase::mjOBJ_BODY, "board")?;
        let board_mocap = usize::try_from(model.body_mocapid()[board_body])
            .map_err(|_| EnvError::Model("body `board` must be a mocap body".into()))?;
        let mut obstacle_geoms = vec![find(MjtObjBase::mjOBJ_GEOM, "table")?];
        for wall in WALLS {
            obstacle_geoms.push(find(MjtObjBase::mjOBJ_GEOM, wall)?);
        }
        self.ids = Some(Ids {
            board_mocap,
            hole_site: find(MjtObjBase::mjOBJ_SITE, "hole")?,
            peg_tip_site: find(MjtObjBase::mjOBJ_SITE, "peg_tip")?,
            peg_geom: find(MjtObjBase::mjOBJ_GEOM, "peg")?,
            obstacle_geoms,
        });
        Ok(())
    }

    fn reset(
        &mut self,
        data: &mut MjData<Arc<MjModel>>,
        rng: &mut StdRng,
    ) -> nalgebra::Isometry3<f64> {
        let c = &self.config;
        let symmetric = |rng: &mut StdRng, half_range: f64| {
            if half_range > 0.0 { rng.random_range(-half_range..=half_range) } else { 0.0 }
        };
        let board_xy = [
            c.board_center_in_base_m[0] + symmetric(rng, c.board_xy_range_m[0]),
            c.board_center_in_base_m[1] + symmetric(rng, c.board_xy_range_m[1]),
        ];
        let board_yaw = symmetric(rng, c.board_yaw_range_rad);
        let tip_start = [
            c.board_center_in_base_m[0] + symmetric(rng, c.start_xy_range_m[0]),
            c.board_center_in_base_m[1] + symmetric(rng, c.start_xy_range_m[1]),
            c.board_thickness_m
                + rng.random_range(c.start_tip_height_m[0]..=c.start_tip_height_m[1]),
        ];
        let tool_yaw = symmetric(rng, c.start_yaw_range_rad);
        let board_mocap = self.ids().board_mocap;
        data.mocap_pos_mut()[board_mocap] = [board_xy[0], board_xy[1], 0.0];
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), board_yaw).into_inner();
        data.mocap_quat_mut()[board_mocap] = [q.w, q.i, q.j, q.k];
        self.last_reset = InsertionReset {
            board_xy_in_base_m: board_xy,
            board_yaw_rad: board_yaw,
            tip_start_in_base_m: tip_start,
            tool_start_yaw_rad: tool_yaw,
        };
        // With the tool pointing down, the TCP is straight above the tip.
        let tcp = Vector3::from(tip_start) + Vector3::new(0.0, 0.0, c.peg_tip_beyond_tcp_m);
        tool_down_pose(tcp, tool_yaw)
    }

    fn feature_names(&self) -> &'static [&'static str] {
        &FEATURE_NAMES
    }

    fn features(&self, data: &MjData<Arc<MjModel>>) -> Vec<f64> {
        let ids = self.ids();
        let tip = Vector3::from(data.site_xpos()[ids.peg_tip_site]);
        let hole = Vector3::from(data.site_xpos()[ids.hole_site]);
        let d = tip - hole;
        let peg_rotation = rotation_from_xmat(&data.site_xmat()[ids.peg_tip_site]);
        let board_rotation = rotation_from_xmat(&data.site_xmat()[ids.hole_site]);
        let board_yaw = board_rotation.euler_angles().2;
        let yaw_error = wrap_quarter_turn(tool_yaw_rad(&peg_rotation) - board_yaw);
        vec![d.x, d.y, d.z, yaw_error]
    }

    fn status(&mut self, data: &MjData<Arc<MjModel>>, _gripper_closed: bool) -> TaskStatus {
        let ids = self.ids();
        let tip = self.tip_in_hole_frame(data);
        let success = inserted(&tip, &self.config);
        let mut contact_force_n = 0.0;
        for (index, contact) in data.contact().iter().enumerate() {
            let [g1, g2] = [contact.geom[0] as usize, contact.geom[1] as usize];
            let involves_peg = g1 == ids.peg_geom || g2 == ids.peg_geom;
            let other = if g1 == ids.peg_geom { g2 } else { g1 };
            if involves_peg && ids.obstacle_geoms.contains(&other) {
                contact_force_n += data.contact_force(index)[0].abs();
            }
        }
        TaskStatus { success, contact_force_n }
    }

    fn reset_summary(&self) -> serde_json::Value {
        let r = self.last_reset;
        serde_json::json!({
            "board_xy_in_base_m": r.board_xy_in_base_m,
            "board_yaw_rad": r.board_yaw_rad,
            "tip_start_in_base_m": r.tip_start_in_base_m,
            "tool_start_yaw_rad": r.tool_start_yaw_rad,
        })
    }
}

/// Half the hole's side: (peg side + clearance) / 2.
pub fn hole_half_m(config: &InsertionConfig) -> f64 {
    0.5 * (config.peg_side_m + config.clearance_m)
}

/// Success: the peg tip, in the hole's frame (origin at the hole's top centre), is inside the
/// hole and at least `insertion_depth_m` below the board's top face. The simulation and the
/// real-arm env (from kinematics) both decide success with this.
pub fn inserted(tip_in_hole: &Vector3<f64>, config: &InsertionConfig) -> bool {
    let h = hole_half_m(config);
    tip_in_hole.x.abs() < h && tip_in_hole.y.abs() < h && tip_in_hole.z <= -config.insertion_depth_m
}

fn rotation_from_xmat(xmat: &[f64; 9]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
        Matrix3::from_row_slice(xmat),
    ))
}

/// How a skilled operator inserts the peg: line up above the hole at the approach height
/// (correcting yaw and tilt on the way), then descend, still centring.
pub struct InsertionExpert {
    insertion_depth_m: f64,
    approach_height_m: f64,
    align_tolerance_m: f64,
    on_track_lateral_m: f64,
    on_track_yaw_rad: f64,
    translation_gain: f64,
    rotation_gain: f64,
    /// The action scaling (per-step maxima).
    control: ControlConfig,
}

/// Yaw error below which the operator lets the peg descend.
const DESCEND_YAW_TOLERANCE_RAD: f64 = 0.04;

struct Features {
    dx: f64,
    dy: f64,
    dz: f64,
    yaw_error: f64,
}

impl Features {
    fn of(observation: &Observation) -> Self {
        let f = &observation.task_features;
        Self { dx: f[0], dy: f[1], dz: f[2], yaw_error: f[3] }
    }

    fn lateral_m(&self) -> f64 {
        self.dx.hypot(self.dy)
    }

    /// The tip has not entered the hole yet.
    fn above_hole(&self) -> bool {
        self.dz > -0.002
    }
}

impl InsertionExpert {
    pub fn new(
        insertion: &InsertionConfig,
        operator: &OperatorConfig,
        control: &ControlConfig,
    ) -> Self {
        Self {
            insertion_depth_m: insertion.insertion_depth_m,
            approach_height_m: operator.approach_height_m,
            align_tolerance_m: operator.align_tolerance_m,
            on_track_lateral_m: operator.on_track_lateral_m,
            on_track_yaw_rad: operator.on_track_yaw_rad,
            translation_gain: operator.translation_gain,
            rotation_gain: operator.rotation_gain,
            control: control.clone(),
        }
    }
}

impl TaskExpert for InsertionExpert {
    fn action(&self, observation: &Observation) -> Action {
        let f = Features::of(observation);
        let misaligned =
            f.lateral_m() > self.align_tolerance_m || f.yaw_error.abs() > DESCEND_YAW_TOLERANCE_RAD;
        let target_dz = if f.above_hole() && misaligned {
            self.approach_height_m
        } else {
            -(self.insertion_depth_m + 0.01)
        };
        let translation_m = Vector3::new(-f.dx, -f.dy, target_dz - f.dz) * self.translation_gain;
        let tilt_correction = tilt_correction_rad(&observation.tcp_in_base.rotation);
        let rotation_rad =
            (tilt_correction + Vector3::new(0.0, 0.0, -f.yaw_error)) * self.rotation_gain;
        super::scaled_action(&translation_m, &rotation_rad, GripperCommand::Close, &self.control)
    }

    fn goal_distance_m(&self, observation: &Observation) -> f64 {
        let f = Features::of(observation);
        f.lateral_m() + (f.dz + self.insertion_depth_m).abs()
    }

    fn on_track(&self, observation: &Observation) -> bool {
        let f = Features::of(observation);
        f.lateral_m() < self.on_track_lateral_m && f.yaw_error.abs() < self.on_track_yaw_rad
    }

    fn fine_phase(&self, observation: &Observation) -> bool {
        Features::of(observation).dz < self.approach_height_m + 0.015
    }
}

/// The peg-in-hole task (paper appendix, "Insertion").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InsertionConfig {
    /// Episode horizon T_max in env steps (10 s at 10 Hz; the paper's 400 is at its own rate).
    pub horizon_steps: usize,
    /// Side of the square peg.
    pub peg_side_m: f64,
    /// Length of the peg; it sticks out `peg_length_m - peg_grasp_depth_m` beyond the finger base.
    pub peg_length_m: f64,
    /// How far the peg tip sits beyond the TCP along the tool axis.
    pub peg_tip_beyond_tcp_m: f64,
    /// Hole side minus peg side (total, not per side).
    pub clearance_m: f64,
    /// Board thickness = hole depth.
    pub board_thickness_m: f64,
    /// Half width of the square board.
    pub board_half_size_m: f64,
    /// Success: peg tip at least this far below the board's top face, inside the hole.
    pub insertion_depth_m: f64,
    /// Nominal board centre on the table, base frame.
    pub board_center_in_base_m: [f64; 2],
    /// Board centre is drawn uniformly within +- this of nominal, per axis.
    pub board_xy_range_m: [f64; 2],
    /// Board yaw is drawn uniformly within +- this.
    pub board_yaw_range_rad: f64,
    /// Start: peg tip is this far above the board's top face, drawn uniformly in [min, max].
    pub start_tip_height_m: [f64; 2],
    /// Start: peg tip is within +- this of the nominal board centre, per axis.
    pub start_xy_range_m: [f64; 2],
    /// Start: tool yaw drawn uniformly within +- this.
    pub start_yaw_range_rad: f64,
}

impl Default for InsertionConfig {
    /// `[insertion]` of the task's embedded config file, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(
            crate::env::TaskName::Insertion.embedded_config(),
            "insertion",
        )
    }
}

impl InsertionConfig {
    /// The section's rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x >= 0.0)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> crate::util::validate::FieldCheck {
        crate::util::validate::at_least_one("insertion.horizon_steps", self.horizon_steps)?;
        if !(self.clearance_m >= 0.0) {
            return Err((
                "insertion.clearance_m",
                format!("must not be negative, got {}", self.clearance_m),
            ));
        }
        if !(self.insertion_depth_m > 0.0 && self.insertion_depth_m < self.board_thickness_m) {
            return Err((
                "insertion.insertion_depth_m",
                format!(
                    "must be in (0, board_thickness_m = {}), got {}",
                    self.board_thickness_m, self.insertion_depth_m
                ),
            ));
        }
        if !(self.peg_side_m + self.clearance_m < 2.0 * self.board_half_size_m) {
            return Err((
                "insertion.board_half_size_m",
                "the hole must fit inside the board".into(),
            ));
        }
        if !(self.start_tip_height_m[0] <= self.start_tip_height_m[1]
            && self.start_tip_height_m[0] > 0.0)
        {
            return Err((
                "insertion.start_tip_height_m",
                "must be [min, max] with 0 < min <= max".into(),
            ));
        }
        Ok(())
    }
}
