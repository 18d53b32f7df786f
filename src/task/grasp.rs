//! What the learned-gripper tasks (pick, pick & place, assembly) share: free objects, the
//! finger contacts that say an object is grasped, the common layout of their task features,
//! and the skilled operator's phase-by-phase grasping strategy.
//!
//! Task features of a grasp task start with [`GRASP_FEATURE_NAMES`], all in the base frame:
//! the object's grasp point relative to the TCP (x, y, z, m), the tool's yaw error against the
//! object's grasp yaw (rad, wrapped by the object's symmetry), the goal relative to the grasp
//! point (x, y, z, m: where the task wants the grasp point to go), and whether the object is
//! held (1 when both fingers touch it, else 0). A task may append its own entries.

use std::sync::Arc;

use mujoco_rs::prelude::*;
use nalgebra::{Isometry3, Matrix3, UnitQuaternion, Vector3};

use crate::env::control::ControlConfig;
use crate::env::gripper::GripperCommand;
use crate::env::{Action, EnvError, Observation};
use crate::robot::workspace::{tilt_correction_rad, tool_yaw_rad, wrap_symmetric};
use crate::task::operator::OperatorConfig;

/// The common head of every grasp task's feature vector (see the module docs).
pub const GRASP_FEATURE_NAMES: [&str; 8] = [
    "object_dx_from_tcp_m",
    "object_dy_from_tcp_m",
    "object_dz_from_tcp_m",
    "tool_yaw_error_to_object_rad",
    "goal_dx_from_object_m",
    "goal_dy_from_object_m",
    "goal_dz_from_object_m",
    "object_grasped",
];

/// Looks up a named model element, with an error naming the task and the element.
pub fn find(model: &MjModel, task: &str, kind: MjtObjBase, name: &str) -> Result<usize, EnvError> {
    model
        .name_to_id(kind, name)
        .ok_or_else(|| EnvError::Model(format!("{task} scene has no `{name}`")))
}

/// The mocap index of a mocap body.
pub fn mocap(model: &MjModel, task: &str, body_name: &str) -> Result<usize, EnvError> {
    let body = find(model, task, MjtObjBase::mjOBJ_BODY, body_name)?;
    usize::try_from(model.body_mocapid()[body])
        .map_err(|_| EnvError::Model(format!("{task}: body `{body_name}` must be a mocap body")))
}

/// Places a mocap body at `xy` on the table (z = 0), yawed by `yaw_rad`.
pub fn place_mocap(data: &mut MjData<Arc<MjModel>>, mocap: usize, xy: [f64; 2], yaw_rad: f64) {
    data.mocap_pos_mut()[mocap] = [xy[0], xy[1], 0.0];
    data.mocap_quat_mut()[mocap] = yaw_quaternion_wxyz(yaw_rad);
}

fn yaw_quaternion_wxyz(yaw_rad: f64) -> [f64; 4] {
    let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad).into_inner();
    [q.w, q.i, q.j, q.k]
}

/// The heading (rad) of a frame's +x axis in the base frame's xy plane, from its row-major
/// rotation matrix.
pub fn heading_rad(xmat: &[f64; 9]) -> f64 {
    let r = Matrix3::from_row_slice(xmat);
    r[(1, 0)].atan2(r[(0, 0)])
}

/// A body on a free joint: a movable object.
#[derive(Debug, Clone)]
pub struct FreeObject {
    pub body: usize,
    qpos: usize,
    qvel: usize,
    /// Every geom of the body.
    pub geoms: Vec<usize>,
}

impl FreeObject {
    pub fn bind(model: &MjModel, task: &str, body_name: &str) -> Result<Self, EnvError> {
        let body = find(model, task, MjtObjBase::mjOBJ_BODY, body_name)?;
        let joint = usize::try_from(model.body_jntadr()[body]).map_err(|_| {
            EnvError::Model(format!("{task}: body `{body_name}` needs a free joint"))
        })?;
        let geoms = (0..model.ngeom() as usize)
            .filter(|&g| model.geom_bodyid()[g] as usize == body)
            .collect();
        Ok(Self {
            body,
            qpos: model.jnt_qposadr()[joint] as usize,
            qvel: model.jnt_dofadr()[joint] as usize,
            geoms,
        })
    }

