//! The hand-written MJCF (assets/a1x.xml) against forward kinematics computed independently
//! from the A1X joint table (src/arm.rs, nalgebra only).

use pact::config::Config;
use pact::robot::arm::{self, ARM_DOF, JOINTS};
use pact::world::sim::SimEnv;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn assert_model_matches_table(env: &mut SimEnv, q: &[f64; ARM_DOF]) {
    let model = env.model_tcp_in_base(q);
    let table = arm::tcp_in_base(q);
    let position_error_m = (model.translation.vector - table.translation.vector).norm();
    let rotation_error_rad = model.rotation.angle_to(&table.rotation);
    assert!(position_error_m < 1e-3, "q = {q:?}: TCP differs by {position_error_m} m");
    assert!(
        rotation_error_rad < 1e-3,
        "q = {q:?}: TCP rotation differs by {rotation_error_rad} rad"
    );
}

#[test]
fn model_tcp_matches_independent_fk_at_named_poses() {
    let mut env = SimEnv::new(&Config::default()).unwrap();
    for q in [
        [0.0; ARM_DOF],
        arm::HOME_POSE_RAD,
        arm::TOOL_DOWN_POSE_RAD,
        [0.5, 1.2, -0.4, -1.0, 0.7, 1.5],
    ] {
        assert_model_matches_table(&mut env, &q);
    }
}

#[test]
fn model_tcp_matches_independent_fk_at_random_poses_within_limits() {
    let mut env = SimEnv::new(&Config::default()).unwrap();
    let mut rng = StdRng::seed_from_u64(7);
    for _ in 0..200 {
        let q: [f64; ARM_DOF] =
            std::array::from_fn(|i| rng.random_range(JOINTS[i].lower_rad..=JOINTS[i].upper_rad));
        assert_model_matches_table(&mut env, &q);
    }
}

#[test]
fn model_joint_limits_and_axes_follow_the_table() {
    let env = SimEnv::new(&Config::default()).unwrap();
    let model = env.model();
    for joint in &JOINTS {
        let id = model.name_to_id(mujoco_rs::prelude::MjtObjBase::mjOBJ_JOINT, joint.name).unwrap();
        assert_eq!(model.jnt_range()[id], [joint.lower_rad, joint.upper_rad], "{}", joint.name);
        assert_eq!(model.jnt_axis()[id], joint.axis, "{}", joint.name);
    }
}

#[test]
fn the_generated_urdf_places_every_link_where_the_table_does() {
    use mujoco_rs::prelude::*;
    let model =
        std::sync::Arc::new(MjModel::from_xml_string(&arm::urdf()).expect("MuJoCo loads the URDF"));
    let mut data = MjData::new(model.clone());
    let mut rng = StdRng::seed_from_u64(11);
    for _ in 0..50 {
        let q: [f64; ARM_DOF] =
            std::array::from_fn(|i| rng.random_range(JOINTS[i].lower_rad..=JOINTS[i].upper_rad));
        for (i, joint) in JOINTS.iter().enumerate() {
            let j = model.name_to_id(MjtObjBase::mjOBJ_JOINT, joint.name).unwrap();
            data.qpos_mut()[model.jnt_qposadr()[j] as usize] = q[i];
        }
        data.forward();
        let poses = pact::env::bodies::poses_from_data(&data);
        for (name, table) in arm::LINK_NAMES.iter().zip(arm::link_poses_in_base(&q)) {
            // MuJoCo fuses a fixed joint's child into its parent: gripper_link is arm_link6
            // plus the fixed offset.
            let (body, offset) = match model.name_to_id(MjtObjBase::mjOBJ_BODY, name) {
                Some(b) => (b, nalgebra::Isometry3::identity()),
                None => (
                    model.name_to_id(MjtObjBase::mjOBJ_BODY, arm::LINK_NAMES[ARM_DOF - 1]).unwrap(),
                    nalgebra::Isometry3::translation(
                        arm::GRIPPER_IN_LINK6_M[0],
                        arm::GRIPPER_IN_LINK6_M[1],
                        arm::GRIPPER_IN_LINK6_M[2],
                    ),
                ),
            };
            let urdf = poses[body] * offset;
            assert!(
                (urdf.translation.vector - table.translation.vector).norm() < 1e-9,
                "{name} at q = {q:?}"
            );
            assert!(urdf.rotation.angle_to(&table.rotation) < 1e-9, "{name} at q = {q:?}");
        }
    }
}

#[test]
fn the_simulation_reports_each_link_where_the_table_puts_it() {
    let config = Config::default();
    let mut env = SimEnv::new(&config).unwrap();
    let observation = pact::env::Env::reset(&mut env, 5).unwrap();
    let shapes = pact::env::Env::body_shapes(&env).unwrap();
    let poses = pact::env::Env::body_poses_in_world(&env).unwrap();
    assert_eq!(poses.len(), shapes.names.len());
    assert_eq!(shapes.names[0], pact::env::bodies::WORLD_FRAME);
    let table = arm::link_poses_in_base(&observation.joint_positions_rad);
    for (name, table) in arm::LINK_NAMES.iter().zip(table) {
        let body =
            shapes.names.iter().position(|n| n == name).unwrap_or_else(|| panic!("no body {name}"));
        assert!(
            (poses[body].translation.vector - table.translation.vector).norm() < 1e-6,
            "{name}"
        );
    }
    assert!(
        shapes.geoms.iter().any(|g| shapes.names[g.body] == "gripper_link"),
        "the gripper has a shape"
    );
    assert!(
        shapes.mjcf.as_deref().is_some_and(|x| x.contains("<mujoco")),
        "the composed scene is kept"
    );
}
