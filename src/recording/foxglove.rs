//! Foxglove's own message types in recordings, beside the `pact.*` channels, so Foxglove's 3D,
//! image and log panels show a run without any pact code:
//! - `/pact/transforms`: `foxglove.FrameTransforms`, every body's pose in `world` per step;
//! - `/pact/tcp`: `foxglove.PoseInFrame`, the TCP per step;
//! - `/pact/scene`: `foxglove.SceneUpdate`, each body's primitive shapes, frame-locked to the
//!   body's frame (sent at the start of every episode, so a viewer that seeks finds one);
//! - `/pact/log`: `foxglove.Log`, takeovers, handbacks, workspace clipping, episode ends and
//!   whatever else the writer is handed (PACT's detected segments in training);
//! - `/pact/calibration/<camera>`: `foxglove.CameraCalibration`, a pinhole model of each
//!   recorded camera beside its frames, whose optical frame is in `/pact/transforms` (a child
//!   of the body the camera is fixed to), so the 3D panel places the images in the scene.
//!
//! The messages are JSON written to the schemas `@foxglove/schemas` publishes, which are
//! embedded verbatim (assets/foxglove) as the channels' schemas; `tests/foxglove.rs` validates
//! recorded messages against them.

use nalgebra::Isometry3;
use serde_json::{Value, json};

use crate::env::bodies::{BodyShapes, Shape, WORLD_FRAME};

pub const TRANSFORMS_TOPIC: &str = "/pact/transforms";
pub const TCP_TOPIC: &str = "/pact/tcp";
pub const SCENE_TOPIC: &str = "/pact/scene";
pub const LOG_TOPIC: &str = "/pact/log";

/// (schema name, published JSON Schema) of each Foxglove type written.
pub const FRAME_TRANSFORMS: (&str, &str) =
    ("foxglove.FrameTransforms", include_str!("../../assets/foxglove/FrameTransforms.json"));
pub const POSE_IN_FRAME: (&str, &str) =
    ("foxglove.PoseInFrame", include_str!("../../assets/foxglove/PoseInFrame.json"));
pub const SCENE_UPDATE: (&str, &str) =
    ("foxglove.SceneUpdate", include_str!("../../assets/foxglove/SceneUpdate.json"));
pub const LOG: (&str, &str) = ("foxglove.Log", include_str!("../../assets/foxglove/Log.json"));
pub const COMPRESSED_IMAGE: (&str, &str) =
    ("foxglove.CompressedImage", include_str!("../../assets/foxglove/CompressedImage.json"));
pub const CAMERA_CALIBRATION: (&str, &str) =
    ("foxglove.CameraCalibration", include_str!("../../assets/foxglove/CameraCalibration.json"));

/// A camera's calibration topic.
pub fn calibration_topic(camera: &str) -> String {
    format!("/pact/calibration/{camera}")
}

/// A pinhole camera of vertical field of view `fovy_deg` (square pixels, centred principal
/// point, no distortion) taking `width` x `height` images, in its optical frame `frame_id`:
/// f = (height / 2) / tan(fovy / 2).
pub fn camera_calibration(
    frame_id: &str,
    width: u32,
    height: u32,
    fovy_deg: f64,
    time_ns: u64,
) -> Value {
    let f = f64::from(height) / 2.0 / (fovy_deg.to_radians() / 2.0).tan();
    let (cx, cy) = (f64::from(width) / 2.0, f64::from(height) / 2.0);
    json!({
        "timestamp": time(time_ns),
        "frame_id": frame_id,
        "width": width,
        "height": height,
        "distortion_model": "",
        "D": [],
        "K": [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    })
}

/// `foxglove.Log` levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogLevel {
    Debug = 1,
    Info = 2,
    Warning = 3,
    Error = 4,
}

/// A line for `/pact/log` at one step of an episode.
#[derive(Debug, Clone, PartialEq)]
pub struct StepNote {
    pub step: u32,
    pub level: LogLevel,
    pub message: String,
}

pub fn time(time_ns: u64) -> Value {
    json!({ "sec": time_ns / 1_000_000_000, "nsec": time_ns % 1_000_000_000 })
}

fn vector(v: &nalgebra::Vector3<f64>) -> Value {
    json!({ "x": v.x, "y": v.y, "z": v.z })
}