    /// Puts the object at `position_m` (its body origin), yawed by `yaw_rad`, at rest.
    pub fn place(&self, data: &mut MjData<Arc<MjModel>>, position_m: [f64; 3], yaw_rad: f64) {
        let q = yaw_quaternion_wxyz(yaw_rad);
        let qpos = data.qpos_mut();
        qpos[self.qpos..self.qpos + 3].copy_from_slice(&position_m);
        qpos[self.qpos + 3..self.qpos + 7].copy_from_slice(&q);
        data.qvel_mut()[self.qvel..self.qvel + 6].fill(0.0);
    }

    pub fn position(&self, data: &MjData<Arc<MjModel>>) -> Vector3<f64> {
        Vector3::from(data.xpos()[self.body])
    }

    /// Heading of the body's +x axis (its long axis, by the tasks' convention).
    pub fn heading_rad(&self, data: &MjData<Arc<MjModel>>) -> f64 {
        heading_rad(&data.xmat()[self.body])
    }

    /// Linear speed of the body origin (m/s).
    pub fn speed_m_per_s(&self, data: &MjData<Arc<MjModel>>) -> f64 {
        let v = &data.qvel()[self.qvel..self.qvel + 3];
        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
    }
}

/// The gripper's finger geoms, every other geom of the arm (for contact tests) and the TCP.
#[derive(Debug, Clone)]
pub struct Fingers {
    pub pads: [usize; 2],
    tcp_site: usize,
    /// Every arm geom (fingers included): what may press against the scene.
    pub arm_geoms: Vec<usize>,
}

impl Fingers {
    pub fn bind(model: &MjModel, task: &str) -> Result<Self, EnvError> {
        let pads = [
            find(model, task, MjtObjBase::mjOBJ_GEOM, "finger1")?,
            find(model, task, MjtObjBase::mjOBJ_GEOM, "finger2")?,
        ];
        // Arm geoms are the collision class with contype 1 / conaffinity 0 (assets/a1x.xml).
        let arm_geoms = (0..model.ngeom() as usize)
            .filter(|&g| model.geom_contype()[g] == 1 && model.geom_conaffinity()[g] == 0)
            .collect();
        Ok(Self { pads, arm_geoms, tcp_site: find(model, task, MjtObjBase::mjOBJ_SITE, "tcp")? })
    }

    pub fn tcp_in_base(&self, data: &MjData<Arc<MjModel>>) -> Isometry3<f64> {
        crate::env::bodies::site_pose(data, self.tcp_site)
    }
}

/// One scan of the contacts: what the fingers touch and how hard the arm presses on the scene.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ContactScan {
    /// Each finger touches the object.
    pub finger_on_object: [bool; 2],
    /// Normal force between arm geoms and the `obstacles` (N), summed.
    pub arm_on_obstacles_n: f64,
}

impl ContactScan {
    pub fn grasped(&self) -> bool {
        self.finger_on_object[0] && self.finger_on_object[1]
    }
}

/// Scans the contacts for `object`'s geoms against the fingers, and the arm against `obstacles`.
pub fn scan_contacts(
    data: &MjData<Arc<MjModel>>,
    fingers: &Fingers,
    object: &[usize],
    obstacles: &[usize],
) -> ContactScan {
    let mut scan = ContactScan::default();
    for (index, contact) in data.contact().iter().enumerate() {
        let [g1, g2] = [contact.geom[0] as usize, contact.geom[1] as usize];
        for (a, b) in [(g1, g2), (g2, g1)] {
            if object.contains(&b) {
                for (finger, pad) in fingers.pads.iter().enumerate() {
                    scan.finger_on_object[finger] |= a == *pad;
                }
            }
            if fingers.arm_geoms.contains(&a) && obstacles.contains(&b) {
                scan.arm_on_obstacles_n += data.contact_force(index)[0].abs();
            }
        }
    }
    scan
}

