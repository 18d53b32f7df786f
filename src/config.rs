//! The one validated configuration every command runs from.
//!
//! Every struct carries serde defaults, so an empty file (or no file at all) is the complete
//! default configuration, and a user file only names what it changes. Unknown keys are an error
//! that names the key (`deny_unknown_fields`), because a misspelt hyperparameter that silently
//! falls back to its default is the worst kind of bug in an RL experiment.
//!
//! `configs/defaults.toml` spells out every default; a test keeps it equal to `Config::default()`.

pub mod annotated;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::task::TaskName;

/// `over` merged into `base`: tables key by key, recursively; any other value replaces.
fn merge_tables(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(base_table)), toml::Value::Table(over_table)) => merge_tables(base_table, over_table),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// Errors in reading or checking a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("invalid config {origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("invalid config {origin}: `{field}` {problem}")]
    Invalid { origin: String, field: &'static str, problem: String },
    #[error("invalid config {origin}: `{field}` must be a finite number, got {value}")]
    NotFinite { origin: String, field: String, value: f64 },
}

/// The first non-finite float anywhere in `value`, with its dotted path (array entries as
/// `field[i]`). TOML has `nan` and `inf` literals, and no field of a config means either.
fn first_non_finite(value: &toml::Value, path: &str) -> Option<(String, f64)> {
    match value {
        toml::Value::Float(x) if !x.is_finite() => Some((path.to_string(), *x)),
        toml::Value::Table(table) => table.iter().find_map(|(key, v)| {
            let child = if path.is_empty() { key.clone() } else { format!("{path}.{key}") };
            first_non_finite(v, &child)
        }),
        toml::Value::Array(items) => items.iter().enumerate().find_map(|(i, v)| first_non_finite(v, &format!("{path}[{i}]"))),
        _ => None,
    }
}

/// Everything a run needs. Sections map one-to-one to TOML tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Which task to run. Overridden by `--task`.
    pub task: TaskName,
    /// Master seed; episode `i` of a run is reset with a seed derived from it.
    pub seed: u64,
    /// What the env drives: the MuJoCo simulation, or the A1X path (driver, CAN frames,
    /// safety layer) against the emulated arm. Overridden by `--robot`.
    pub robot: crate::robot::Robot,
    /// The person's device on the real arm and in `pact teleop` (`--device`).
    pub intervention_device: crate::teleop::InterventionDevice,
    pub control: ControlConfig,
    pub workspace: WorkspaceConfig,
    pub insertion: InsertionConfig,
    pub press: crate::task::press::PressConfig,
    pub pick: crate::task::pick::PickConfig,
    pub pick_place: crate::task::pick_place::PickPlaceConfig,
    pub assembly: crate::task::assembly::AssemblyConfig,
    pub operator: OperatorConfig,
    pub demo: DemoConfig,
    pub sac: SacConfig,
    pub pact: PactConfig,
    pub training: TrainingConfig,
    pub a1x: A1xConfig,
    pub spacemouse: crate::teleop::spacemouse::SpaceMouseConfig,
    pub gamepad: crate::teleop::gamepad::GamepadConfig,
    pub keyboard: crate::teleop::keyboard::KeyboardConfig,
    pub safety: crate::safety::SafetyConfig,
    pub vision: crate::vision::VisionConfig,
}

/// Upper bounds that keep a typo from passing as a setting (a learning rate of 3 instead of
/// 3e-4) or from asking for more memory than any machine has.
const MAX_LEARNING_RATE: f64 = 1.0;
const MAX_TEMPERATURE: f64 = 100.0;
const MAX_LOSS_WEIGHT: f64 = 1000.0;
const MAX_BATCH_SIZE: usize = 65_536;
const MAX_WIDTH: usize = 8192;
const MAX_REPLAY_CAPACITY: usize = 50_000_000;

impl Default for Config {
    fn default() -> Self {
        Self {
            task: TaskName::Insertion,
            seed: 0,
            robot: crate::robot::Robot::Sim,
            intervention_device: crate::teleop::InterventionDevice::Spacemouse,
            control: ControlConfig::default(),
            workspace: WorkspaceConfig::default(),
            insertion: InsertionConfig::default(),
            press: Default::default(),
            pick: Default::default(),
            pick_place: Default::default(),
            assembly: Default::default(),
            operator: OperatorConfig::default(),
            demo: DemoConfig::default(),
            sac: SacConfig::default(),
            pact: PactConfig::default(),
            training: TrainingConfig::default(),
            a1x: A1xConfig::default(),
            spacemouse: crate::teleop::spacemouse::SpaceMouseConfig::default(),
            gamepad: crate::teleop::gamepad::GamepadConfig::default(),
            keyboard: crate::teleop::keyboard::KeyboardConfig::default(),
            safety: crate::safety::SafetyConfig::default(),
            vision: crate::vision::VisionConfig::default(),
        }
    }
}

/// Control loop and action scaling, shared by the simulation and the real arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    /// Policy (env step) rate. The paper's table lists 500 Hz for its real-robot stack; a
    /// SpaceMouse-driven end-effector policy here runs at HIL-SERL's 10 Hz.
    pub control_hz: f64,
    /// MuJoCo physics step.
    pub physics_timestep_s: f64,
    /// Translation per step at |action| = 1, per axis, in the base frame.
    pub max_translation_m_per_step: f64,
    /// Rotation per step at |action| = 1, per axis, in the base frame.
    pub max_rotation_rad_per_step: f64,
    /// Damping lambda of the damped-least-squares IK, (J J^T + lambda^2 I).
    pub ik_damping: f64,
    /// Most DLS iterations per control step.
    pub ik_max_iterations: usize,
    /// IK stops once the position error is below this and the rotation error below 10x it (rad).
    pub ik_tolerance_m: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            control_hz: 10.0,
            physics_timestep_s: 0.002,
            max_translation_m_per_step: 0.015,
            max_rotation_rad_per_step: 0.1,
            ik_damping: 0.02,
            ik_max_iterations: 8,
            ik_tolerance_m: 1e-4,
        }
    }
}

impl ControlConfig {
    /// Physics steps per env step (control_hz and physics_timestep_s are checked to divide).
    pub fn substeps(&self) -> usize {
        (1.0 / (self.control_hz * self.physics_timestep_s)).round() as usize
    }
}

/// Where the TCP may go. Targets outside are clipped before IK, never passed through.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorkspaceConfig {
    /// Lower corner of the TCP box, base frame.
    pub tcp_min_in_base_m: [f64; 3],
    /// Upper corner of the TCP box, base frame.
    pub tcp_max_in_base_m: [f64; 3],
    /// Largest angle between the tool axis and straight down.
    pub max_tilt_rad: f64,
    /// Joint targets stay this far inside the joint limits.
    pub joint_limit_margin_rad: f64,
}

