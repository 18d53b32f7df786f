//! The simulated A1X in MuJoCo: one `Env` for every simulated task.
//!
//! One env step: validate the action, turn it into a TCP target (measured pose + scaled twist),
//! clip that to the workspace, solve joint targets with damped-least-squares IK on a scratch
//! `MjData` (so the physics state is never touched by IK), clip them to the joint limits,
//! hand them to the joint position servos, run `control.substeps()` physics steps, observe.

use std::sync::Arc;

use mujoco_rs::prelude::*;
use nalgebra::{Isometry3, Matrix6};
use rand::SeedableRng;
use rand::rngs::StdRng;

use crate::config::Config;
use crate::env::bodies::{self, BodyPoses, BodyShapes, site_pose};
use crate::env::control::ControlConfig;
use crate::env::gripper::GripperCommand;
use crate::env::{
    Action, Env, EnvError, EnvSpec, Observation, PROPRIO_DIM, ROBOT_STATE_NAMES, StepOutcome,
};
use crate::robot::arm::{self, ARM_DOF, FINGER_TRAVEL_M, JOINTS};
use crate::robot::ik;
use crate::robot::safety::{SafetyCounts, SafetyLayer};
use crate::robot::workspace::Workspace;
use crate::task::{Task, TaskExpert, TaskStatus, scene};

/// Most IK iterations when solving a start pose at reset (it starts far from the answer).
const RESET_IK_ITERATIONS: usize = 300;

/// Indices of the arm's joints, actuators and TCP in the compiled model.
#[derive(Debug, Clone)]
pub(crate) struct ArmIds {
    pub(crate) qpos: [usize; ARM_DOF],
    pub(crate) dof: [usize; ARM_DOF],
    pub(crate) actuators: [usize; ARM_DOF],
    pub(crate) finger_qpos: [usize; 2],
    pub(crate) gripper_actuator: usize,
    pub(crate) tcp_site: usize,
}

impl ArmIds {
    pub(crate) fn find(model: &MjModel) -> Result<Self, EnvError> {
        let id = |kind, name: &str| {
            model
                .name_to_id(kind, name)
                .ok_or_else(|| EnvError::Model(format!("arm model has no `{name}`")))
        };
        let mut qpos = [0; ARM_DOF];
        let mut dof = [0; ARM_DOF];
        let mut actuators = [0; ARM_DOF];
        for (i, joint) in JOINTS.iter().enumerate() {
            let j = id(MjtObjBase::mjOBJ_JOINT, joint.name)?;
            qpos[i] = model.jnt_qposadr()[j] as usize;
            dof[i] = model.jnt_dofadr()[j] as usize;
            actuators[i] = id(MjtObjBase::mjOBJ_ACTUATOR, &format!("act_joint{}", i + 1))?;
        }
        let finger =
            |name| id(MjtObjBase::mjOBJ_JOINT, name).map(|j| model.jnt_qposadr()[j] as usize);
        Ok(Self {
            qpos,
            dof,
            actuators,
            finger_qpos: [finger("gripper_finger_joint1")?, finger("gripper_finger_joint2")?],
            gripper_actuator: id(MjtObjBase::mjOBJ_ACTUATOR, "act_gripper")?,
            tcp_site: id(MjtObjBase::mjOBJ_SITE, "tcp")?,
        })
    }
}

/// Clip events since the env was built, for logs and the safety report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClipCounts {
    pub workspace: u64,
    pub joint_limits: u64,
}

pub struct SimEnv {
    control: ControlConfig,
    joint_limit_margin_rad: f64,
    workspace: Workspace,
    spec: EnvSpec,
    task: Box<dyn Task>,
    data: MjData<Arc<MjModel>>,
    ik_data: MjData<Arc<MjModel>>,
    ids: ArmIds,
    step_index: Option<usize>,
    clip_counts: ClipCounts,
    /// The same safety layer the real arm runs behind, on every joint target.
    safety: SafetyLayer,
    control_period_s: f64,
    /// The gripper's commanded state (true = closed); fixed closed for tasks that lock it.
    gripper_closed: bool,
    /// The compiled scene's bodies and shapes, with the composed MJCF.
    body_shapes: Arc<BodyShapes>,
    /// Cameras rendered into every observation, once attached (the renderer lives here, on
    /// the thread that steps the env, since its OpenGL context may not move).
    #[cfg(feature = "render")]
    cameras: Option<crate::camera::sim::SimCameras>,
}

