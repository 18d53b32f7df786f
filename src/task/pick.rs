//! Pick: food-shaped objects lie on a plate; grasp the banana and lift it without knocking
//! the others off (paper appendix, "Pick").
//!
//! The plate is a mocap disc; the banana (a capsule), an apple (an upright cylinder) and a
//! bread roll (a box) are free bodies, placed at every reset at random, non-overlapping poses
//! on the plate. The gripper is learned (grasp critic).
//!
//! Task features: [`GRASP_FEATURE_NAMES`] (the banana's centre as grasp point, the goal 8 cm
//! above where it started), then the banana's height above its start (m) and each
//! distractor's offset from the banana (x, y, m).

use std::sync::Arc;

use mujoco_rs::prelude::*;
use nalgebra::Vector3;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use super::grasp::{self, ContactScan, Fingers, FreeObject, GRASP_FEATURE_NAMES, GraspStrategy};
use super::layout::{Footprint, StartRange, place_apart};
use super::{SceneFragments, Task, TaskName, TaskStatus};
use crate::env::EnvError;
use crate::robot::workspace::tool_down_pose;

pub const FEATURE_NAMES: [&str; 13] = [
    GRASP_FEATURE_NAMES[0],
    GRASP_FEATURE_NAMES[1],
    GRASP_FEATURE_NAMES[2],
    GRASP_FEATURE_NAMES[3],
    GRASP_FEATURE_NAMES[4],
    GRASP_FEATURE_NAMES[5],
    GRASP_FEATURE_NAMES[6],
    GRASP_FEATURE_NAMES[7],
    "banana_lift_m",
    "apple_dx_from_banana_m",
    "apple_dy_from_banana_m",
    "bread_dx_from_banana_m",
    "bread_dy_from_banana_m",
];

/// The pick task's table (`[pick]` in a config file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PickConfig {
    /// Episode horizon T_max, env steps.
    pub horizon_steps: usize,
    /// Nominal plate centre on the table, base frame, m.
    pub plate_center_in_base_m: [f64; 2],
    /// Plate centre drawn within +- this of nominal, per axis, m.
    pub plate_xy_range_m: [f64; 2],
    /// Plate radius and thickness, m.
    pub plate_radius_m: f64,
    pub plate_thickness_m: f64,
    /// Banana: capsule radius (half its width), half length of its straight part, mass.
    pub banana_radius_m: f64,
    pub banana_half_length_m: f64,
    pub banana_mass_kg: f64,
    /// Objects on the plate keep at least this gap between their footprints, m.
    pub min_gap_m: f64,
    /// Success: the banana at least this far above where it started ...
    pub lift_success_m: f64,
    /// ... held by both fingers for this many consecutive steps, the distractors still on the plate.
    pub hold_steps: usize,
    /// Where the TCP starts: height above the plate's top, x/y around the plate centre, tool yaw.
    pub start: StartRange,
}

impl Default for PickConfig {
    /// `[pick]` of the task's embedded config file, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::env::TaskName::Pick.embedded_config(), "pick")
    }
}

impl PickConfig {
    /// Checks the table's own rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > y)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.horizon_steps == 0 || self.hold_steps == 0 {
            return Err((
                "pick.horizon_steps",
                "horizon_steps and hold_steps must be at least 1".into(),
            ));
        }
        self.start.validate([
            "pick.start.height_m",
            "pick.start.xy_range_m",
            "pick.start.yaw_range_rad",
        ])?;
        for (field, value) in [
            ("pick.plate_radius_m", self.plate_radius_m),
            ("pick.plate_thickness_m", self.plate_thickness_m),
            ("pick.banana_radius_m", self.banana_radius_m),
            ("pick.banana_half_length_m", self.banana_half_length_m),
            ("pick.banana_mass_kg", self.banana_mass_kg),
            ("pick.lift_success_m", self.lift_success_m),
        ] {
            if !(value > 0.0 && value.is_finite()) {
                return Err((field, format!("must be positive and finite, got {value}")));
            }
        }
        if !(self.min_gap_m >= 0.0) {
            return Err(("pick.min_gap_m", "must not be negative".into()));
        }
        Ok(())
    }
}

/// Apple and bread roll: sizes (m) and masses (kg).
const APPLE_RADIUS_M: f64 = 0.022;
const APPLE_HALF_HEIGHT_M: f64 = 0.02;
const APPLE_MASS_KG: f64 = 0.1;
const BREAD_HALF_SIZE_M: [f64; 3] = [0.035, 0.022, 0.018];
const BREAD_MASS_KG: f64 = 0.06;
/// Where the operator lifts the banana to: this far above its start.
const LIFT_GOAL_M: f64 = 0.08;