impl Default for WorkspaceConfig {
    fn default() -> Self {
        Self {
            tcp_min_in_base_m: [0.18, -0.17, 0.05],
            tcp_max_in_base_m: [0.44, 0.17, 0.26],
            max_tilt_rad: 0.35,
            joint_limit_margin_rad: 0.02,
        }
    }
}

/// The peg-in-hole task (paper appendix, "Insertion").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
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
    fn default() -> Self {
        Self {
            horizon_steps: 100,
            peg_side_m: 0.02,
            peg_length_m: 0.07,
            peg_tip_beyond_tcp_m: 0.055,
            clearance_m: 0.003,
            board_thickness_m: 0.04,
            board_half_size_m: 0.06,
            insertion_depth_m: 0.025,
            board_center_in_base_m: [0.30, 0.0],
            board_xy_range_m: [0.04, 0.05],
            board_yaw_range_rad: 0.3,
            start_tip_height_m: [0.06, 0.10],
            start_xy_range_m: [0.05, 0.06],
            start_yaw_range_rad: 0.25,
        }
    }
}

/// The simulated operator: a task-aware controller with human-like imperfection that records
/// demonstrations and, during training, takes over from the policy as a person would.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OperatorConfig {
    /// Fraction of the remaining position error the operator tries to close per step (the
    /// action still saturates at `control.max_translation_m_per_step`).
    pub translation_gain: f64,
    /// Fraction of the remaining rotation error closed per step.
    pub rotation_gain: f64,
    /// Per-episode speed factor drawn uniformly in [min, max]: people differ from run to run.
    pub speed_range: [f64; 2],
    /// Std of Gaussian noise added to every action component (action units), at full speed.
    pub noise_std: f64,
    /// Noise floor near the goal, where a person slows down (action units).
    pub fine_noise_std: f64,
    /// Chance per step of starting a hesitation (near-zero actions).
    pub hesitation_probability: f64,
    /// A hesitation lasts a uniformly drawn number of steps in [min, max].
    pub hesitation_steps: [usize; 2],
    /// Lateral error below which the peg is lined up with the hole and may descend.
    pub align_tolerance_m: f64,
    /// Height above the board at which the operator lines the peg up before descending.
    pub approach_height_m: f64,
    /// Steps between the policy first deviating and the operator taking over.
    pub reaction_delay_steps: usize,
    /// A takeover lasts at least this many steps.
    pub min_takeover_steps: usize,
    /// Deviation: the policy's translation points away from the operator's by more than this
    /// (cosine of the angle; 0 = more than 90 degrees off) ...
    pub deviation_cos_threshold: f64,
    /// ... while moving at least this fast (action units).
    pub deviation_min_speed: f64,
    /// Deviation: distance to the goal shrank by less than `stall_min_progress_m` over this window.
    pub stall_window_steps: usize,
    /// See `stall_window_steps`.
    pub stall_min_progress_m: f64,
    /// Deviation: pressing into the board harder than this before the peg is in.
    pub max_contact_force_n: f64,
    /// Back on track (hand back): lateral error below this ...
    pub on_track_lateral_m: f64,
    /// ... and yaw error below this.
    pub on_track_yaw_rad: f64,
    /// `expert`: the task expert's corrections, a takeover exactly `reaction_delay_steps`
    /// after each deviation began; `human_like`: a fallible person (`[operator.human_like]`).
    pub profile: crate::teleop::scripted::OperatorProfile,
    pub human_like: crate::teleop::scripted::HumanLikeConfig,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            translation_gain: 0.8,
            rotation_gain: 0.6,
            speed_range: [0.4, 0.7],
            noise_std: 0.15,
            fine_noise_std: 0.04,
            hesitation_probability: 0.05,
            hesitation_steps: [2, 5],
            align_tolerance_m: 0.0015,
            approach_height_m: 0.012,
            reaction_delay_steps: 3,
            min_takeover_steps: 6,
            deviation_cos_threshold: 0.0,
            deviation_min_speed: 0.25,
            stall_window_steps: 10,
            stall_min_progress_m: 0.005,
            max_contact_force_n: 20.0,
            on_track_lateral_m: 0.004,
            on_track_yaw_rad: 0.06,
            profile: crate::teleop::scripted::OperatorProfile::Expert,
            human_like: crate::teleop::scripted::HumanLikeConfig::default(),
        }
    }
}

/// `pact demo`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DemoConfig {
    /// Successful demonstrations to record (the paper uses 20 per task).
    pub episodes: usize,
    /// Give up after this many attempts in total.
    pub max_attempts: usize,
}

impl Default for DemoConfig {
    fn default() -> Self {
        Self { episodes: 20, max_attempts: 60 }
    }
}

/// RLPD-style SAC, shared by HIL-SERL and PACT (paper appendix, hyperparameter table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Discount factor gamma.
    pub gamma: f64,
    /// Target network update rate tau (Polyak).
    pub tau: f64,
    /// Batch size: half online, half demo (256 = 128 replay + 128 demo).
    pub batch_size: usize,
    /// Actor learning rate.
    pub actor_lr: f64,
    /// Critic learning rate.
    pub critic_lr: f64,
    /// Temperature learning rate.
    pub temperature_lr: f64,
    /// Adam epsilon, set explicitly (burn's default is 1e-5, PyTorch's and JAX's 1e-8).
    pub adam_epsilon: f64,
    /// SAC temperature initialisation alpha_0.
    pub initial_temperature: f64,
    /// Target entropy per action dimension: -|A|/2 overall.
    pub target_entropy_per_action_dim: f64,
    /// Critic ensemble size.
    pub critic_ensemble_size: usize,
    /// Actor / critic hidden sizes.
    pub hidden_dims: Vec<usize>,
    /// Critic-to-actor update ratio: critic steps per actor step.
    pub critic_actor_ratio: usize,
    /// Bounds of the actor's log standard deviation.
    pub log_std_range: [f64; 2],
    /// Subtract alpha log pi(a'|s') in the Bellman target (soft backup). Off, as the paper's
    /// Eq. 1 (r + gamma Q_tgt(s', a'), no entropy term) and HIL-SERL's agents
    /// (`backup_entropy=False`): the soft term would also shift Q away from the Monte Carlo
    /// return the critic-bias diagnostics compare it with.
    pub backup_entropy: bool,
    /// Grasp critic (learned-gripper tasks): reward added on steps whose gripper command
    /// changes the gripper's state (HIL-SERL's grasp_penalty).
    pub grasp_penalty: f64,
    /// Grasp critic learning rate (Adam, the critics' epsilon; target rate tau as above).
    pub grasp_critic_lr: f64,
    /// Exploration of the gripper in training: with this probability per step the agent's
    /// gripper command is drawn uniformly from close / stay / open instead of the grasp
    /// critic's argmax (HIL-SERL acts greedily: 0). Evaluation is always greedy.
    pub grasp_epsilon: f64,
    /// Rate of the exponential moving average of the actor's (and the grasp critic's)
    /// parameters, `avg <- rate * online + (1 - rate) * avg` after every actor step, which
    /// evaluations, the best checkpoint and `pact eval` run instead of the online networks
    /// (training still acts with the online ones). Not in the paper (0: off, as the paper
    /// and HIL-SERL deploy the online actor).
    pub policy_average_rate: f64,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            gamma: 0.98,
            tau: 0.005,
            batch_size: 256,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            temperature_lr: 3e-4,
            adam_epsilon: 1e-8,
            initial_temperature: 1e-2,
            target_entropy_per_action_dim: -0.5,
            critic_ensemble_size: 2,
            hidden_dims: vec![256, 256],
            critic_actor_ratio: 2,
            log_std_range: [-20.0, 2.0],
            backup_entropy: false,
            grasp_penalty: -0.02,
            grasp_critic_lr: 3e-4,
            grasp_epsilon: 0.0,
            policy_average_rate: 0.0,
        }
    }
}