fn quaternion(pose: &Isometry3<f64>) -> Value {
    let q = pose.rotation.quaternion();
    json!({ "x": q.i, "y": q.j, "z": q.k, "w": q.w })
}

fn pose(pose: &Isometry3<f64>) -> Value {
    json!({ "position": vector(&pose.translation.vector), "orientation": quaternion(pose) })
}

/// Every body but the world, as a child of `world` at its world pose; then every camera's
/// optical frame, as a child of its body.
pub fn frame_transforms(
    shapes: &BodyShapes,
    poses_in_world: &[Isometry3<f64>],
    time_ns: u64,
) -> Value {
    let transform = |parent: &str, child: &str, pose: &Isometry3<f64>| {
        json!({
            "timestamp": time(time_ns),
            "parent_frame_id": parent,
            "child_frame_id": child,
            "translation": vector(&pose.translation.vector),
            "rotation": quaternion(pose),
        })
    };
    let bodies = shapes
        .names
        .iter()
        .zip(poses_in_world)
        .skip(1)
        .map(|(name, pose)| transform(WORLD_FRAME, name, pose));
    let cameras = shapes.cameras.iter().filter_map(|camera| {
        let parent = shapes.names.get(camera.body)?;
        Some(transform(parent, &camera.name, &camera.optical_in_body))
    });
    json!({ "transforms": bodies.chain(cameras).collect::<Vec<Value>>() })
}

pub fn pose_in_frame(frame_id: &str, pose_in_frame: &Isometry3<f64>, time_ns: u64) -> Value {
    json!({ "timestamp": time(time_ns), "frame_id": frame_id, "pose": pose(pose_in_frame) })
}

/// One entity per body that has shapes, in the body's frame, frame-locked (it moves with the
/// frame's transforms) and without a lifetime (it stays until replaced). A capsule is a
/// cylinder and two spheres; a plane a 1 mm thick box.
pub fn scene_update(shapes: &BodyShapes, time_ns: u64) -> Value {
    let mut entities = Vec::new();
    for (body, name) in shapes.names.iter().enumerate() {
        let (mut cubes, mut spheres, mut cylinders) = (Vec::new(), Vec::new(), Vec::new());
        for geom in shapes.geoms.iter().filter(|g| g.body == body) {
            let [r, g, b, a] = geom.rgba.map(f64::from);
            let color = json!({ "r": r, "g": g, "b": b, "a": a });
            let at = |offset_z_m: f64| {
                pose(&(geom.pose_in_body * nalgebra::Translation3::new(0.0, 0.0, offset_z_m)))
            };
            let size = |x: f64, y: f64, z: f64| json!({ "x": x, "y": y, "z": z });
            match geom.shape {
                Shape::Box { half_extents_m: [x, y, z] } => cubes.push(json!({ "pose": at(0.0), "size": size(2.0 * x, 2.0 * y, 2.0 * z), "color": color })),
                Shape::Plane { half_extents_m: [x, y] } => cubes.push(json!({ "pose": at(0.0), "size": size(2.0 * x, 2.0 * y, 0.001), "color": color })),
                Shape::Sphere { radius_m } => spheres.push(json!({ "pose": at(0.0), "size": size(2.0 * radius_m, 2.0 * radius_m, 2.0 * radius_m), "color": color })),
                Shape::Ellipsoid { radii_m: [x, y, z] } => spheres.push(json!({ "pose": at(0.0), "size": size(2.0 * x, 2.0 * y, 2.0 * z), "color": color })),
                Shape::Cylinder { radius_m, half_length_m } | Shape::Capsule { radius_m, half_length_m } => {
                    let d = 2.0 * radius_m;
                    cylinders.push(json!({ "pose": at(0.0), "size": size(d, d, 2.0 * half_length_m), "bottom_scale": 1.0, "top_scale": 1.0, "color": color }));
                    if matches!(geom.shape, Shape::Capsule { .. }) {
                        for end in [-half_length_m, half_length_m] {
                            spheres.push(json!({ "pose": at(end), "size": size(d, d, d), "color": color }));
                        }
                    }
                }
            }
        }
        if cubes.is_empty() && spheres.is_empty() && cylinders.is_empty() {
            continue;
        }
        entities.push(json!({
            "timestamp": time(time_ns),
            "frame_id": name,
            "id": name,
            "lifetime": { "sec": 0, "nsec": 0 },
            "frame_locked": true,
            "metadata": [],
            "arrows": [],
            "cubes": cubes,
            "spheres": spheres,
            "cylinders": cylinders,
            "lines": [],
            "triangles": [],
            "texts": [],
            "models": [],
        }));
    }
    json!({ "deletions": [], "entities": entities })
}