/// The common feature head (see the module docs). `grasp_yaw_rad` is the tool yaw at which
/// the fingers close across the object; `symmetry_rad` the turn after which the object looks
/// the same to the fingers (pi for a two-finger grasp of a long object, pi/2 for a square).
pub fn grasp_features(
    tcp_in_base: &Vector3<f64>,
    tool_rotation: &UnitQuaternion<f64>,
    grasp_point_in_base: &Vector3<f64>,
    grasp_yaw_rad: f64,
    symmetry_rad: f64,
    goal_in_base: &Vector3<f64>,
    grasped: bool,
) -> [f64; 8] {
    let o = grasp_point_in_base - tcp_in_base;
    let yaw_error = wrap_symmetric(tool_yaw_rad(tool_rotation) - grasp_yaw_rad, symmetry_rad);
    let h = goal_in_base - grasp_point_in_base;
    [o.x, o.y, o.z, yaw_error, h.x, h.y, h.z, if grasped { 1.0 } else { 0.0 }]
}

/// The common feature head read back from an observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspFeatures {
    /// Grasp point - TCP.
    pub object: Vector3<f64>,
    pub yaw_error_rad: f64,
    /// Goal - grasp point.
    pub goal: Vector3<f64>,
    pub grasped: bool,
}

impl GraspFeatures {
    pub fn of(observation: &Observation) -> Self {
        let f = &observation.task_features;
        Self {
            object: Vector3::new(f[0], f[1], f[2]),
            yaw_error_rad: f[3],
            goal: Vector3::new(f[4], f[5], f[6]),
            grasped: f[7] > 0.5,
        }
    }

    /// Height of the TCP above the grasp point.
    fn tcp_height_m(&self) -> f64 {
        -self.object.z
    }

    fn object_lateral_m(&self) -> f64 {
        self.object.x.hypot(self.object.y)
    }

    fn goal_lateral_m(&self) -> f64 {
        self.goal.x.hypot(self.goal.y)
    }
}

/// A closed gripper narrower than this (m, the width measured as the fingers' joint travel)
/// holds nothing: the grasp missed or slipped.
pub const EMPTY_GRIP_WIDTH_M: f64 = 0.003;

/// A skilled operator's grasping numbers for one task.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspStrategy {
    /// TCP height above the grasp point while lining up (approach), m.
    pub hover_height_m: f64,
    /// TCP height above the grasp point at which the fingers close, m.
    pub grasp_height_m: f64,
    /// Lateral error and yaw error below which the TCP descends onto the object.
    pub align_tolerance_m: f64,
    pub yaw_tolerance_rad: f64,
    /// Height error at the grasp height below which the fingers close, m.
    pub close_tolerance_m: f64,
    /// Carried objects are lifted this far above the goal height before moving across, m.
    pub transport_clearance_m: f64,
    /// Lateral error to the goal below which a carried object descends onto it, m.
    pub goal_align_tolerance_m: f64,
    /// The object is released within this distance of the goal; `None`: never released (pick).
    pub release_tolerance_m: Option<f64>,
    /// A released object within this distance of the goal is placed: back away rather than
    /// grasp it again (it settles below the release point).
    pub placed_tolerance_m: f64,
    /// A takeover while carrying hands back once the object is over the goal (true), or only
    /// once it is released there (false: the placing itself is the delicate part, as seating
    /// a ring on a peg is).
    pub hand_back_over_goal: bool,
}

/// How a skilled operator picks and places: line up above the object (correcting yaw and
/// tilt), descend, close, lift to the transport height, move over the goal, descend, release,
/// back away. Each phase is read off the observation (no hidden state), so the same expert
/// demonstrates, judges a policy's progress, and takes over in any phase.
pub struct GraspExpert {
    strategy: GraspStrategy,
    translation_gain: f64,
    rotation_gain: f64,
    /// The action scaling (per-step maxima).
    control: ControlConfig,
}

