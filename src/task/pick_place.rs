//! Pick & place: an eggplant and a plate at random poses; grasp the eggplant, carry it over
//! and release it inside the plate (paper appendix, "Pick & Place").
//!
//! The plate is a mocap disc, the eggplant a free capsule. Success: the eggplant rests on the
//! plate (inside its rim, at plate height, still), released (gripper open, no finger
//! touching it) and the gripper clear above it, for `settle_steps` consecutive steps.
//!
//! Task features: [`GRASP_FEATURE_NAMES`], the goal being the eggplant's centre resting on
//! the plate's centre.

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

/// The pick & place task's table (`[pick_place]` in a config file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PickPlaceConfig {
    /// Episode horizon T_max, env steps.
    pub horizon_steps: usize,
    /// Region (base frame) both the eggplant and the plate centre are drawn in: [min x, min y]
    /// and [max x, max y], m.
    pub region_min_in_base_m: [f64; 2],
    pub region_max_in_base_m: [f64; 2],
    /// Eggplant and plate centres at least this far apart, m.
    pub min_separation_m: f64,
    /// Plate radius and thickness, m.
    pub plate_radius_m: f64,
    pub plate_thickness_m: f64,
    /// Eggplant: capsule radius, half length of its straight part, mass.
    pub eggplant_radius_m: f64,
    pub eggplant_half_length_m: f64,
    pub eggplant_mass_kg: f64,
    /// Success: the eggplant's centre within this of the plate centre, horizontally ...
    pub place_radius_m: f64,
    /// ... slower than this (at rest) ...
    pub rest_speed_m_per_s: f64,
    /// ... the TCP at least this far above the eggplant's centre ...
    pub clear_height_m: f64,
    /// ... for this many consecutive steps.
    pub settle_steps: usize,
    /// Where the TCP starts: height above the table, x/y around the midpoint between the eggplant and the plate, tool yaw.
    pub start: StartRange,
}

impl Default for PickPlaceConfig {
    /// `[pick_place]` of the task's embedded config file, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(
            crate::env::TaskName::PickPlace.embedded_config(),
            "pick_place",
        )
    }
}

impl PickPlaceConfig {
    /// Checks the table's own rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > y)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.horizon_steps == 0 || self.settle_steps == 0 {
            return Err((
                "pick_place.horizon_steps",
                "horizon_steps and settle_steps must be at least 1".into(),
            ));
        }
        self.start.validate([
            "pick_place.start.height_m",
            "pick_place.start.xy_range_m",
            "pick_place.start.yaw_range_rad",
        ])?;
        layout::check_positive(&[
            ("pick_place.plate_radius_m", self.plate_radius_m),
            ("pick_place.plate_thickness_m", self.plate_thickness_m),
            ("pick_place.eggplant_radius_m", self.eggplant_radius_m),
            ("pick_place.eggplant_half_length_m", self.eggplant_half_length_m),
            ("pick_place.eggplant_mass_kg", self.eggplant_mass_kg),
            ("pick_place.place_radius_m", self.place_radius_m),
            ("pick_place.rest_speed_m_per_s", self.rest_speed_m_per_s),
            ("pick_place.clear_height_m", self.clear_height_m),
        ])?;
        let (lo, hi) = (self.region_min_in_base_m, self.region_max_in_base_m);
        if !(lo[0] < hi[0] && lo[1] < hi[1]) {
            return Err((
                "pick_place.region_min_in_base_m",
                "must be below region_max_in_base_m on both axes".into(),
            ));
        }
        if !(self.min_separation_m >= 0.0
            && self.min_separation_m < (hi[0] - lo[0]).hypot(hi[1] - lo[1]))
        {
            return Err((
                "pick_place.min_separation_m",
                "must be >= 0 and shorter than the region's diagonal".into(),
            ));
        }
        Ok(())
    }
}

/// The eggplant is released this far above its resting height on the plate.
const RELEASE_HEIGHT_M: f64 = 0.005;
/// Segments of the plate's rim (a raised lip that keeps a rolling object on the plate).
const RIM_SEGMENTS: usize = 16;
/// The rim's height above the plate and its width, m.
const RIM_HEIGHT_M: f64 = 0.008;
const RIM_WIDTH_M: f64 = 0.006;

#[derive(Debug, Clone)]
struct Ids {
    plate_mocap: usize,
    plate_geom: usize,
    eggplant: FreeObject,
    fingers: Fingers,
    table_geom: usize,
}

/// What the last reset drew.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PickPlaceReset {
    pub plate_xy_in_base_m: [f64; 2],
    /// (x, y, yaw), base frame.
    pub eggplant: [f64; 3],
    pub tcp_start_in_base_m: [f64; 3],
    pub tool_start_yaw_rad: f64,
}