impl SimEnv {
    /// Builds the scene for `config.task` and the env around it, plus that task's expert
    /// (for the scripted operator).
    pub fn with_expert(config: &Config) -> Result<(Self, Box<dyn TaskExpert>), EnvError> {
        let (mut task, expert) = super::build_task(config)?;
        let xml = scene::compose(scene::ARM_MJCF, &task.scene(), config.control.physics_timestep_s)
            .map_err(EnvError::Model)?;
        let model =
            Arc::new(MjModel::from_xml_string(&xml).map_err(|e| EnvError::Model(e.to_string()))?);
        task.bind(&model)?;
        let body_shapes = Arc::new(BodyShapes::from_model(&model, Some(xml)));
        let ids = ArmIds::find(&model)?;
        let mut state_names: Vec<String> =
            ROBOT_STATE_NAMES.iter().map(|s| s.to_string()).collect();
        state_names.extend(task.feature_names().iter().map(|s| s.to_string()));
        let spec = EnvSpec {
            task: task.name(),
            state_names,
            action_dim: crate::env::ACTION_DIM,
            proprio_dim: PROPRIO_DIM,
            control_hz: config.control.control_hz,
            horizon_steps: task.horizon_steps(),
        };
        let env = Self {
            control: config.control.clone(),
            joint_limit_margin_rad: config.workspace.joint_limit_margin_rad,
            workspace: Workspace::from(&config.workspace),
            spec,
            task,
            data: MjData::new(model.clone()),
            ik_data: MjData::new(model),
            ids,
            step_index: None,
            clip_counts: ClipCounts::default(),
            safety: SafetyLayer::new(config.safety.clone(), config.workspace.clone()).quiet(),
            control_period_s: 1.0 / config.control.control_hz,
            gripper_closed: true,
            body_shapes,
            #[cfg(feature = "render")]
            cameras: None,
        };
        Ok((env, expert))
    }

    pub fn new(config: &Config) -> Result<Self, EnvError> {
        Self::with_expert(config).map(|(env, _)| env)
    }

    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    pub fn clip_counts(&self) -> ClipCounts {
        self.clip_counts
    }

    /// What the safety layer clipped or refused so far.
    pub fn safety_counts(&self) -> SafetyCounts {
        self.safety.counts()
    }

    /// The TCP pose MuJoCo computes for arm joint positions `q_rad` (scratch data; the
    /// simulation state is untouched).
    pub fn model_tcp_in_base(&mut self, q_rad: &[f64; ARM_DOF]) -> Isometry3<f64> {
        self.set_ik_joints(q_rad);
        site_pose(&self.ik_data, self.ids.tcp_site)
    }

    /// `n` raw physics steps with the current controls: the baseline the benchmark compares
    /// env steps against.
    pub fn physics_steps(&mut self, n: usize) {
        for _ in 0..n {
            self.data.step();
        }
    }

    fn set_ik_joints(&mut self, q_rad: &[f64; ARM_DOF]) {
        let qpos = self.ik_data.qpos_mut();
        for (adr, q) in self.ids.qpos.iter().zip(q_rad) {
            qpos[*adr] = *q;
        }
        self.ik_data.kinematics();
        self.ik_data.com_pos();
    }

    fn measured_joints(&self) -> [f64; ARM_DOF] {
        let qpos = self.data.qpos();
        self.ids.qpos.map(|adr| qpos[adr])
    }

    /// Damped-least-squares IK from `seed_rad` towards `target`; joint targets are kept inside
    /// the limits (less the margin). Returns the joints and whether any limit was hit.
    fn solve_ik(
        &mut self,
        seed_rad: [f64; ARM_DOF],
        target: &Isometry3<f64>,
        iterations: usize,
    ) -> ([f64; ARM_DOF], bool) {
        let mut q = seed_rad;
        let mut limited = false;
        for _ in 0..iterations {
            self.set_ik_joints(&q);
            let error = ik::pose_error(&site_pose(&self.ik_data, self.ids.tcp_site), target);
            if ik::converged(&error, self.control.ik_tolerance_m) {
                break;
            }
            let (jacp, jacr) = self.ik_data.jac_site(true, true, self.ids.tcp_site);
            let nv = self.model().nv() as usize;
            let jacobian = Matrix6::from_fn(|row, col| {
                let dof = self.ids.dof[col];
                if row < 3 { jacp[row * nv + dof] } else { jacr[(row - 3) * nv + dof] }
            });
            let dq = ik::dls_step(&jacobian, &error, self.control.ik_damping);
            for (qi, dqi) in q.iter_mut().zip(dq.iter()) {
                *qi += dqi;
            }
            limited |= arm::clamp_to_limits(&mut q, self.joint_limit_margin_rad);
        }
        (q, limited)
    }