#[derive(Debug, Clone)]
struct Ids {
    plate_mocap: usize,
    plate_geom: usize,
    banana: FreeObject,
    apple: FreeObject,
    bread: FreeObject,
    fingers: Fingers,
    table_geom: usize,
}

/// What the last reset drew.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PickReset {
    pub plate_xy_in_base_m: [f64; 2],
    /// (x, y, yaw) of banana, apple and bread, base frame.
    pub banana: [f64; 3],
    pub apple: [f64; 3],
    pub bread: [f64; 3],
    pub tcp_start_in_base_m: [f64; 3],
    pub tool_start_yaw_rad: f64,
}

pub struct Pick {
    config: PickConfig,
    ids: Option<Ids>,
    last_reset: PickReset,
    banana_start_z_m: f64,
    held_steps: usize,
}

impl Pick {
    pub fn new(config: PickConfig) -> Self {
        Self {
            config,
            ids: None,
            last_reset: PickReset::default(),
            banana_start_z_m: 0.0,
            held_steps: 0,
        }
    }

    fn ids(&self) -> &Ids {
        self.ids.as_ref().expect("Pick::bind runs when the env is built")
    }

    fn plate_top_m(&self) -> f64 {
        self.config.plate_thickness_m
    }

    fn scan(&self, data: &MjData<Arc<MjModel>>) -> ContactScan {
        let ids = self.ids();
        grasp::scan_contacts(
            data,
            &ids.fingers,
            &ids.banana.geoms,
            &[ids.plate_geom, ids.table_geom],
        )
    }

    /// Both distractors are still on the plate: centre within its radius, not below its top.
    fn distractors_on_plate(&self, data: &MjData<Arc<MjModel>>) -> bool {
        let ids = self.ids();
        let plate = Vector3::from(data.mocap_pos()[ids.plate_mocap]);
        [&ids.apple, &ids.bread].iter().all(|object| {
            let p = object.position(data);
            (p.xy() - plate.xy()).norm() < self.config.plate_radius_m
                && p.z > self.plate_top_m() - 0.005
        })
    }

    /// The success rule on measured quantities (pure, so tests can construct states).
    pub fn lifted_and_held(
        lift_m: f64,
        held_steps: usize,
        distractors_on_plate: bool,
        config: &PickConfig,
    ) -> bool {
        lift_m >= config.lift_success_m && held_steps >= config.hold_steps && distractors_on_plate
    }

    /// The strategy a skilled operator uses on this task.
    pub fn strategy() -> GraspStrategy {
        GraspStrategy {
            hover_height_m: 0.06,
            grasp_height_m: 0.004,
            align_tolerance_m: 0.006,
            yaw_tolerance_rad: 0.08,
            close_tolerance_m: 0.004,
            transport_clearance_m: 0.0,
            goal_align_tolerance_m: 0.03,
            release_tolerance_m: None,
            hand_back_over_goal: false,
            placed_tolerance_m: 0.0,
        }
    }
}

impl Task for Pick {
    fn name(&self) -> TaskName {
        TaskName::Pick
    }

    fn horizon_steps(&self) -> usize {
        self.config.horizon_steps
    }

    fn scene(&self) -> SceneFragments {
        let c = &self.config;
        let world = format!(
            r#"<body name="plate" mocap="true" pos="{px} {py} 0">
      <geom name="plate" class="world" type="cylinder" pos="0 0 {ph}" size="{pr} {ph}" rgba="0.92 0.92 0.9 1"/>
    </body>
    <body name="banana" pos="{px} {py} 0.2">
      <freejoint/>
      <geom name="banana" class="object" type="capsule" euler="0 1.5707963 0" size="{br} {bl}" mass="{bm}" rgba="0.95 0.85 0.2 1"/>
    </body>
    <body name="apple" pos="{px} {py} 0.3">
      <freejoint/>
      <geom name="apple" class="object" type="cylinder" size="{ar} {ah}" mass="{am}" rgba="0.8 0.1 0.1 1"/>
    </body>
    <body name="bread" pos="{px} {py} 0.4">
      <freejoint/>
      <geom name="bread" class="object" type="box" size="{bx} {by} {bz}" mass="{bdm}" rgba="0.8 0.6 0.3 1"/>
    </body>"#,
            px = c.plate_center_in_base_m[0],
            py = c.plate_center_in_base_m[1],
            pr = c.plate_radius_m,
            ph = 0.5 * c.plate_thickness_m,
            br = c.banana_radius_m,
            bl = c.banana_half_length_m,
            bm = c.banana_mass_kg,
            ar = APPLE_RADIUS_M,
            ah = APPLE_HALF_HEIGHT_M,
            am = APPLE_MASS_KG,
            bx = BREAD_HALF_SIZE_M[0],
            by = BREAD_HALF_SIZE_M[1],
            bz = BREAD_HALF_SIZE_M[2],
            bdm = BREAD_MASS_KG,
        );
        SceneFragments { world, payload: String::new() }
    }