/// The measured quantities the success rule reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaceState {
    /// Eggplant centre minus plate centre, horizontal, m.
    pub lateral_from_plate_m: f64,
    /// Eggplant centre height above its resting height on the plate, m.
    pub height_above_rest_m: f64,
    pub speed_m_per_s: f64,
    pub gripper_closed: bool,
    pub fingers_touching: bool,
    /// TCP height above the eggplant centre, m.
    pub tcp_above_object_m: f64,
}

pub struct PickPlace {
    config: PickPlaceConfig,
    ids: Option<Ids>,
    last_reset: PickPlaceReset,
    settled_steps: usize,
}

impl PickPlace {
    pub fn new(config: PickPlaceConfig) -> Self {
        Self { config, ids: None, last_reset: PickPlaceReset::default(), settled_steps: 0 }
    }

    fn ids(&self) -> &Ids {
        self.ids.as_ref().expect("PickPlace::bind runs when the env is built")
    }

    fn scan(&self, data: &MjData<Arc<MjModel>>) -> ContactScan {
        let ids = self.ids();
        grasp::scan_contacts(
            data,
            &ids.fingers,
            &ids.eggplant.geoms,
            &[ids.plate_geom, ids.table_geom],
        )
    }

    fn rest_center(&self, data: &MjData<Arc<MjModel>>) -> Vector3<f64> {
        let plate = Vector3::from(data.mocap_pos()[self.ids().plate_mocap]);
        plate
            + Vector3::new(0.0, 0.0, self.config.plate_thickness_m + self.config.eggplant_radius_m)
    }

    /// Placed this step (before the settle count): on the plate, at rest, released, clear.
    pub fn placed(state: &PlaceState, config: &PickPlaceConfig) -> bool {
        state.lateral_from_plate_m < config.place_radius_m
            && state.height_above_rest_m.abs() < 0.01
            && state.speed_m_per_s < config.rest_speed_m_per_s
            && !state.gripper_closed
            && !state.fingers_touching
            && state.tcp_above_object_m > config.clear_height_m
    }

    pub fn strategy() -> GraspStrategy {
        GraspStrategy {
            hover_height_m: 0.06,
            grasp_height_m: 0.004,
            align_tolerance_m: 0.006,
            yaw_tolerance_rad: 0.08,
            close_tolerance_m: 0.004,
            transport_clearance_m: 0.05,
            goal_align_tolerance_m: 0.015,
            release_tolerance_m: Some(0.008),
            hand_back_over_goal: true,
            placed_tolerance_m: 0.04,
        }
    }

    fn place_state(
        &self,
        data: &MjData<Arc<MjModel>>,
        scan: &ContactScan,
        gripper_closed: bool,
    ) -> PlaceState {
        let ids = self.ids();
        let egg = ids.eggplant.position(data);
        let rest = self.rest_center(data);
        PlaceState {
            lateral_from_plate_m: (egg.xy() - rest.xy()).norm(),
            height_above_rest_m: egg.z - rest.z,
            speed_m_per_s: ids.eggplant.speed_m_per_s(data),
            gripper_closed,
            fingers_touching: scan.finger_on_object[0] || scan.finger_on_object[1],
            tcp_above_object_m: ids.fingers.tcp_in_base(data).translation.vector.z - egg.z,
        }
    }
}

impl Task for PickPlace {
    fn name(&self) -> TaskName {
        TaskName::PickPlace
    }

    fn horizon_steps(&self) -> usize {
        self.config.horizon_steps
    }

    fn scene(&self) -> SceneFragments {
        let c = &self.config;
        let mut rim = String::new();
        let segment_half_length =
            c.plate_radius_m * (std::f64::consts::PI / RIM_SEGMENTS as f64).tan();
        for i in 0..RIM_SEGMENTS {
            let angle = std::f64::consts::TAU * i as f64 / RIM_SEGMENTS as f64;
            let r = c.plate_radius_m - 0.5 * RIM_WIDTH_M;
            rim.push_str(&format!(
                r#"
      <geom name="plate_rim{i}" class="world" type="box" pos="{x} {y} {z}" euler="0 0 {angle}" size="{hw} {hl} {hh}" rgba="0.85 0.85 0.82 1"/>"#,
                x = r * angle.cos(),
                y = r * angle.sin(),
                z = c.plate_thickness_m + 0.5 * RIM_HEIGHT_M,
                hw = 0.5 * RIM_WIDTH_M,
                hl = segment_half_length,
                hh = 0.5 * RIM_HEIGHT_M,
            ));
        }
        let world = format!(
            r#"<body name="plate" mocap="true" pos="0.3 0.1 0">
      <geom name="plate" class="world" type="cylinder" pos="0 0 {ph}" size="{pr} {ph}" rgba="0.92 0.92 0.9 1"/>{rim}
    </body>
    <body name="eggplant" pos="0.3 -0.1 0.2">
      <freejoint/>
      <geom name="eggplant" class="object" type="capsule" euler="0 1.5707963 0" size="{er} {el}" mass="{em}" rgba="0.35 0.1 0.45 1"/>
    </body>"#,
            pr = c.plate_radius_m,
            ph = 0.5 * c.plate_thickness_m,
            er = c.eggplant_radius_m,
            el = c.eggplant_half_length_m,
            em = c.eggplant_mass_kg,
        );
        SceneFragments { world, payload: String::new() }
    }

