//! The recording's Foxglove channels, read back with the official MCAP reader (the `mcap`
//! crate) and every message validated against the JSON Schema Foxglove publishes for its type
//! (assets/foxglove, from `@foxglove/schemas`); the attachments rebuild the scene.

use std::collections::{BTreeMap, HashMap};

use mujoco_rs::prelude::*;
use pact::config::Config;
use pact::env::Env;
use pact::recording::{RecordingWriter, RunHeader, foxglove};
use pact::robot::arm;
use pact::rollout::policy::RandomPolicy;
use pact::rollout::{derive_seed, run_episode};
use pact::teleop::scripted::{Mode, ScriptedOperator};
use pact::world::sim::SimEnv;
use serde_json::Value;

/// Two supervised episodes of a random policy (the scripted operator takes over) recorded with
/// the env's scene; the file's bytes, the episodes' step counts and the env's body names.
fn record() -> (Vec<u8>, Vec<usize>, Vec<String>) {
    let config = Config::default();
    let (mut env, expert) = SimEnv::with_expert(&config).unwrap();
    env.attach_cameras(&pact::camera::CameraName::ALL, 32).unwrap();
    let mut operator = ScriptedOperator::new(
        config.operator.clone(),
        config.control.control_hz,
        Mode::Supervise,
        expert,
    );
    let mut policy = RandomPolicy::new();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut writer = RecordingWriter::create(
        &path,
        &RunHeader::new("test", config.to_toml(), env.spec()),
        false,
    )
    .unwrap();
    writer.set_scene(env.body_shapes()).unwrap();
    let mut steps = Vec::new();
    for i in 0..2 {
        let episode = run_episode(
            &mut env,
            Some(&mut policy),
            Some(&mut operator),
            i,
            derive_seed(3, i),
            &|| false,
        )
        .unwrap();
        steps.push(episode.steps.len());
        writer.write_episode(&episode.steps, &episode.summary).unwrap();
    }
    writer.finish().unwrap();
    (std::fs::read(&path).unwrap(), steps, env.body_shapes().unwrap().names.clone())
}

