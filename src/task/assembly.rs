//! Assembly: a fixture board with three vertical pegs; a red component sits on the third peg.
//! Lift it off, move it to the second (middle) peg and seat it there (paper appendix,
//! "Assembly").
//!
//! The board and its pegs are one mocap body (the fixture); the component is a free square
//! ring built from four boxes (MuJoCo collides a mesh by its convex hull, which would fill the
//! hole). The gripper is learned. Success: the ring seated on the second peg (the peg inside
//! the ring's hole, the ring within `seat_tolerance_m` of its seated height), released (gripper
//! open, no finger touching it), still, for `stable_steps` consecutive steps.
//!
//! Task features: [`GRASP_FEATURE_NAMES`] (the ring's centre as grasp point, the goal just
//! above its seat on the second peg), then the ring centre's offset from the third peg's axis
//! (x, y, m), which says whether it is still on its start peg.

use std::sync::Arc;

use mujoco_rs::prelude::*;
use nalgebra::Vector3;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use super::grasp::{self, ContactScan, Fingers, FreeObject, GRASP_FEATURE_NAMES, GraspStrategy};
use super::layout::{self, StartRange};
use super::{SceneFragments, Task, TaskName, TaskStatus};
use crate::env::EnvError;
use crate::robot::workspace::tool_down_pose;

pub const FEATURE_NAMES: [&str; 10] = [
    GRASP_FEATURE_NAMES[0],
    GRASP_FEATURE_NAMES[1],
    GRASP_FEATURE_NAMES[2],
    GRASP_FEATURE_NAMES[3],
    GRASP_FEATURE_NAMES[4],
    GRASP_FEATURE_NAMES[5],
    GRASP_FEATURE_NAMES[6],
    GRASP_FEATURE_NAMES[7],
    "ring_dx_from_start_peg_m",
    "ring_dy_from_start_peg_m",
];

/// The assembly task's table (`[assembly]` in a config file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AssemblyConfig {
    /// Episode horizon T_max, env steps.
    pub horizon_steps: usize,
    /// Nominal board centre (the second peg), base frame, m.
    pub board_center_in_base_m: [f64; 2],
    /// Board centre drawn within +- this of nominal, per axis, m.
    pub board_xy_range_m: [f64; 2],
    /// Board yaw drawn within +- this, rad.
    pub board_yaw_range_rad: f64,
    /// Distance between neighbouring pegs, m.
    pub peg_spacing_m: f64,
    /// Peg radius and height above the board, m.
    pub peg_radius_m: f64,
    pub peg_height_m: f64,
    /// Ring: outer half width, wall thickness, half height (m), mass (kg).
    pub ring_half_width_m: f64,
    pub ring_wall_m: f64,
    pub ring_half_height_m: f64,
    pub ring_mass_kg: f64,
    /// The ring's yaw on its start peg, relative to the board, within +- this, rad.
    pub ring_yaw_range_rad: f64,
    /// Success: the second peg inside the ring's hole (which a seated ring's play allows up to
    /// the hole clearance, ring half width less wall less peg radius, per axis of the ring),
    /// the ring centre within this of its seated height, m ...
    pub seat_tolerance_m: f64,
    /// ... slower than this ...
    pub rest_speed_m_per_s: f64,
    /// ... for this many consecutive steps, released.
    pub stable_steps: usize,
    /// Where the TCP starts: height above the board's top, x/y around the board centre, tool yaw.
    pub start: StartRange,
}

impl Default for AssemblyConfig {
    /// `[assembly]` of the task's embedded config file, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::env::TaskName::Assembly.embedded_config(), "assembly")
    }
}