    fn bind(&mut self, model: &MjModel) -> Result<(), EnvError> {
        let task = "pick-place";
        self.ids = Some(Ids {
            plate_mocap: grasp::mocap(model, task, "plate")?,
            plate_geom: grasp::find(model, task, MjtObjBase::mjOBJ_GEOM, "plate")?,
            eggplant: FreeObject::bind(model, task, "eggplant")?,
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
        let center = [
            0.5 * (c.region_min_in_base_m[0] + c.region_max_in_base_m[0]),
            0.5 * (c.region_min_in_base_m[1] + c.region_max_in_base_m[1]),
        ];
        let half = [
            0.5 * (c.region_max_in_base_m[0] - c.region_min_in_base_m[0]),
            0.5 * (c.region_max_in_base_m[1] - c.region_min_in_base_m[1]),
        ];
        // The two centres: uniform in the region, redrawn until far enough apart (the region
        // is validated to allow it; after many tries, the opposite corners).
        let (mut plate, mut egg) =
            (layout::jitter(rng, center, half), layout::jitter(rng, center, half));
        let mut tries = 0;
        while (plate[0] - egg[0]).hypot(plate[1] - egg[1]) < c.min_separation_m {
            tries += 1;
            if tries > 10_000 {
                (plate, egg) = (c.region_min_in_base_m, c.region_max_in_base_m);
                break;
            }
            plate = layout::jitter(rng, center, half);
            egg = layout::jitter(rng, center, half);
        }
        let egg_yaw = layout::symmetric(rng, std::f64::consts::PI);
        let ids = self.ids().clone();
        grasp::place_mocap(data, ids.plate_mocap, plate, 0.0);
        ids.eggplant.place(data, [egg[0], egg[1], c.eggplant_radius_m], egg_yaw);
        self.settled_steps = 0;
        // The TCP starts above the midpoint between the two, so the operator must go to one
        // then the other.
        let middle = [0.5 * (plate[0] + egg[0]), 0.5 * (plate[1] + egg[1])];
        let start = c.start.draw(rng, middle, 0.0);
        self.last_reset = PickPlaceReset {
            plate_xy_in_base_m: plate,
            eggplant: [egg[0], egg[1], egg_yaw],
            tcp_start_in_base_m: start.0.into(),
            tool_start_yaw_rad: start.1,
        };
        tool_down_pose(start.0, start.1)
    }

    fn feature_names(&self) -> &'static [&'static str] {
        &GRASP_FEATURE_NAMES
    }

    fn features(&self, data: &MjData<Arc<MjModel>>) -> Vec<f64> {
        let ids = self.ids();
        let tcp = ids.fingers.tcp_in_base(data);
        let goal = self.rest_center(data) + Vector3::new(0.0, 0.0, RELEASE_HEIGHT_M);
        grasp::grasp_features(
            &tcp.translation.vector,
            &tcp.rotation,
            &ids.eggplant.position(data),
            ids.eggplant.heading_rad(data),
            std::f64::consts::PI,
            &goal,
            self.scan(data).grasped(),
        )
        .to_vec()
    }

    fn status(&mut self, data: &MjData<Arc<MjModel>>, gripper_closed: bool) -> TaskStatus {
        let scan = self.scan(data);
        let placed = Self::placed(&self.place_state(data, &scan, gripper_closed), &self.config);
        self.settled_steps = if placed { self.settled_steps + 1 } else { 0 };
        TaskStatus {
            success: self.settled_steps >= self.config.settle_steps,
            contact_force_n: scan.arm_on_obstacles_n,
        }
    }

    fn reset_summary(&self) -> serde_json::Value {
        serde_json::to_value(self.last_reset).expect("the reset summary serialises")
    }
}