/// PACT on top of the HIL-SERL learner (paper sections 3.2-3.4 and the appendix table). With
/// both switches off the learner is exactly HIL-SERL; the progress model and segment
/// localisation still run then, as diagnostics (they only label data).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PactConfig {
    /// Critic side: the counterfactual Bellman correction y - omega(t) A_cf (Eq. 6-8).
    /// Off is ablation C1.
    pub critic_correction: bool,
    /// Actor side: the mean-space preference loss lambda_pref L_pref (Eq. 9-10). Off is
    /// ablation C2.
    pub preference_loss: bool,
    /// The repulsion term 1 / (||tanh(mu) - a_pi||^2 + epsilon) of L_pref. Off, the loss is
    /// its attraction term alone: behaviour cloning of the operator's action at takeover
    /// states (`--algo hil-serl-bc`, the control that separates imitation from preference),
    /// and the gripper preference margin is off too.
    pub preference_repulsion: bool,
    /// Correction decay rate beta in omega(t) = exp(-beta (t_r - t) / (t_r - t_a)).
    pub correction_decay_rate: f64,
    /// Preference batch size.
    pub preference_batch_size: usize,
    /// Preference loss weight lambda_pref.
    pub preference_weight: f64,
    /// epsilon in the repulsion term 1 / (||tanh(mu) - a_pi||^2 + epsilon). The paper gives
    /// none; 1.0 bounds the repulsion term by 1 (the attraction term's size one action unit
    /// away) and its gradient by 4 + 4/epsilon^2 = 8 per dimension (Proposition 1).
    pub preference_epsilon: f64,
    /// Preference pairs kept (oldest dropped first).
    pub preference_capacity: usize,
    /// Weight lambda_g of the grasp critic's margin loss on operator steps whose gripper
    /// command had another effect than the policy's proposal (our extension: the paper's
    /// preference loss covers the continuous action only). Applied with `preference_loss`, for
    /// tasks with a learned gripper; 0 (the default) only measures it. Alone it did not help
    /// pick & place; pick & place and assembly set it to 1.0 together with
    /// `training.takeover_penalty` and `sac.grasp_epsilon` (docs/pick-place-2026-12-16.md).
    pub gripper_preference_weight: f64,
    /// The margin m by which the operator's gripper command is to outrank the dispreferred
    /// ones in Q (the returns are in [0, 1]).
    pub gripper_preference_margin: f64,
    /// Which episodes the progress model localises segments in: the paper's section 3.2 says
    /// intervention-containing *successful* ones, its Algorithm 1 every episode with an
    /// intervention. Default: Algorithm 1's (`any_intervention`). Preference pairs are taken at
    /// every takeover either way.
    pub localise_in: LocaliseIn,
    pub progress: ProgressConfig,
    pub segments: SegmentConfig,
}

/// `pact.localise_in`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LocaliseIn {
    /// Every episode with a takeover (Algorithm 1).
    #[default]
    AnyIntervention,
    /// Only episodes with a takeover that end in success (section 3.2).
    Successful,
}

impl Default for PactConfig {
    fn default() -> Self {
        Self {
            critic_correction: true,
            preference_loss: true,
            preference_repulsion: true,
            correction_decay_rate: 3.0,
            preference_batch_size: 16,
            preference_weight: 0.2,
            preference_epsilon: 1.0,
            preference_capacity: 100_000,
            gripper_preference_weight: 0.0,
            gripper_preference_margin: 0.05,
            localise_in: LocaliseIn::AnyIntervention,
            progress: ProgressConfig::default(),
            segments: SegmentConfig::default(),
        }
    }
}

/// The progress model f_psi (Eq. 2-3, appendix "Progress Model Training").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProgressConfig {
    /// Output size d_p of the proprioceptive encoder g_prop (linear, on q_t - q_0).
    pub proprio_embedding_dim: usize,
    /// Output size of the task-state encoder (linear, on the simulation's task features
    /// x_t - x_0; 0 disables it).
    pub task_embedding_dim: usize,
    /// Size of the frozen image features per camera slot (0 until the vision path exists).
    pub image_feature_dim: usize,
    /// Head widths, each Linear -> LayerNorm -> ReLU, then a sigmoid output.
    pub hidden_dims: Vec<usize>,
    /// Pseudo-label loss weight lambda_prog.
    pub progress_weight: f64,
    /// Monte Carlo return loss weight lambda_mc.
    pub mc_weight: f64,
    /// Terminal segment |T_end| as a fraction of the episode.
    pub terminal_fraction: f64,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Full-batch gradient steps on the demonstrations.
    pub train_steps: usize,
}

impl Default for ProgressConfig {
    fn default() -> Self {
        Self {
            proprio_embedding_dim: 64,
            task_embedding_dim: 64,
            image_feature_dim: 0,
            hidden_dims: vec![128, 64],
            progress_weight: 1.0,
            mc_weight: 0.1,
            terminal_fraction: 0.1,
            learning_rate: 3e-4,
            train_steps: 2000,
        }
    }
}

/// Suboptimal segment localisation (Eq. 4-5, appendix "Suboptimal Segment Localization").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentConfig {
    /// Regression window W_reg, steps.
    pub regression_window_steps: usize,
    /// Regression threshold delta_reg (progress units).
    pub regression_threshold: f64,
    /// Recovery length K: consecutive progress increases that end a segment.
    pub recovery_steps: usize,
    /// Fallback window W_fb, steps: the segment when no anomaly precedes t_h.
    pub fallback_window_steps: usize,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        Self { regression_window_steps: 4, regression_threshold: 0.045, recovery_steps: 3, fallback_window_steps: 5 }
    }
}