impl AssemblyConfig {
    /// Checks the table's own rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > y)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.horizon_steps == 0 || self.stable_steps == 0 {
            return Err((
                "assembly.horizon_steps",
                "horizon_steps and stable_steps must be at least 1".into(),
            ));
        }
        self.start.validate([
            "assembly.start.height_m",
            "assembly.start.xy_range_m",
            "assembly.start.yaw_range_rad",
        ])?;
        layout::check_positive(&[
            ("assembly.peg_spacing_m", self.peg_spacing_m),
            ("assembly.peg_radius_m", self.peg_radius_m),
            ("assembly.peg_height_m", self.peg_height_m),
            ("assembly.ring_half_width_m", self.ring_half_width_m),
            ("assembly.ring_wall_m", self.ring_wall_m),
            ("assembly.ring_half_height_m", self.ring_half_height_m),
            ("assembly.ring_mass_kg", self.ring_mass_kg),
            ("assembly.seat_tolerance_m", self.seat_tolerance_m),
            ("assembly.rest_speed_m_per_s", self.rest_speed_m_per_s),
        ])?;
        if !(self.hole_clearance_m() > 0.0) {
            return Err((
                "assembly.ring_wall_m",
                "the ring's hole (half width less wall) must be wider than the peg radius".into(),
            ));
        }
        if !(self.peg_spacing_m > 2.0 * self.ring_half_width_m) {
            return Err((
                "assembly.peg_spacing_m",
                "pegs must be further apart than the ring is wide".into(),
            ));
        }
        Ok(())
    }

    /// How far the ring can slide on a peg along each of its axes from centred: the hole's
    /// half width (ring half width less wall) less the peg radius, m.
    pub fn hole_clearance_m(&self) -> f64 {
        self.ring_half_width_m - self.ring_wall_m - self.peg_radius_m
    }
}

/// Board thickness (its top is the pegs' base), m.
const BOARD_THICKNESS_M: f64 = 0.01;
/// The ring is released this far above its seat.
const RELEASE_HEIGHT_M: f64 = 0.006;
/// How far past the hole clearance the peg may read inside the ring: soft contacts let the
/// peg press about a millimetre into a wall.
const SEAT_CONTACT_SLACK_M: f64 = 0.001;

#[derive(Debug, Clone)]
struct Ids {
    board_mocap: usize,
    obstacles: Vec<usize>,
    ring: FreeObject,
    fingers: Fingers,
}

/// What the last reset drew.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct AssemblyReset {
    pub board_xy_in_base_m: [f64; 2],
    pub board_yaw_rad: f64,
    pub ring_yaw_rad: f64,
    pub tcp_start_in_base_m: [f64; 3],
    pub tool_start_yaw_rad: f64,
}

/// The measured quantities the success rule reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeatState {
    /// The target peg's axis from the ring centre, along the ring's own x and y axes, m.
    pub peg_in_ring_m: [f64; 2],
    /// Ring centre height above its seated height, m.
    pub height_above_seat_m: f64,
    pub speed_m_per_s: f64,
    pub gripper_closed: bool,
    pub fingers_touching: bool,
}

pub struct Assembly {
    config: AssemblyConfig,
    ids: Option<Ids>,
    last_reset: AssemblyReset,
    stable_steps: usize,
}

impl Assembly {
    pub fn new(config: AssemblyConfig) -> Self {
        Self { config, ids: None, last_reset: AssemblyReset::default(), stable_steps: 0 }
    }

    fn ids(&self) -> &Ids {
        self.ids.as_ref().expect("Assembly::bind runs when the env is built")
    }

    /// Peg `index` (1, 2 or 3) at the ring's seated height, base frame.
    fn seat(&self, data: &MjData<Arc<MjModel>>, index: usize) -> Vector3<f64> {
        let mocap = self.ids().board_mocap;
        let board = crate::env::bodies::pose(data.mocap_pos()[mocap], data.mocap_quat()[mocap]);
        let local = nalgebra::Point3::new(
            (index as f64 - 2.0) * self.config.peg_spacing_m,
            0.0,
            BOARD_THICKNESS_M + self.config.ring_half_height_m,
        );
        (board * local).coords
    }

    fn scan(&self, data: &MjData<Arc<MjModel>>) -> ContactScan {
        let ids = self.ids();
        grasp::scan_contacts(data, &ids.fingers, &ids.ring.geoms, &ids.obstacles)
    }