    /// Lays out the task for `seed` (objects randomised, the arm at the start pose the task
    /// draws, solved by IK and placed there) and returns that start pose, workspace-clipped.
    /// The episode's first observation follows from here; the emulated arm's world uses it to
    /// arrange its objects.
    pub(crate) fn arrange(&mut self, seed: u64) -> Isometry3<f64> {
        let mut rng = StdRng::seed_from_u64(seed);
        self.data.reset();
        self.ik_data.reset();
        let start = self.task.reset(&mut self.data, &mut rng);
        let (start, _) = self.workspace.clip(&start);
        let (q, _) = self.solve_ik(arm::TOOL_DOWN_POSE_RAD, &start, RESET_IK_ITERATIONS);
        // Everything starts at rest; tasks with a learned gripper start open, the others
        // closed on their payload.
        self.data.qvel_mut().fill(0.0);
        self.place_arm(&q, !self.task.learned_gripper());
        self.step_index = Some(0);
        start
    }

    /// Puts the arm at `q_rad` at rest with the gripper in its state (the objects stay): the
    /// emulated arm's world, once that arm has reached its start pose.
    pub(crate) fn place_arm(&mut self, q_rad: &[f64; ARM_DOF], gripper_closed: bool) {
        let closed = gripper_closed || !self.task.learned_gripper();
        let finger = if closed { 0.0 } else { FINGER_TRAVEL_M };
        let qpos = self.data.qpos_mut();
        for (adr, q) in self.ids.qpos.iter().zip(q_rad) {
            qpos[*adr] = *q;
        }
        qpos[self.ids.finger_qpos[0]] = finger;
        qpos[self.ids.finger_qpos[1]] = -finger;
        for adr in self.ids.dof {
            self.data.qvel_mut()[adr] = 0.0;
        }
        for (actuator, q) in self.ids.actuators.iter().zip(q_rad) {
            self.data.ctrl_mut()[*actuator] = *q;
        }
        self.set_gripper(closed);
        self.data.forward();
    }

    /// Runs the physics for `elapsed_s` (whole physics steps) with the arm's servos following
    /// from where the arm is to `q_rad` in a straight line and the fingers to the gripper's
    /// state (locked closed where the task locks it): the emulated arm's world following that
    /// arm. Returns the task's status after it (called once per look, as tasks that count
    /// holding steps expect) and the task's features.
    pub(crate) fn follow(
        &mut self,
        q_rad: &[f64; ARM_DOF],
        gripper_closed: bool,
        elapsed_s: f64,
    ) -> Result<(TaskStatus, Vec<f64>), EnvError> {
        let from = self.measured_joints();
        let steps = (elapsed_s / self.control.physics_timestep_s).round().max(1.0) as usize;
        self.set_gripper(gripper_closed || !self.task.learned_gripper());
        for k in 1..=steps {
            let along = k as f64 / steps as f64;
            for (j, actuator) in self.ids.actuators.iter().enumerate() {
                self.data.ctrl_mut()[*actuator] = from[j] + along * (q_rad[j] - from[j]);
            }
            self.data.step();
        }
        self.data.forward();
        if self.data.qpos().iter().chain(self.data.qvel()).any(|v| !v.is_finite()) {
            return Err(EnvError::Model("the emulated arm's world became unstable".into()));
        }
        let status = self.task.status(&self.data, self.gripper_closed);
        Ok((status, self.task.features(&self.data)))
    }

    /// The observation, given the task status already computed for this state (the contact
    /// scan behind it is the costliest part of observing).
    fn observe(&mut self, status: &TaskStatus) -> Result<Observation, EnvError> {
        let frames = self.capture()?;
        let qpos = self.data.qpos();
        let velocity = self.data.object_velocity(MjtObjBase::mjOBJ_SITE, self.ids.tcp_site, false);
        Ok(Observation {
            tcp_in_base: site_pose(&self.data, self.ids.tcp_site),
            // mj_objectVelocity gives (angular, linear); the state vector wants linear first.
            tcp_velocity_in_base: [
                velocity[3],
                velocity[4],
                velocity[5],
                velocity[0],
                velocity[1],
                velocity[2],
            ],
            gripper_width_m: qpos[self.ids.finger_qpos[0]] - qpos[self.ids.finger_qpos[1]],
            gripper_closed: self.gripper_closed,
            joint_positions_rad: self.measured_joints(),
            task_features: self.task.features(&self.data),
            contact_force_n: status.contact_force_n,
            frames,
            image_features: None,
        })
    }