/// The real Galaxea A1X over CAN-FD.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct A1xConfig {
    /// SocketCAN interface (the vendor's stack expects can0).
    pub interface: String,
    /// CAN-FD nominal and data bitrates, bit/s (set on the interface with `ip link`).
    pub nominal_bitrate: u32,
    pub data_bitrate: u32,
    /// Setpoint streaming rate of the driver's thread.
    pub stream_hz: f64,
    /// Feedback older than this is a fault (the arm sends it at 200 Hz).
    pub feedback_timeout_ms: f64,
    /// How long `connect` waits for the first feedback.
    pub connect_timeout_ms: u64,
    /// Feedback that does not change for this long while the arm is told to move is a fault
    /// (a released arm keeps sending its last reading).
    pub frozen_feedback_ms: f64,
    /// Position gains sent with every setpoint (only p_des is known to act; these are the
    /// values reported to work).
    pub kp: f64,
    pub kd: f64,
    /// Per-joint zero offsets: reading = true angle + offset (J3 reads about +0.026 at rest).
    pub joint_offsets_rad: [f64; 6],
    /// Setpoint frames streamed at the current position before the enable sequence.
    pub enable_hold_frames: u32,
    /// How long a reset's move to the start pose takes (one leg of it: a longer move goes in
    /// several legs, each within the safety layer's joint-step and TCP-speed limits).
    pub reset_duration_s: f64,
    /// Attempts at reaching the start pose (recovering a driver fault in between) before the
    /// reset is handed to the operator (real arm: hold, and wait for Enter) or fails
    /// (emulated arm: nobody to hand it to).
    pub reset_attempts: u32,
}

impl Default for A1xConfig {
    fn default() -> Self {
        Self {
            interface: "can0".into(),
            nominal_bitrate: 1_000_000,
            data_bitrate: 5_000_000,
            stream_hz: 200.0,
            feedback_timeout_ms: 50.0,
            connect_timeout_ms: 1000,
            frozen_feedback_ms: 200.0,
            kp: 20.0,
            kd: 1.0,
            joint_offsets_rad: [0.0, 0.0, 0.026, 0.0, 0.0, 0.0],
            enable_hold_frames: 10,
            reset_duration_s: 2.0,
            reset_attempts: 3,
        }
    }
}

/// The actor/learner loop (paper appendix, "Training framework").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainingConfig {
    /// Env steps to train for (the default budget of `pact train`).
    pub max_env_steps: u64,
    /// The budget instead when the models observe pixels (`--obs pixels`), for tasks that need
    /// more env steps from cameras than from the state; unset, `max_env_steps`.
    pub pixel_max_env_steps: Option<u64>,
    /// Initial transitions collected before learning starts.
    pub training_starts: usize,
    /// The actor takes the learner's parameters every this many learner steps.
    pub param_sync_interval: u64,
    /// Demonstrations recorded with the operator when no demo file is given.
    pub demo_episodes: usize,
    /// Online replay capacity (transitions).
    pub replay_capacity: usize,
    /// Learner steps per env step in synchronous mode.
    pub learner_steps_per_env_step: usize,
    /// Bounded actor -> learner channel, transitions.
    pub channel_capacity: usize,
    /// Simulated actors feeding the one learner (async runtime), each its own env, operator
    /// and episode seeds; the env-step budget is theirs together.
    pub actors: usize,
    /// Save a checkpoint every this many env steps (and at the end, and on Ctrl-C).
    pub checkpoint_interval_env_steps: u64,
    /// Episodes that the success and intervention rates on the progress bar average over.
    pub recent_episodes: usize,
    /// Evaluation episodes at the end of `pact train` (0: none).
    pub final_eval_episodes: usize,
    /// Threads the CPU backend's kernels use (rayon's pool); 0 leaves rayon's default.
    pub compute_threads: usize,
    /// Evaluate the policy (no operator, mean action, held-out seeds) every this many env
    /// steps during training (0: never); the learning curve behind "env steps to 90%".
    pub eval_interval_env_steps: u64,
    /// Episodes per periodic evaluation.
    pub eval_episodes: usize,
    /// With a policy average (`sac.policy_average_rate` > 0), also evaluate the online
    /// policy at every periodic evaluation, on the same seeds (`online_success_rate` in the
    /// eval curve): what the averaging changes, at twice the evaluation time.
    pub evaluate_online_policy: bool,
    /// Reward taken off the policy's last step before each takeover (RLIF's intervention
    /// reward, added to the task reward; in neither HIL-SERL nor the paper; 0 = off). With a
    /// sparse task reward and an operator who finishes what the policy leaves, a stall that
    /// summons the operator is otherwise worth as much as doing the work (see the pick &
    /// place notes in docs/). Applied by the learner once the episode has ended, for every
    /// algorithm alike.
    pub takeover_penalty: f64,
}

impl Default for TrainingConfig {
    fn default() -> Self {
        Self {
            max_env_steps: 15_000,
            pixel_max_env_steps: None,
            training_starts: 100,
            param_sync_interval: 50,
            demo_episodes: 20,
            replay_capacity: 200_000,
            learner_steps_per_env_step: 1,
            channel_capacity: 1024,
            actors: 1,
            checkpoint_interval_env_steps: 5_000,
            recent_episodes: 20,
            final_eval_episodes: 50,
            compute_threads: 1,
            eval_interval_env_steps: 1_000,
            eval_episodes: 20,
            evaluate_online_policy: false,
            takeover_penalty: 0.0,
        }
    }
}