    /// Seated this step (before the stability count).
    ///
    /// The ring's hole is square and wider than the peg, so a seated ring sits anywhere the
    /// hole's walls allow: up to the clearance along each of its axes (further along its
    /// diagonal). At the seated height the peg is either inside the hole or the ring is on the
    /// board beside it, a ring half width plus a peg radius away; the clearance test tells them
    /// apart, and the height test tells a seated ring from one resting on the peg top.
    pub fn seated(state: &SeatState, config: &AssemblyConfig) -> bool {
        let play_m = config.hole_clearance_m() + SEAT_CONTACT_SLACK_M;
        state.peg_in_ring_m.iter().all(|offset| offset.abs() < play_m)
            && state.height_above_seat_m.abs() < config.seat_tolerance_m
            && state.speed_m_per_s < config.rest_speed_m_per_s
            && !state.gripper_closed
            && !state.fingers_touching
    }

    pub fn strategy(config: &AssemblyConfig) -> GraspStrategy {
        let hole_clearance_m = config.hole_clearance_m();
        GraspStrategy {
            hover_height_m: 0.05,
            grasp_height_m: 0.008,
            align_tolerance_m: 0.004,
            yaw_tolerance_rad: 0.06,
            close_tolerance_m: 0.004,
            // The ring's bottom clears the peg tops by a centimetre.
            transport_clearance_m: config.peg_height_m + 0.01 - RELEASE_HEIGHT_M,
            goal_align_tolerance_m: (0.5 * hole_clearance_m).min(0.003),
            release_tolerance_m: Some(0.004),
            hand_back_over_goal: false,
            placed_tolerance_m: 0.012,
        }
    }

    fn seat_state(
        &self,
        data: &MjData<Arc<MjModel>>,
        scan: &ContactScan,
        gripper_closed: bool,
    ) -> SeatState {
        let ring = self.ids().ring.position(data);
        let seat = self.seat(data, 2);
        let (sin, cos) = self.ids().ring.heading_rad(data).sin_cos();
        let peg = seat.xy() - ring.xy();
        SeatState {
            peg_in_ring_m: [cos * peg.x + sin * peg.y, -sin * peg.x + cos * peg.y],
            height_above_seat_m: ring.z - seat.z,
            speed_m_per_s: self.ids().ring.speed_m_per_s(data),
            gripper_closed,
            fingers_touching: scan.finger_on_object[0] || scan.finger_on_object[1],
        }
    }
}

impl Task for Assembly {
    fn name(&self) -> TaskName {
        TaskName::Assembly
    }

    fn horizon_steps(&self) -> usize {
        self.config.horizon_steps
    }

    fn scene(&self) -> SceneFragments {
        let c = &self.config;
        let half_thickness = 0.5 * BOARD_THICKNESS_M;
        let mut pegs = String::new();
        for index in 1..=3 {
            pegs.push_str(&format!(
                r#"
      <geom name="peg{index}" class="world" type="cylinder" pos="{x} 0 {z}" size="{r} {h}" rgba="0.7 0.7 0.72 1"/>"#,
                x = (index as f64 - 2.0) * c.peg_spacing_m,
                z = BOARD_THICKNESS_M + 0.5 * c.peg_height_m,
                r = c.peg_radius_m,
                h = 0.5 * c.peg_height_m,
            ));
        }
        let (w, t, hh) = (c.ring_half_width_m, 0.5 * c.ring_wall_m, c.ring_half_height_m);
        let inner = w - c.ring_wall_m;
        let wall_mass = 0.25 * c.ring_mass_kg;
        let world = format!(
            r#"<body name="fixture" mocap="true" pos="{bx} {by} 0">
      <geom name="fixture_board" class="world" type="box" pos="0 0 {half_thickness}" size="{board_x} 0.035 {half_thickness}" rgba="0.3 0.3 0.35 1"/>{pegs}
    </body>
    <body name="ring" pos="{bx} {by} 0.3">
      <freejoint/>
      <geom name="ring_py" class="object" type="box" pos="0 {wall_c} 0" size="{w} {t} {hh}" mass="{wall_mass}" rgba="0.85 0.1 0.1 1"/>
      <geom name="ring_ny" class="object" type="box" pos="0 -{wall_c} 0" size="{w} {t} {hh}" mass="{wall_mass}" rgba="0.85 0.1 0.1 1"/>
      <geom name="ring_px" class="object" type="box" pos="{wall_c} 0 0" size="{t} {inner} {hh}" mass="{wall_mass}" rgba="0.85 0.1 0.1 1"/>
      <geom name="ring_nx" class="object" type="box" pos="-{wall_c} 0 0" size="{t} {inner} {hh}" mass="{wall_mass}" rgba="0.85 0.1 0.1 1"/>
    </body>"#,
            bx = c.board_center_in_base_m[0],
            by = c.board_center_in_base_m[1],
            board_x = c.peg_spacing_m + 0.035,
            wall_c = w - t,
        );
        SceneFragments { world, payload: String::new() }
    }