pub fn log(level: LogLevel, message: &str, time_ns: u64) -> Value {
    json!({ "timestamp": time(time_ns), "level": level as u8, "message": message, "name": "pact", "file": "", "line": 0 })
}

/// The log lines an episode's steps imply: each takeover (with its reason), each handback,
/// the first step of each run of workspace clipping, and how the episode ended.
pub fn step_notes(steps: &[super::StepRecord]) -> Vec<StepNote> {
    let mut notes = Vec::new();
    let mut previous: Option<&super::StepRecord> = None;
    for step in steps {
        let episode = step.episode;
        if step.takeover_start {
            let reason = step.takeover_reason.map_or_else(String::new, |r| format!(" ({r})"));
            notes.push(StepNote {
                step: step.step,
                level: LogLevel::Info,
                message: format!("episode {episode}: takeover{reason}"),
            });
        }
        if previous.is_some_and(|p| p.intervention) && !step.intervention {
            notes.push(StepNote {
                step: step.step,
                level: LogLevel::Info,
                message: format!("episode {episode}: handback to the policy"),
            });
        }
        if step.workspace_clipped && !previous.is_some_and(|p| p.workspace_clipped) {
            notes.push(StepNote {
                step: step.step,
                level: LogLevel::Warning,
                message: format!("episode {episode}: TCP target clipped to the workspace"),
            });
        }
        if step.terminated || step.truncated {
            let how = if step.terminated { "success" } else { "horizon reached" };
            notes.push(StepNote {
                step: step.step,
                level: LogLevel::Info,
                message: format!("episode {episode}: ended at step {} ({how})", step.step),
            });
        }
        previous = Some(step);
    }
    notes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::bodies::Geom;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn shapes() -> BodyShapes {
        let geom = |body, shape| Geom {
            body,
            name: "g".into(),
            shape,
            pose_in_body: Isometry3::identity(),
            rgba: [1.0, 0.5, 0.25, 1.0],
        };
        BodyShapes {
            names: vec!["world".into(), "link".into(), "bare".into()],
            geoms: vec![
                geom(0, Shape::Box { half_extents_m: [0.5, 0.25, 0.02] }),
                geom(1, Shape::Capsule { radius_m: 0.04, half_length_m: 0.1 }),
            ],
            cameras: vec![crate::env::bodies::CameraMount {
                name: "eye".into(),
                body: 1,
                optical_in_body: Isometry3::translation(0.0, 0.0, 0.08),
                fovy_deg: 90.0,
            }],
            mjcf: None,
        }
    }

    /// A step with only the fields the notes read set.
    fn step(
        t: u32,
        intervention: bool,
        takeover_start: bool,
        clipped: bool,
        last: bool,
    ) -> crate::recording::StepRecord {
        serde_json::from_value(json!({
            "episode": 4, "step": t, "state": [], "proprio": [], "policy_action": null, "executed_action": [],
            "intervention": intervention, "takeover_start": takeover_start,
            "takeover_reason": if takeover_start { json!("stall") } else { Value::Null },
            "reward": 0.0, "terminated": false, "truncated": last, "next_state": [], "next_proprio": [],
            "tcp_in_base": { "position_m": [0.0, 0.0, 0.0], "quaternion_wxyz": [1.0, 0.0, 0.0, 0.0] },
            "contact_force_n": 0.0, "workspace_clipped": clipped,
        }))
        .unwrap()
    }

    #[test]
    fn notes_mark_takeovers_handbacks_the_first_clipped_step_and_the_end() {
        let steps = [
            step(0, false, false, true, false),
            step(1, false, false, true, false),
            step(2, true, true, false, false),
            step(3, true, false, false, false),
            step(4, false, false, true, true),
        ];
        let notes: Vec<(u32, LogLevel, String)> =
            step_notes(&steps).into_iter().map(|n| (n.step, n.level, n.message)).collect();
        assert_eq!(
            notes,
            [
                (
                    0,
                    LogLevel::Warning,
                    "episode 4: TCP target clipped to the workspace".to_string()
                ),
                (2, LogLevel::Info, "episode 4: takeover (stall)".to_string()),
                (4, LogLevel::Info, "episode 4: handback to the policy".to_string()),
                (
                    4,
                    LogLevel::Warning,
                    "episode 4: TCP target clipped to the workspace".to_string()
                ),
                (4, LogLevel::Info, "episode 4: ended at step 4 (horizon reached)".to_string()),
            ]
        );
    }

    #[test]
    fn transforms_skip_the_world_and_carry_each_pose() {
        let half_turn_z = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
        let poses = [
            Isometry3::identity(),
            Isometry3::from_parts(Translation3::new(1.0, 2.0, 3.0), half_turn_z),
            Isometry3::identity(),
        ];
        let message = frame_transforms(&shapes(), &poses, 2_500_000_001);
        let transforms = message["transforms"].as_array().unwrap();
        assert_eq!(transforms.len(), 3, "two bodies and the camera");
        let eye = &transforms[2];
        assert_eq!(
            (&eye["parent_frame_id"], &eye["child_frame_id"]),
            (&json!("link"), &json!("eye"))
        );
        assert_eq!(eye["translation"], json!({ "x": 0.0, "y": 0.0, "z": 0.08 }));
        let link = &transforms[0];
        assert_eq!(link["child_frame_id"], "link");
        assert_eq!(link["parent_frame_id"], "world");
        assert_eq!(link["timestamp"], json!({ "sec": 2, "nsec": 500_000_001 }));
        assert_eq!(link["translation"], json!({ "x": 1.0, "y": 2.0, "z": 3.0 }));
        // A half turn about z: (x, y, z, w) = (0, 0, 1, 0), to rounding.
        assert!((link["rotation"]["z"].as_f64().unwrap().abs() - 1.0).abs() < 1e-12);
        assert!(link["rotation"]["w"].as_f64().unwrap().abs() < 1e-12);
    }

    #[test]
    fn a_pinhole_calibration_from_the_field_of_view() {
        // 90 degrees over 64 rows: f = 32 / tan(45 degrees) = 32 pixels; the centre (48, 32).
        let c = camera_calibration("side", 96, 64, 90.0, 0);
        let k: Vec<f64> = c["K"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert!(close(k[0], 32.0) && close(k[4], 32.0), "{k:?}");
        assert_eq!((k[2], k[5], k[8]), (48.0, 32.0, 1.0));
        assert_eq!(c["P"].as_array().unwrap().len(), 12);
        assert_eq!((c["width"].as_u64(), c["height"].as_u64()), (Some(96), Some(64)));
        // MuJoCo's default 45 degrees over 128 rows: 64 / tan(22.5 degrees) = 154.51 pixels.
        let f = camera_calibration("side", 128, 128, 45.0, 0)["K"][0].as_f64().unwrap();
        assert!((f - 154.5097).abs() < 1e-3, "{f}");
    }

    #[test]
    fn a_capsule_is_a_cylinder_and_two_end_spheres_and_boxes_double_their_half_extents() {
        let message = scene_update(&shapes(), 0);
        let entities = message["entities"].as_array().unwrap();
        assert_eq!(entities.len(), 2, "the body without shapes has no entity");
        assert_eq!(entities[0]["cubes"][0]["size"], json!({ "x": 1.0, "y": 0.5, "z": 0.04 }));
        let link = &entities[1];
        assert_eq!(link["frame_id"], "link");
        assert_eq!(link["cylinders"][0]["size"], json!({ "x": 0.08, "y": 0.08, "z": 0.2 }));
        let ends: Vec<f64> = link["spheres"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["pose"]["position"]["z"].as_f64().unwrap())
            .collect();
        assert_eq!(ends, [-0.1, 0.1]);
        assert_eq!(
            link["cylinders"][0]["color"],
            json!({ "r": 1.0, "g": 0.5, "b": 0.25, "a": 1.0 })
        );
    }
}