/// The phase a grasp task is in, as the operator reads it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraspPhase {
    /// Open, moving over the object and lining up.
    Approach,
    /// Lined up, descending to the grasp height (closing at it).
    Descend,
    /// Closing: the fingers are still on their way in (hold still).
    Close,
    /// The fingers closed on nothing (a missed or slipped grasp): open and back off.
    Regrasp,
    /// Holding the object, taking it to the goal.
    Carry,
    /// Holding the object at the goal: let go.
    Release,
    /// Released at the goal: back away.
    Retreat,
}

impl GraspExpert {
    pub fn new(
        strategy: GraspStrategy,
        operator: &OperatorConfig,
        control: &ControlConfig,
    ) -> Self {
        Self {
            strategy,
            translation_gain: operator.translation_gain,
            rotation_gain: operator.rotation_gain,
            control: control.clone(),
        }
    }

    fn at_goal(&self, f: &GraspFeatures) -> bool {
        self.strategy.release_tolerance_m.is_some_and(|tolerance| f.goal.norm() < tolerance)
    }

    fn placed(&self, f: &GraspFeatures) -> bool {
        self.strategy.release_tolerance_m.is_some()
            && f.goal.norm() < self.strategy.placed_tolerance_m
    }

    fn lined_up(&self, f: &GraspFeatures) -> bool {
        f.object_lateral_m() < self.strategy.align_tolerance_m
            && f.yaw_error_rad.abs() < self.strategy.yaw_tolerance_rad
    }

    pub fn phase(&self, observation: &Observation) -> GraspPhase {
        let f = GraspFeatures::of(observation);
        let closed = observation.gripper_closed;
        match (f.grasped, closed) {
            (true, true) if self.at_goal(&f) => GraspPhase::Release,
            (true, true) => GraspPhase::Carry,
            (false, true) if observation.gripper_width_m > EMPTY_GRIP_WIDTH_M => GraspPhase::Close,
            (false, true) => GraspPhase::Regrasp,
            (_, false) if self.placed(&f) => GraspPhase::Retreat,
            (_, false) if self.lined_up(&f) => GraspPhase::Descend,
            (_, false) => GraspPhase::Approach,
        }
    }

    /// The TCP displacement (m, base frame) the operator aims for, and whether it wants the
    /// gripper closed.
    fn plan(&self, observation: &Observation) -> (Vector3<f64>, bool) {
        let s = &self.strategy;
        let f = GraspFeatures::of(observation);
        let up_to = |height_m: f64| Vector3::new(0.0, 0.0, (height_m - f.tcp_height_m()).max(0.0));
        match self.phase(observation) {
            GraspPhase::Approach => {
                let rise = s.hover_height_m - f.tcp_height_m();
                // Low and far off: rise before moving across, so as not to sweep the scene.
                if f.tcp_height_m() < 0.5 * s.hover_height_m
                    && f.object_lateral_m() > 2.0 * s.align_tolerance_m
                {
                    (Vector3::new(0.0, 0.0, rise), false)
                } else {
                    (Vector3::new(f.object.x, f.object.y, rise), false)
                }
            }
            GraspPhase::Descend => {
                let dz = s.grasp_height_m - f.tcp_height_m();
                let close = dz.abs() < s.close_tolerance_m;
                (Vector3::new(f.object.x, f.object.y, dz), close)
            }
            GraspPhase::Close => (Vector3::zeros(), true),
            GraspPhase::Regrasp => (up_to(s.hover_height_m), false),
            GraspPhase::Carry => {
                let rise = f.goal.z + s.transport_clearance_m;
                if f.goal_lateral_m() > s.goal_align_tolerance_m {
                    if rise > 0.01 {
                        (Vector3::new(0.0, 0.0, rise), true)
                    } else {
                        (Vector3::new(f.goal.x, f.goal.y, rise), true)
                    }
                } else {
                    (f.goal, true)
                }
            }
            GraspPhase::Release => (Vector3::zeros(), false),
            GraspPhase::Retreat => (up_to(s.hover_height_m), false),
        }
    }
}