    /// One frame per attached camera of the current scene (none attached: no frames).
    fn capture(&mut self) -> Result<crate::env::Frames, EnvError> {
        #[cfg(feature = "render")]
        if let Some(cameras) = &mut self.cameras {
            return Ok(cameras.capture(&mut self.data)?.into());
        }
        Ok(crate::env::Frames::default())
    }

    /// Drives the fingers to the commanded state: closed is the servo's closed end (the
    /// bounded actuator force then squeezes whatever is between the fingers), open its open
    /// end. The actuator drives finger 1, the equality mirrors finger 2.
    fn set_gripper(&mut self, closed: bool) {
        self.gripper_closed = closed;
        self.data.ctrl_mut()[self.ids.gripper_actuator] =
            if closed { 0.0 } else { FINGER_TRAVEL_M };
    }

    /// The current scene through `cameras` (built for this env's model, on this thread).
    #[cfg(feature = "render")]
    pub fn render(
        &mut self,
        cameras: &mut crate::camera::sim::SimCameras,
    ) -> Result<Vec<(crate::camera::CameraName, crate::camera::Frame)>, crate::camera::CameraError>
    {
        cameras.capture(&mut self.data)
    }

    /// The MuJoCo state, for tests and tools that inspect the scene (read only).
    pub fn data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }

    /// The MuJoCo state, for the viewer (which draws it and applies its mouse perturbations).
    #[cfg(feature = "viewer")]
    pub(crate) fn data_mut(&mut self) -> &mut MjData<Arc<MjModel>> {
        &mut self.data
    }

    /// The task, for tests that read its geometry.
    pub fn task(&self) -> &dyn Task {
        self.task.as_ref()
    }
}

impl Env for SimEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    #[cfg(feature = "render")]
    fn attach_cameras(
        &mut self,
        cameras: &[crate::camera::CameraName],
        size_px: u32,
    ) -> Result<(), EnvError> {
        let attached = crate::camera::sim::SimCameras::new(self.model(), cameras, size_px)?;
        self.cameras = Some(attached);
        Ok(())
    }

    fn reset(&mut self, seed: u64) -> Result<Observation, EnvError> {
        self.arrange(seed);
        let status = self.task.status(&self.data, self.gripper_closed);
        self.observe(&status)
    }

    fn step(&mut self, action: &Action) -> Result<StepOutcome, EnvError> {
        let step_index = self.step_index.ok_or(EnvError::NotReset)?;
        let action = action.validated()?;

        let target = crate::env::twist_target(
            &site_pose(&self.data, self.ids.tcp_site),
            &action,
            &self.control,
        );
        let (target, clipped) = self.workspace.clip(&target);
        let (q_target, joint_clipped) =
            self.solve_ik(self.measured_joints(), &target, self.control.ik_max_iterations);
        let q_target =
            self.safety.filter(&self.measured_joints(), &q_target, self.control_period_s);
        for (actuator, value) in self.ids.actuators.iter().zip(q_target) {
            self.data.ctrl_mut()[*actuator] = value;
        }
        if self.task.learned_gripper() {
            let closed = GripperCommand::from_action(action.gripper()).apply(self.gripper_closed);
            self.set_gripper(closed);
        }

        self.physics_steps(self.control.substeps());
        self.data.forward();
        if self.data.qpos().iter().chain(self.data.qvel()).any(|v| !v.is_finite()) {
            self.step_index = None;
            return Err(EnvError::Unstable { step: step_index });
        }

        self.clip_counts.workspace += clipped.any() as u64;
        self.clip_counts.joint_limits += joint_clipped as u64;
        let step_index = step_index + 1;
        self.step_index = Some(step_index);
        let status = self.task.status(&self.data, self.gripper_closed);
        Ok(StepOutcome::sparse(
            self.observe(&status)?,
            status.success,
            step_index,
            self.spec.horizon_steps,
            clipped.any(),
            joint_clipped,
        ))
    }

    fn reset_summary(&self) -> serde_json::Value {
        self.task.reset_summary()
    }

    fn safety_counts(&self) -> Option<SafetyCounts> {
        Some(self.safety.counts())
    }

    fn body_shapes(&self) -> Option<Arc<BodyShapes>> {
        Some(self.body_shapes.clone())
    }

    fn body_poses_in_world(&self) -> Option<BodyPoses> {
        Some(bodies::poses_from_data(&self.data))
    }
}