impl Config {
    /// Parses a user's TOML text and validates it. What the text leaves out comes from its
    /// task's embedded `configs/<task>.toml` (the task the text names, else `task`, else
    /// insertion), and from the shared defaults under that. `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Self::layered(text, origin, None)
    }

    /// Reads and validates a TOML file (see [`Config::from_toml_str`]); `task`, when given,
    /// replaces the file's task and chooses the embedded task config under it.
    pub fn from_file(path: &Path, task: Option<TaskName>) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
        Self::layered(&text, &path.display().to_string(), task)
    }

    /// The embedded configuration for a task (configs/<task>.toml compiled in), so that
    /// `--task insertion` needs no file on disk.
    pub fn for_task(task: TaskName) -> Result<Self, ConfigError> {
        let (origin, text) = task.embedded_config();
        let config: Config =
            toml::from_str(text).map_err(|e| ConfigError::Parse { origin: origin.to_string(), message: e.to_string() })?;
        config.validate(origin)?;
        Ok(config)
    }

    /// `text` merged table by table over the task's embedded config, then deserialised (so
    /// unknown keys and bad values are still the text's errors) and validated.
    fn layered(text: &str, origin: &str, task: Option<TaskName>) -> Result<Self, ConfigError> {
        let parse_error = |message: String| ConfigError::Parse { origin: origin.to_string(), message };
        let user: toml::Table = toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
        let task = match (task, user.get("task")) {
            (Some(task), _) => task,
            (None, Some(value)) => {
                let name = value.as_str().ok_or_else(|| parse_error(format!("`task` must be a string, got {value}")))?;
                name.parse().map_err(parse_error)?
            }
            (None, None) => TaskName::Insertion,
        };
        let (_, embedded) = task.embedded_config();
        let mut merged: toml::Table = toml::from_str(embedded).expect("the embedded task configs parse (tested)");
        merge_tables(&mut merged, user);
        merged.insert("task".into(), toml::Value::String(task.as_str().into()));
        let config: Config = merged.try_into().map_err(|e: toml::de::Error| parse_error(e.to_string()))?;
        config.validate(origin)?;
        Ok(config)
    }

    /// Checks the cross-field invariants serde cannot express.
    #[allow(clippy::neg_cmp_op_on_partial_ord, reason = "`!(x > 0.0)` rejects NaN along with the values out of range")]
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let invalid = |field: &'static str, problem: String| {
            Err(ConfigError::Invalid { origin: origin.to_string(), field, problem })
        };
        // One rule for every float field, before any range check can be fooled by a NaN.
        let tree = toml::Value::try_from(self).map_err(|e| ConfigError::Parse { origin: origin.to_string(), message: e.to_string() })?;
        if let Some((field, value)) = first_non_finite(&tree, "") {
            return Err(ConfigError::NotFinite { origin: origin.to_string(), field, value });
        }
        let c = &self.control;
        if !(1.0..=1000.0).contains(&c.control_hz) {
            return invalid("control.control_hz", format!("must be in [1, 1000] Hz, got {}", c.control_hz));
        }
        if !(c.physics_timestep_s > 0.0 && c.physics_timestep_s <= 0.01) {
            return invalid("control.physics_timestep_s", format!("must be in (0, 0.01], got {}", c.physics_timestep_s));
        }
        let ratio = 1.0 / (c.control_hz * c.physics_timestep_s);
        if (ratio - ratio.round()).abs() > 1e-6 || ratio.round() < 1.0 {
            return invalid(
                "control.control_hz",
                format!("1/control_hz must be a whole number of physics steps ({} s), got {ratio:.4}", c.physics_timestep_s),
            );
        }
        for (field, value) in [
            ("control.max_translation_m_per_step", c.max_translation_m_per_step),
            ("control.max_rotation_rad_per_step", c.max_rotation_rad_per_step),
            ("control.ik_damping", c.ik_damping),
            ("control.ik_tolerance_m", c.ik_tolerance_m),
        ] {
            if !(value > 0.0 && value.is_finite()) {
                return invalid(field, format!("must be positive, got {value}"));
            }
        }
        if c.ik_max_iterations == 0 {
            return invalid("control.ik_max_iterations", "must be at least 1".into());
        }
        let w = &self.workspace;
        for axis in 0..3 {
            if !(w.tcp_min_in_base_m[axis] < w.tcp_max_in_base_m[axis]) {
                return invalid(
                    "workspace.tcp_min_in_base_m",
                    format!("must be below tcp_max_in_base_m on every axis (axis {axis})"),
                );
            }
        }
        if !(w.max_tilt_rad >= 0.0 && w.max_tilt_rad < std::f64::consts::FRAC_PI_2) {
            return invalid("workspace.max_tilt_rad", format!("must be in [0, pi/2), got {}", w.max_tilt_rad));
        }
        let t = &self.insertion;
        if t.horizon_steps == 0 {
            return invalid("insertion.horizon_steps", "must be at least 1".into());
        }
        if !(t.clearance_m >= 0.0) {
            return invalid("insertion.clearance_m", format!("must not be negative, got {}", t.clearance_m));
        }
        if !(t.insertion_depth_m > 0.0 && t.insertion_depth_m < t.board_thickness_m) {
            return invalid(
                "insertion.insertion_depth_m",
                format!("must be in (0, board_thickness_m = {}), got {}", t.board_thickness_m, t.insertion_depth_m),
            );
        }
        if !(t.peg_side_m + t.clearance_m < 2.0 * t.board_half_size_m) {
            return invalid("insertion.board_half_size_m", "the hole must fit inside the board".into());
        }
        if !(t.start_tip_height_m[0] <= t.start_tip_height_m[1] && t.start_tip_height_m[0] > 0.0) {
            return invalid("insertion.start_tip_height_m", "must be [min, max] with 0 < min <= max".into());
        }
        for check in [self.press.validate(), self.pick.validate(), self.pick_place.validate(), self.assembly.validate(), self.vision.validate()] {
            if let Err((field, problem)) = check {
                return invalid(field, problem);
            }
        }
        let o = &self.operator;
        if !(o.speed_range[0] > 0.0 && o.speed_range[0] <= o.speed_range[1] && o.speed_range[1] <= 1.0) {
            return invalid("operator.speed_range", "must be [min, max] with 0 < min <= max <= 1 (a fraction of full speed)".into());
        }
        if !(o.noise_std >= 0.0 && o.fine_noise_std >= 0.0 && o.noise_std <= 1.0 && o.fine_noise_std <= 1.0) {
            return invalid("operator.noise_std", "noise_std and fine_noise_std must be in [0, 1] (action units)".into());
        }
        if o.hesitation_steps[0] > o.hesitation_steps[1] {
            return invalid("operator.hesitation_steps", "must be [min, max] with min <= max".into());
        }
        if !(0.0..=1.0).contains(&o.hesitation_probability) {
            return invalid("operator.hesitation_probability", "must be in [0, 1]".into());
        }
        if o.stall_window_steps == 0 {
            return invalid("operator.stall_window_steps", "must be at least 1".into());
        }
        if let Err((field, problem)) = o.human_like.validate() {
            return invalid(field, problem);
        }
        let sac = &self.sac;
        if !(0.0..1.0).contains(&sac.gamma) {
            return invalid("sac.gamma", format!("must be in [0, 1), got {}", sac.gamma));
        }
        if !(sac.tau > 0.0 && sac.tau <= 1.0) {
            return invalid("sac.tau", format!("must be in (0, 1], got {}", sac.tau));
        }
        if sac.batch_size < 2 {
            return invalid("sac.batch_size", "must be at least 2 (half online, half demo)".into());
        }
        if sac.hidden_dims.is_empty() || sac.hidden_dims.contains(&0) {
            return invalid("sac.hidden_dims", "must be one or more positive widths".into());
        }
        if sac.critic_ensemble_size == 0 || sac.critic_actor_ratio == 0 {
            return invalid("sac.critic_ensemble_size", "ensemble size and critic_actor_ratio must be at least 1".into());
        }
        if !(sac.initial_temperature > 0.0 && sac.initial_temperature <= MAX_TEMPERATURE) {
            return invalid("sac.initial_temperature", format!("must be in (0, {MAX_TEMPERATURE}], got {}", sac.initial_temperature));
        }
        for (field, lr) in [
            ("sac.actor_lr", sac.actor_lr),
            ("sac.critic_lr", sac.critic_lr),
            ("sac.temperature_lr", sac.temperature_lr),
            ("sac.grasp_critic_lr", sac.grasp_critic_lr),
            ("pact.progress.learning_rate", self.pact.progress.learning_rate),
        ] {
            if !(lr > 0.0 && lr <= MAX_LEARNING_RATE) {
                return invalid(field, format!("must be in (0, {MAX_LEARNING_RATE}], got {lr}"));
            }
        }
        if !(sac.adam_epsilon > 0.0 && sac.adam_epsilon <= 1.0) {
            return invalid("sac.adam_epsilon", format!("must be in (0, 1], got {}", sac.adam_epsilon));
        }
        if !(sac.target_entropy_per_action_dim.abs() <= 10.0) {
            return invalid("sac.target_entropy_per_action_dim", format!("must be in [-10, 10], got {}", sac.target_entropy_per_action_dim));
        }
        if sac.batch_size > MAX_BATCH_SIZE || sac.hidden_dims.iter().any(|&w| w > MAX_WIDTH) || sac.critic_ensemble_size > 16 {
            return invalid(
                "sac.batch_size",
                format!("batch_size at most {MAX_BATCH_SIZE}, hidden widths at most {MAX_WIDTH} and critic_ensemble_size at most 16 (larger would not fit in memory)"),
            );
        }
        if !(0.0..=1.0).contains(&sac.grasp_epsilon) {
            return invalid("sac.grasp_epsilon", format!("must be a probability in [0, 1], got {}", sac.grasp_epsilon));
        }
        if !(0.0..1.0).contains(&sac.policy_average_rate) {
            return invalid("sac.policy_average_rate", format!("must be in [0, 1) (0: evaluate the online actor), got {}", sac.policy_average_rate));
        }
        if !(sac.grasp_penalty <= 0.0 && sac.grasp_penalty > -1.0) {
            return invalid("sac.grasp_penalty", format!("must be in (-1, 0] (a small cost per gripper toggle), got {}", sac.grasp_penalty));
        }
        if !(sac.grasp_critic_lr > 0.0 && sac.grasp_critic_lr.is_finite()) {
            return invalid("sac.grasp_critic_lr", format!("must be positive and finite, got {}", sac.grasp_critic_lr));
        }
        if !(sac.log_std_range[0] < sac.log_std_range[1]) {
            return invalid("sac.log_std_range", "must be [min, max] with min < max".into());
        }
        let training = &self.training;
        if !(0.0..=1.0).contains(&training.takeover_penalty) {
            return invalid("training.takeover_penalty", format!("must be in [0, 1] (the task reward is 1 on success), got {}", training.takeover_penalty));
        }
        if !(1..=64).contains(&training.actors) {
            return invalid("training.actors", format!("must be 1 to 64, got {}", training.actors));
        }
        if training.param_sync_interval == 0 || training.channel_capacity == 0 || training.replay_capacity == 0 {
            return invalid("training", "param_sync_interval, channel_capacity and replay_capacity must be positive".into());
        }
        if training.learner_steps_per_env_step == 0 {
            return invalid("training.learner_steps_per_env_step", "must be at least 1 (with 0 the sync runtime never learns)".into());
        }
        if training.replay_capacity < training.training_starts.max(self.sac.batch_size) {
            return invalid(
                "training.replay_capacity",
                format!(
                    "must hold at least training_starts ({}) and a batch ({}) of transitions, got {}",
                    training.training_starts, self.sac.batch_size, training.replay_capacity
                ),
            );
        }
        if training.replay_capacity > MAX_REPLAY_CAPACITY || self.pact.preference_capacity > MAX_REPLAY_CAPACITY {
            return invalid("training.replay_capacity", format!("replay and preference capacities must be at most {MAX_REPLAY_CAPACITY}"));
        }
        if training.demo_episodes == 0 {
            return invalid("training.demo_episodes", "RLPD needs demonstrations: at least 1".into());
        }
        if training.eval_interval_env_steps > 0 && training.eval_episodes == 0 {
            return invalid("training.eval_episodes", "must be at least 1 when eval_interval_env_steps is set".into());
        }
        let pact = &self.pact;
        if !(pact.correction_decay_rate >= 0.0 && pact.correction_decay_rate.is_finite()) {
            return invalid("pact.correction_decay_rate", format!("must be finite and >= 0, got {}", pact.correction_decay_rate));
        }
        if !(pact.preference_epsilon > 0.0 && pact.preference_epsilon.is_finite()) {
            return invalid("pact.preference_epsilon", format!("must be positive (it bounds the repulsion), got {}", pact.preference_epsilon));
        }
        if !(0.0..=MAX_LOSS_WEIGHT).contains(&pact.preference_weight) {
            return invalid("pact.preference_weight", format!("must be in [0, {MAX_LOSS_WEIGHT}], got {}", pact.preference_weight));
        }
        if !(0.0..=MAX_LOSS_WEIGHT).contains(&pact.gripper_preference_weight) {
            return invalid("pact.gripper_preference_weight", format!("must be in [0, {MAX_LOSS_WEIGHT}], got {}", pact.gripper_preference_weight));
        }
        if !(0.0..=1.0).contains(&pact.gripper_preference_margin) {
            return invalid("pact.gripper_preference_margin", format!("must be in [0, 1] (returns lie in [0, 1]), got {}", pact.gripper_preference_margin));
        }
        if pact.preference_batch_size == 0 || pact.preference_capacity == 0 {
            return invalid("pact.preference_batch_size", "preference_batch_size and preference_capacity must be at least 1".into());
        }
        let progress = &pact.progress;
        if progress.proprio_embedding_dim == 0 || progress.hidden_dims.is_empty() || progress.hidden_dims.contains(&0) {
            return invalid("pact.progress.hidden_dims", "the encoder and head widths must be positive".into());
        }
        if !(progress.terminal_fraction > 0.0 && progress.terminal_fraction <= 1.0) {
            return invalid("pact.progress.terminal_fraction", format!("must be in (0, 1], got {}", progress.terminal_fraction));
        }
        if !((0.0..=MAX_LOSS_WEIGHT).contains(&progress.progress_weight) && (0.0..=MAX_LOSS_WEIGHT).contains(&progress.mc_weight)) {
            return invalid("pact.progress.progress_weight", format!("the loss weights must be in [0, {MAX_LOSS_WEIGHT}]"));
        }
        if progress.hidden_dims.iter().chain([&progress.proprio_embedding_dim, &progress.task_embedding_dim]).any(|&w| w > MAX_WIDTH) {
            return invalid("pact.progress.hidden_dims", format!("widths must be at most {MAX_WIDTH}"));
        }
        let seg = &pact.segments;
        if seg.regression_window_steps == 0 || seg.recovery_steps == 0 {
            return invalid("pact.segments.regression_window_steps", "W_reg and K must be at least 1".into());
        }
        if !(seg.regression_threshold >= 0.0 && seg.regression_threshold < 1.0) {
            return invalid("pact.segments.regression_threshold", format!("must be in [0, 1), got {}", seg.regression_threshold));
        }
        if let Err(e) = self.spacemouse.validate() {
            return invalid("spacemouse.axis_map", e.to_string());
        }
        if !(self.spacemouse.full_scale > 0.0 && (0.0..1.0).contains(&self.spacemouse.dead_band)) {
            return invalid("spacemouse.dead_band", "full_scale must be positive and dead_band in [0, 1)".into());
        }
        if !((0.0..1.0).contains(&self.gamepad.dead_band) && self.gamepad.gain.is_finite() && self.gamepad.gain > 0.0) {
            return invalid("gamepad.dead_band", "dead_band must be in [0, 1) and gain positive".into());
        }
        if !((0.0..=1.0).contains(&self.keyboard.speed) && (1..=5_000).contains(&self.keyboard.hold_ms)) {
            return invalid("keyboard.speed", format!("speed must be in [0, 1] and hold_ms in 1..=5000, got {} and {}", self.keyboard.speed, self.keyboard.hold_ms));
        }
        if self.intervention_device == crate::teleop::InterventionDevice::Keyboard && self.robot == crate::robot::Robot::A1x {
            return invalid("intervention_device", "the keyboard has no dead-man behaviour (a terminal reports presses, not releases): use the SpaceMouse or a gamepad on the real arm".into());
        }
        let safety = &self.safety;
        if !(safety.max_joint_step_rad > 0.0 && safety.max_tcp_speed_m_per_s > 0.0 && safety.workspace_tolerance_m >= 0.0) {
            return invalid("safety.max_joint_step_rad", "the step and speed limits must be positive, the tolerance >= 0".into());
        }
        let a1x = &self.a1x;
        if !(a1x.stream_hz >= 10.0 && a1x.stream_hz <= 1000.0) {
            return invalid("a1x.stream_hz", format!("must be in [10, 1000], got {}", a1x.stream_hz));
        }
        if !(a1x.feedback_timeout_ms > 0.0) {
            return invalid("a1x.feedback_timeout_ms", "must be positive".into());
        }
        if !(a1x.reset_duration_s > 0.0 && a1x.reset_duration_s <= 60.0) {
            return invalid("a1x.reset_duration_s", format!("must be in (0, 60], got {}", a1x.reset_duration_s));
        }
        if !(1..=100).contains(&a1x.reset_attempts) {
            return invalid("a1x.reset_attempts", format!("must be in [1, 100], got {}", a1x.reset_attempts));
        }
        if a1x.joint_offsets_rad.iter().any(|o| !o.is_finite() || o.abs() > 0.5) {
            return invalid("a1x.joint_offsets_rad", "each offset must be finite and within 0.5 rad".into());
        }
        if self.demo.max_attempts < self.demo.episodes {
            return invalid("demo.max_attempts", "must be at least demo.episodes".into());
        }
        Ok(())
    }

    /// The resolved configuration as TOML, for logs and checkpoints.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("Config always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every numeric leaf of `value` (array entries included), as paths of keys and indices.
    fn numeric_leaves(value: &toml::Value, path: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
        match value {
            toml::Value::Integer(_) | toml::Value::Float(_) => out.push(path.clone()),
            toml::Value::Table(table) => {
                for (key, v) in table {
                    path.push(key.clone());
                    numeric_leaves(v, path, out);
                    path.pop();
                }
            }
            toml::Value::Array(items) => {
                for (i, v) in items.iter().enumerate() {
                    path.push(i.to_string());
                    numeric_leaves(v, path, out);
                    path.pop();
                }
            }
            _ => {}
        }
    }

    fn leaf_mut<'a>(value: &'a mut toml::Value, path: &[String]) -> &'a mut toml::Value {
        path.iter().fold(value, |v, key| match v {
            toml::Value::Table(t) => t.get_mut(key).unwrap(),
            toml::Value::Array(a) => &mut a[key.parse::<usize>().unwrap()],
            _ => unreachable!("leaves are reached through tables and arrays"),
        })
    }

    /// Every numeric field of every task's config, set to NaN, infinities, negative, zero and
    /// huge values: a clean error or an accepted config, never a panic; a non-finite float is
    /// always an error that names the field.
    #[test]
    fn every_numeric_field_with_absurd_values_is_an_error_or_accepted_never_a_panic() {
        for task in TaskName::ALL {
            let base = toml::Value::try_from(Config::for_task(task).unwrap()).unwrap();
            let mut leaves = Vec::new();
            numeric_leaves(&base, &mut Vec::new(), &mut leaves);
            assert!(leaves.len() > 100, "{task}: {} numeric fields", leaves.len());
            for path in &leaves {
                let is_float = matches!(leaf_mut(&mut base.clone(), path), toml::Value::Float(_));
                let candidates: Vec<toml::Value> = if is_float {
                    [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -1.0, 0.0, 1e30].map(toml::Value::Float).to_vec()
                } else {
                    [0, -1, 1 << 40, i64::MAX].map(toml::Value::Integer).to_vec()
                };
                for candidate in candidates {
                    let mut mutated = base.clone();
                    *leaf_mut(&mut mutated, path) = candidate.clone();
                    let text = toml::to_string(&mutated).unwrap();
                    let field = path.join(".");
                    let result = std::panic::catch_unwind(|| Config::from_toml_str(&text, "walk"));
                    let result = result.unwrap_or_else(|_| panic!("{task}: {field} = {candidate} panicked"));
                    if let toml::Value::Float(x) = candidate
                        && !x.is_finite()
                    {
                        let err = result.expect_err(&format!("{task}: {field} = {x} was accepted")).to_string();
                        let named = path.iter().rfind(|k| k.parse::<usize>().is_err()).unwrap();
                        assert!(err.contains(named.as_str()), "{task}: {field} = {x}: {err}");
                    }
                }
            }
        }
    }

    #[test]
    fn defaults_file_matches_serde_defaults() {
        let text = include_str!("../configs/defaults.toml");
        assert_eq!(Config::from_toml_str(text, "configs/defaults.toml").unwrap(), Config::default());
    }

    #[test]
    fn insertion_file_matches_serde_defaults() {
        assert_eq!(Config::for_task(TaskName::Insertion).unwrap(), Config::default());
    }

    #[test]
    fn every_task_has_an_embedded_config_naming_it() {
        for task in TaskName::ALL {
            let config = Config::for_task(task).unwrap_or_else(|e| panic!("{task}: {e}"));
            assert_eq!(config.task, task);
            // A task file changes only its own table and what the task needs of the shared
            // ones; the other tasks' tables stay at their defaults.
            let default = Config::default();
            if task != TaskName::Pick {
                assert_eq!(config.pick, default.pick, "{task}");
            }
            // The paper's SAC hyperparameters for every task; pick & place and assembly add
            // gripper exploration and pick & place a policy average, which the paper's table
            // does not cover.
            let sac = SacConfig { grasp_epsilon: default.sac.grasp_epsilon, policy_average_rate: default.sac.policy_average_rate, ..config.sac.clone() };
            assert_eq!(sac, default.sac, "{task}: the SAC hyperparameters are the paper's for every task");
        }
        // The three options beyond the paper (docs/pick-place-2026-12-16.md) for pick & place
        // and assembly, the rest of their PACT sections as the paper's.
        for task in [TaskName::PickPlace, TaskName::Assembly] {
            let config = Config::for_task(task).unwrap();
            assert_eq!((config.training.takeover_penalty, config.sac.grasp_epsilon, config.pact.gripper_preference_weight), (0.1, 0.03, 1.0), "{task}");
            assert_eq!(PactConfig { gripper_preference_weight: 0.0, ..config.pact.clone() }, Config::default().pact, "{task}");
        }
        assert_eq!(Config::for_task(TaskName::PickPlace).unwrap().sac.policy_average_rate, 0.001);
        // Pick from pixels: its own budget and the average.
        let pick = Config::for_task(TaskName::Pick).unwrap();
        assert_eq!((pick.training.pixel_max_env_steps, pick.sac.policy_average_rate), (Some(50_000), 0.001));
        assert!(TaskName::ALL.iter().filter(|&&t| t != TaskName::Pick).all(|&t| Config::for_task(t).unwrap().training.pixel_max_env_steps.is_none()));
        let others = [TaskName::Press, TaskName::Insertion, TaskName::Pick].map(|t| Config::for_task(t).unwrap());
        assert!(others.iter().all(|c| c.training.takeover_penalty == 0.0 && c.sac.grasp_epsilon == 0.0 && c.pact.gripper_preference_weight == 0.0));
    }

    #[test]
    fn a_task_table_is_validated_by_name() {
        let err = Config::from_toml_str("[pick]\nbanana_mass_kg = -1.0\n", "x.toml").unwrap_err().to_string();
        assert!(err.contains("pick.banana_mass_kg"), "{err}");
        let err = Config::from_toml_str("[press]\nsuccess_travel_m = 0.05\n", "x.toml").unwrap_err().to_string();
        assert!(err.contains("press.success_travel_m"), "{err}");
    }

    #[test]
    fn a_user_file_layers_over_its_tasks_embedded_config() {
        // The pick task's own workspace (lower, for grasping) survives a file that changes
        // something else, and the file's change is applied.
        let config = Config::from_toml_str("task = \"pick\"\n[training]\nmax_env_steps = 123\n", "x.toml").unwrap();
        assert_eq!(config.workspace, Config::for_task(TaskName::Pick).unwrap().workspace);
        assert_eq!(config.training.max_env_steps, 123);
        assert_eq!(config.pick, Config::for_task(TaskName::Pick).unwrap().pick);
        // A file's value inside a task table replaces only that key.
        let config = Config::from_toml_str("task = \"assembly\"\n[assembly]\npeg_height_m = 0.03\n", "x.toml").unwrap();
        assert_eq!(config.assembly.peg_height_m, 0.03);
        assert_eq!(config.assembly.peg_spacing_m, Config::for_task(TaskName::Assembly).unwrap().assembly.peg_spacing_m);
    }

    #[test]
    fn empty_file_is_the_default_config() {
        assert_eq!(Config::from_toml_str("", "empty").unwrap(), Config::default());
    }

    #[test]
    fn unknown_key_is_an_error_naming_the_key() {
        let err = Config::from_toml_str("[control]\ncontrol_hzz = 5.0\n", "test.toml").unwrap_err();
        let message = err.to_string();
        assert!(message.contains("control_hzz"), "{message}");
        assert!(message.contains("test.toml"), "{message}");
    }

    #[test]
    fn unknown_top_level_table_is_an_error() {
        let err = Config::from_toml_str("[learnr]\nbatch = 3\n", "x.toml").unwrap_err();
        assert!(err.to_string().contains("learnr"), "{err}");
    }

    #[test]
    fn unknown_task_is_an_error_listing_the_tasks() {
        let err = Config::from_toml_str("task = \"juggling\"\n", "x.toml").unwrap_err();
        let message = err.to_string();
        assert!(message.contains("juggling") && message.contains("insertion"), "{message}");
    }

    #[test]
    fn partial_file_overrides_only_what_it_names() {
        let config = Config::from_toml_str("[insertion]\nclearance_m = 0.005\n", "x.toml").unwrap();
        assert_eq!(config.insertion.clearance_m, 0.005);
        assert_eq!(config.control, ControlConfig::default());
    }

    #[test]
    fn the_policy_average_rate_is_a_fraction_below_one() {
        for bad in ["-0.1", "1.0", "nan"] {
            let err = Config::from_toml_str(&format!("[sac]\npolicy_average_rate = {bad}\n"), "x.toml").unwrap_err().to_string();
            assert!(err.contains("sac.policy_average_rate"), "{bad}: {err}");
        }
        assert_eq!(Config::from_toml_str("[sac]\npolicy_average_rate = 0.001\n", "x.toml").unwrap().sac.policy_average_rate, 0.001);
    }

    #[test]
    fn control_rate_must_divide_into_physics_steps() {
        let err = Config::from_toml_str("[control]\ncontrol_hz = 7.0\n", "x.toml").unwrap_err();
        assert!(err.to_string().contains("control.control_hz"), "{err}");
        assert_eq!(ControlConfig::default().substeps(), 50);
    }

    #[test]
    fn config_round_trips_through_toml() {
        let config = Config::default();
        assert_eq!(Config::from_toml_str(&config.to_toml(), "round trip").unwrap(), config);
    }
}