impl super::TaskExpert for GraspExpert {
    fn action(&self, observation: &Observation) -> Action {
        let (translation_m, want_closed) = self.plan(observation);
        let f = GraspFeatures::of(observation);
        let yaw = match self.phase(observation) {
            GraspPhase::Approach | GraspPhase::Descend => -f.yaw_error_rad,
            _ => 0.0,
        };
        let rotation_rad = (tilt_correction_rad(&observation.tcp_in_base.rotation)
            + Vector3::new(0.0, 0.0, yaw))
            * self.rotation_gain;
        let translation_m = translation_m * self.translation_gain;
        super::scaled_action(
            &translation_m,
            &rotation_rad,
            GripperCommand::towards(observation.gripper_closed, want_closed),
            &self.control,
        )
    }

    fn goal_distance_m(&self, observation: &Observation) -> f64 {
        let f = GraspFeatures::of(observation);
        if f.grasped { f.goal.norm() } else { f.object.norm() + f.goal.norm() }
    }

    /// A person who takes over before the grasp makes the grasp: control goes back only once
    /// the object is held and lifted clear (or, when carrying, once it is over the goal), so
    /// a takeover always moves the task past the step that went wrong.
    fn on_track(&self, observation: &Observation) -> bool {
        let s = &self.strategy;
        let f = GraspFeatures::of(observation);
        match self.phase(observation) {
            GraspPhase::Approach
            | GraspPhase::Descend
            | GraspPhase::Close
            | GraspPhase::Regrasp => false,
            // Pick: lifting is the task, so the operator finishes it. Carrying to a goal: back
            // once the object is over the goal, where the strategy allows it.
            GraspPhase::Carry => {
                s.release_tolerance_m.is_some()
                    && s.hand_back_over_goal
                    && f.goal_lateral_m() < s.goal_align_tolerance_m
            }
            GraspPhase::Release | GraspPhase::Retreat => true,
        }
    }

    fn fine_phase(&self, observation: &Observation) -> bool {
        let f = GraspFeatures::of(observation);
        match self.phase(observation) {
            GraspPhase::Descend | GraspPhase::Close => true,
            GraspPhase::Carry => f.goal_lateral_m() < self.strategy.goal_align_tolerance_m,
            GraspPhase::Release => true,
            _ => false,
        }
    }

    /// The gripper the policy's command leaves is not the one the operator wants here: closed
    /// before the grasp height or on nothing, open while carrying, still closed at the goal.
    /// A state, not an event, so it lasts until corrected and the reaction delay applies.
    fn gripper_deviation(&self, observation: &Observation, policy_action: &Action) -> bool {
        let resulting_closed =
            GripperCommand::from_action(policy_action.gripper()).apply(observation.gripper_closed);
        let (_, want_closed) = self.plan(observation);
        resulting_closed != want_closed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetric_wrapping() {
        let pi = std::f64::consts::PI;
        assert!((wrap_symmetric(0.9 * pi, pi) + 0.1 * pi).abs() < 1e-12);
        assert!((wrap_symmetric(-0.3, pi) + 0.3).abs() < 1e-12);
        assert!((wrap_symmetric(0.6 * pi, pi / 2.0) - 0.1 * pi).abs() < 1e-12);
    }

    #[test]
    fn heading_of_a_yawed_frame() {
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7).to_rotation_matrix();
        let m = r.matrix();
        let xmat = [
            m[(0, 0)],
            m[(0, 1)],
            m[(0, 2)],
            m[(1, 0)],
            m[(1, 1)],
            m[(1, 2)],
            m[(2, 0)],
            m[(2, 1)],
            m[(2, 2)],
        ];
        assert!((heading_rad(&xmat) - 0.7).abs() < 1e-12);
    }
}