    fn bind(&mut self, model: &MjModel) -> Result<(), EnvError> {
        let task = "pick";
        self.ids = Some(Ids {
            plate_mocap: grasp::mocap(model, task, "plate")?,
            plate_geom: grasp::find(model, task, MjtObjBase::mjOBJ_GEOM, "plate")?,
            banana: FreeObject::bind(model, task, "banana")?,
            apple: FreeObject::bind(model, task, "apple")?,
            bread: FreeObject::bind(model, task, "bread")?,
            fingers: Fingers::bind(model, task)?,
            table_geom: grasp::find(model, task, MjtObjBase::mjOBJ_GEOM, "table")?,
        });
        Ok(())
    }

    fn reset(
        &mut self,
        data: &mut MjData<Arc<MjModel>>,
        rng: &mut StdRng,
    ) -> nalgebra::Isometry3<f64> {
        let c = self.config.clone();
        let plate_xy = super::layout::jitter(rng, c.plate_center_in_base_m, c.plate_xy_range_m);
        let footprints = [
            Footprint::capsule(c.banana_half_length_m, c.banana_radius_m),
            Footprint::round(APPLE_RADIUS_M),
            Footprint::rectangle(BREAD_HALF_SIZE_M[0], BREAD_HALF_SIZE_M[1]),
        ];
        let poses = place_apart(rng, plate_xy, &footprints, c.plate_radius_m, c.min_gap_m);
        let top = self.plate_top_m();
        let ids = self.ids().clone();
        grasp::place_mocap(data, ids.plate_mocap, plate_xy, 0.0);
        let heights = [c.banana_radius_m, APPLE_HALF_HEIGHT_M, BREAD_HALF_SIZE_M[2]];
        for ((object, pose), height) in
            [&ids.banana, &ids.apple, &ids.bread].into_iter().zip(&poses).zip(heights)
        {
            object.place(data, [pose[0], pose[1], top + height], pose[2]);
        }
        self.banana_start_z_m = top + c.banana_radius_m;
        self.held_steps = 0;
        let start = c.start.draw(rng, plate_xy, top);
        self.last_reset = PickReset {
            plate_xy_in_base_m: plate_xy,
            banana: poses[0],
            apple: poses[1],
            bread: poses[2],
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
        let banana = ids.banana.position(data);
        let start = Vector3::new(
            self.last_reset.banana[0],
            self.last_reset.banana[1],
            self.banana_start_z_m,
        );
        let goal = start + Vector3::new(0.0, 0.0, LIFT_GOAL_M);
        let head = grasp::grasp_features(
            &tcp.translation.vector,
            &tcp.rotation,
            &banana,
            ids.banana.heading_rad(data),
            std::f64::consts::PI,
            &goal,
            self.scan(data).grasped(),
        );
        let apple = ids.apple.position(data) - banana;
        let bread = ids.bread.position(data) - banana;
        let mut features = head.to_vec();
        features.extend([banana.z - self.banana_start_z_m, apple.x, apple.y, bread.x, bread.y]);
        features
    }

    fn status(&mut self, data: &MjData<Arc<MjModel>>, _gripper_closed: bool) -> TaskStatus {
        let scan = self.scan(data);
        let banana = self.ids().banana.position(data);
        self.held_steps = if scan.grasped() { self.held_steps + 1 } else { 0 };
        let success = Self::lifted_and_held(
            banana.z - self.banana_start_z_m,
            self.held_steps,
            self.distractors_on_plate(data),
            &self.config,
        );
        TaskStatus { success, contact_force_n: scan.arm_on_obstacles_n }
    }

    fn reset_summary(&self) -> serde_json::Value {
        serde_json::to_value(self.last_reset).expect("the reset summary serialises")
    }
}