    fn bind(&mut self, model: &MjModel) -> Result<(), EnvError> {
        let task = "assembly";
        let mut obstacles = vec![
            grasp::find(model, task, MjtObjBase::mjOBJ_GEOM, "table")?,
            grasp::find(model, task, MjtObjBase::mjOBJ_GEOM, "fixture_board")?,
        ];
        for index in 1..=3 {
            obstacles.push(grasp::find(
                model,
                task,
                MjtObjBase::mjOBJ_GEOM,
                &format!("peg{index}"),
            )?);
        }
        self.ids = Some(Ids {
            board_mocap: grasp::mocap(model, task, "fixture")?,
            obstacles,
            ring: FreeObject::bind(model, task, "ring")?,
            fingers: Fingers::bind(model, task)?,
        });
        Ok(())
    }

    fn reset(
        &mut self,
        data: &mut MjData<Arc<MjModel>>,
        rng: &mut StdRng,
    ) -> nalgebra::Isometry3<f64> {
        let c = self.config.clone();
        let board_xy = layout::jitter(rng, c.board_center_in_base_m, c.board_xy_range_m);
        let board_yaw = layout::symmetric(rng, c.board_yaw_range_rad);
        let ring_yaw = board_yaw + layout::symmetric(rng, c.ring_yaw_range_rad);
        let ids = self.ids().clone();
        grasp::place_mocap(data, ids.board_mocap, board_xy, board_yaw);
        let seat = self.seat(data, 3);
        ids.ring.place(data, seat.into(), ring_yaw);
        self.stable_steps = 0;
        let start = c.start.draw(rng, board_xy, BOARD_THICKNESS_M);
        self.last_reset = AssemblyReset {
            board_xy_in_base_m: board_xy,
            board_yaw_rad: board_yaw,
            ring_yaw_rad: ring_yaw,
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
        let tcp = ids.fingers.tcp_in_base(data);
        let ring = ids.ring.position(data);
        let goal = self.seat(data, 2) + Vector3::new(0.0, 0.0, RELEASE_HEIGHT_M);
        let head = grasp::grasp_features(
            &tcp.translation.vector,
            &tcp.rotation,
            &ring,
            ids.ring.heading_rad(data),
            std::f64::consts::FRAC_PI_2,
            &goal,
            self.scan(data).grasped(),
        );
        let from_start = ring - self.seat(data, 3);
        let mut features = head.to_vec();
        features.extend([from_start.x, from_start.y]);
        features
    }

    fn status(&mut self, data: &MjData<Arc<MjModel>>, gripper_closed: bool) -> TaskStatus {
        let scan = self.scan(data);
        let seated = Self::seated(&self.seat_state(data, &scan, gripper_closed), &self.config);
        self.stable_steps = if seated { self.stable_steps + 1 } else { 0 };
        TaskStatus {
            success: self.stable_steps >= self.config.stable_steps,
            contact_force_n: scan.arm_on_obstacles_n,
        }
    }

    fn reset_summary(&self) -> serde_json::Value {
        serde_json::to_value(self.last_reset).expect("the reset summary serialises")
    }
}