#[test]
fn every_foxglove_message_validates_against_foxglove_s_published_schema() {
    let (bytes, steps, bodies) = record();
    let mut validators: HashMap<u16, jsonschema::Validator> = HashMap::new();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut log_lines = Vec::new();
    let mut first_transforms: Option<Value> = None;
    let mut first_tcp: Option<Value> = None;
    let mut first_calibration: Option<Value> = None;
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let schema = message.channel.schema.as_ref().expect("every channel has a schema");
        if !schema.name.starts_with("foxglove.") {
            continue;
        }
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(message.channel.message_encoding, "json");
        let validator = validators.entry(schema.id).or_insert_with(|| {
            let schema_json: Value = serde_json::from_slice(&schema.data).unwrap();
            assert_eq!(
                schema_json["title"],
                schema.name.as_str(),
                "the embedded schema is Foxglove's for its name"
            );
            jsonschema::validator_for(&schema_json).unwrap()
        });
        let value: Value = serde_json::from_slice(&message.data).unwrap();
        if let Err(e) = validator.validate(&value) {
            panic!(
                "{} message on {} does not validate: {e}\n{value}",
                schema.name, message.channel.topic
            );
        }
        *counts.entry(message.channel.topic.clone()).or_default() += 1;
        match message.channel.topic.as_str() {
            foxglove::LOG_TOPIC => log_lines.push(value["message"].as_str().unwrap().to_string()),
            foxglove::TRANSFORMS_TOPIC if first_transforms.is_none() => {
                first_transforms = Some(value)
            }
            foxglove::TCP_TOPIC if first_tcp.is_none() => first_tcp = Some(value),
            topic
                if topic == foxglove::calibration_topic("side") && first_calibration.is_none() =>
            {
                first_calibration = Some(value)
            }
            _ => {}
        }
    }
    let total_steps: usize = steps.iter().sum();
    assert_eq!(counts.get(foxglove::TRANSFORMS_TOPIC), Some(&total_steps), "{counts:?}");
    assert_eq!(counts.get(foxglove::TCP_TOPIC), Some(&total_steps), "{counts:?}");
    assert_eq!(counts.get(foxglove::SCENE_TOPIC), Some(&2), "one scene per episode: {counts:?}");
    assert_eq!(
        log_lines.iter().filter(|l| l.contains("ended at step")).count(),
        2,
        "{log_lines:?}"
    );
    assert!(
        log_lines.iter().any(|l| l.contains("takeover")),
        "the scripted operator takes over a random policy: {log_lines:?}"
    );

    // Each recorded camera frame has its calibration beside it, in the camera's optical frame:
    // one per step, and one after each episode's last step.
    for camera in ["side", "wrist"] {
        let images = counts.get(&format!("/pact/camera/{camera}"));
        assert_eq!(images, Some(&(total_steps + steps.len())), "{counts:?}");
        assert_eq!(counts.get(&foxglove::calibration_topic(camera)), images, "{counts:?}");
    }
    let calibration = first_calibration.unwrap();
    assert_eq!(
        (&calibration["frame_id"], &calibration["width"]),
        (&Value::from("side"), &Value::from(32))
    );

    // Every body but the world is a frame, and each camera's optical frame a child of its body;
    // gripper_link's frame carries the TCP where the step record has it.
    let transforms = first_transforms.unwrap();
    let transforms = transforms["transforms"].as_array().unwrap();
    assert_eq!(transforms.len(), bodies.len() - 1 + 2);
    let frame = |child: &str| transforms.iter().find(|t| t["child_frame_id"] == child).unwrap();
    assert_eq!(frame("side")["parent_frame_id"], "world");
    assert_eq!(frame("wrist")["parent_frame_id"], arm::LINK_NAMES[arm::ARM_DOF]);
    // The side camera (the scene's `pos="0.3 -0.75 0.35" xyaxes="1 0 0 0 0.42 0.91"`) looks
    // along MuJoCo's -z = (0, 0.91, -0.42) normalised; its optical frame has +z there and +y
    // (image down) along -(0, 0.42, 0.91).
    let side = frame("side");
    let r = &side["rotation"];
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        r["w"].as_f64().unwrap(),
        r["x"].as_f64().unwrap(),
        r["y"].as_f64().unwrap(),
        r["z"].as_f64().unwrap(),
    ));
    let norm = (0.42f64 * 0.42 + 0.91 * 0.91).sqrt();
    let forward = nalgebra::Vector3::new(0.0, 0.91 / norm, -0.42 / norm);
    let down = nalgebra::Vector3::new(0.0, -0.42 / norm, -0.91 / norm);
    assert!((q * nalgebra::Vector3::z() - forward).norm() < 1e-6, "{}", q * nalgebra::Vector3::z());
    assert!((q * nalgebra::Vector3::y() - down).norm() < 1e-6, "{}", q * nalgebra::Vector3::y());
    assert!((side["translation"]["y"].as_f64().unwrap() + 0.75).abs() < 1e-9);
    let gripper =
        transforms.iter().find(|t| t["child_frame_id"] == arm::LINK_NAMES[arm::ARM_DOF]).unwrap();
    let v = |x: &Value, k: &str| x[k].as_f64().unwrap();
    let (t, r) = (&gripper["translation"], &gripper["rotation"]);
    let gripper_pose = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(v(t, "x"), v(t, "y"), v(t, "z")),
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            v(r, "w"),
            v(r, "x"),
            v(r, "y"),
            v(r, "z"),
        )),
    );
    let tcp_from_frames =
        gripper_pose * nalgebra::Point3::from(nalgebra::Vector3::from(arm::TCP_IN_GRIPPER_M));
    let tcp = &first_tcp.unwrap()["pose"]["position"];
    let tcp = nalgebra::Point3::new(v(tcp, "x"), v(tcp, "y"), v(tcp, "z"));
    assert!((tcp_from_frames - tcp).norm() < 1e-9, "{tcp_from_frames} vs {tcp}");
}

#[test]
fn the_validation_catches_a_message_off_the_schema() {
    let schema: Value = serde_json::from_str(foxglove::LOG.1).unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    let good = foxglove::log(foxglove::LogLevel::Warning, "clipped", 1_000_000_123);
    assert!(validator.is_valid(&good), "{good}");
    let mut bad = good.clone();
    bad["level"] = 9.into();
    assert!(!validator.is_valid(&bad), "level 9 is no foxglove.LogLevel");
    let mut bad = good;
    bad["timestamp"]["nsec"] = 1_000_000_000u64.into();
    assert!(!validator.is_valid(&bad), "nsec past a second");
}

#[test]
fn the_attached_scene_and_urdf_rebuild_the_recorded_bodies() {
    let (bytes, _, bodies) = record();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a finished file has a summary");
    let attachment = |name: &str| {
        let index = summary
            .attachment_indexes
            .iter()
            .find(|a| a.name == name)
            .unwrap_or_else(|| panic!("no attachment {name}"));
        let attachment = mcap::read::attachment(&bytes, index).unwrap();
        String::from_utf8(attachment.data.into_owned()).unwrap()
    };
    let scene = MjModel::from_xml_string(&attachment("scene.xml")).unwrap();
    assert_eq!(scene.nbody() as usize, bodies.len(), "the attached MJCF is the recorded scene");
    let urdf = attachment("a1x.urdf");
    assert_eq!(urdf, arm::urdf());
    MjModel::from_xml_string(&urdf).unwrap();
}
