//! The safety layer: between every command source (policy, operator, teleop) and every driver
//! (simulation, A1X). It sees the measured joints and the joint target of one control tick
//! and returns the target that may be sent, never the unchecked one.
//!
//! Checks, in order, each counted when it changes the command:
//! 1. **e-stop**: pressed, the target is the measured position (hold; the A1X has no brakes,
//!    so releasing the motors is not a stop);
//! 2. **non-finite** targets: hold;
//! 3. **joint limits** shrunk by `joint_limit_margin_rad`: clamp;
//! 4. **joint step**: the whole step is scaled so no joint moves more than
//!    `max_joint_step_rad` in one tick (the direction is kept);
//! 5. **workspace**: the target's TCP (forward kinematics) must lie in the workspace box
//!    (plus `workspace_tolerance_m`); otherwise the step is cut back along its line to the
//!    last point inside (a TCP already outside may only move back in);
//! 6. **TCP speed**: the step is scaled so the TCP moves at most `max_tcp_speed_m_per_s`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::robot::arm::{self, ARM_DOF};
use crate::robot::workspace::WorkspaceConfig;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Largest change of any joint target in one control tick.
    pub max_joint_step_rad: f64,
    /// Largest TCP speed a command may ask for.
    pub max_tcp_speed_m_per_s: f64,
    /// How far beyond the workspace box a TCP may be before a command counts as outside
    /// (IK converges to within `control.ik_tolerance_m`).
    pub workspace_tolerance_m: f64,
}

impl Default for SafetyConfig {
    /// `[safety]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "safety")
    }
}

/// Rejections and clips, by rule, since the layer was made.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SafetyCounts {
    pub commands: u64,
    pub estop: u64,
    pub non_finite: u64,
    pub joint_limit: u64,
    pub joint_step: u64,
    pub workspace: u64,
    pub tcp_speed: u64,
}

impl SafetyCounts {
    pub fn interventions(&self) -> u64 {
        self.estop
            + self.non_finite
            + self.joint_limit
            + self.joint_step
            + self.workspace
            + self.tcp_speed
    }
}

pub struct SafetyLayer {
    config: SafetyConfig,
    workspace: WorkspaceConfig,
    estop: Arc<AtomicBool>,
    counts: SafetyCounts,
    /// Log changed commands at debug level rather than as warnings.
    quiet: bool,
}

/// Bisection steps when cutting a step back to the workspace boundary.
const BISECTION_STEPS: usize = 30;

impl SafetyLayer {
    pub fn new(config: SafetyConfig, workspace: WorkspaceConfig) -> Self {
        Self {
            config,
            workspace,
            estop: Arc::new(AtomicBool::new(false)),
            counts: SafetyCounts::default(),
            quiet: false,
        }
    }

    /// For the simulation, where a policy exploring at the workspace's edge is part of
    /// learning: changed commands are counted (the run's metrics and the person's status line
    /// report them) and logged at debug level only. On an arm they are warnings.
    pub fn quiet(mut self) -> Self {
        self.quiet = true;
        self
    }

    /// The e-stop input: set it (a button, a signal handler, a lost device) and every later
    /// command holds.
    pub fn estop(&self) -> Arc<AtomicBool> {
        self.estop.clone()
    }

    pub fn counts(&self) -> SafetyCounts {
        self.counts
    }

    /// How far the TCP of `q` is outside the box (0 inside, tolerance included).
    fn outside_m(&self, q: &[f64; ARM_DOF]) -> f64 {
        let p = arm::tcp_in_base(q).translation.vector;
        let tol = self.config.workspace_tolerance_m;
        (0..3)
            .map(|i| {
                (self.workspace.tcp_min_in_base_m[i] - tol - p[i])
                    .max(p[i] - self.workspace.tcp_max_in_base_m[i] - tol)
                    .max(0.0)
            })
            .fold(0.0, f64::max)
    }

    /// Counts one change by `rule` and logs it, at the 1st, 10th, 100th ... occurrence (a
    /// policy pushing at a limit every tick would flood the log otherwise).
    fn count(quiet: bool, count: &mut u64, rule: &str) {
        *count += 1;
        let n = *count;
        if is_power_of_ten(n) {
            if quiet {
                tracing::debug!("safety layer: {rule} changed a command ({n} so far)");
            } else {
                tracing::warn!("safety layer: {rule} changed a command ({n} so far)");
            }
        }
    }

    /// The command that may be sent this tick (`dt_s` long) from `measured` towards `target`.
    pub fn filter(
        &mut self,
        measured: &[f64; ARM_DOF],
        target: &[f64; ARM_DOF],
        dt_s: f64,
    ) -> [f64; ARM_DOF] {
        self.counts.commands += 1;
        if self.estop.load(Ordering::SeqCst) {
            Self::count(self.quiet, &mut self.counts.estop, "estop");
            return *measured;
        }
        if target.iter().chain(measured).any(|v| !v.is_finite()) {
            Self::count(self.quiet, &mut self.counts.non_finite, "non finite");
            return *measured;
        }
        let mut q = *target;
        if arm::clamp_to_limits(&mut q, self.workspace.joint_limit_margin_rad) {
            Self::count(self.quiet, &mut self.counts.joint_limit, "joint limit");
        }
        // s = 1 is the target itself, bit for bit (a command that breaks no rule passes as is).
        let along = |s: f64| -> [f64; ARM_DOF] {
            if s == 1.0 {
                q
            } else {
                std::array::from_fn(|j| measured[j] + s * (q[j] - measured[j]))
            }
        };
        let mut s = 1.0f64;
        let largest_step = (0..ARM_DOF).map(|j| (q[j] - measured[j]).abs()).fold(0.0, f64::max);
        if largest_step > self.config.max_joint_step_rad {
            s = self.config.max_joint_step_rad / largest_step;
            Self::count(self.quiet, &mut self.counts.joint_step, "joint step");
        }
        let start_outside = self.outside_m(measured);
        if self.outside_m(&along(s)) > start_outside {
            // Cut back to the last point no further outside than the start.
            let (mut inside, mut out) = (0.0, s);
            for _ in 0..BISECTION_STEPS {
                let mid = (inside + out) / 2.0;
                if self.outside_m(&along(mid)) > start_outside { out = mid } else { inside = mid }
            }
            s = inside;
            Self::count(self.quiet, &mut self.counts.workspace, "workspace");
        }
        let p0: Vector3<f64> = arm::tcp_in_base(measured).translation.vector;
        let speed = (arm::tcp_in_base(&along(s)).translation.vector - p0).norm() / dt_s.max(1e-6);
        if speed > self.config.max_tcp_speed_m_per_s {
            let limit = self.config.max_tcp_speed_m_per_s * dt_s;
            let (mut ok, mut too_far) = (0.0, s);
            for _ in 0..BISECTION_STEPS {
                let mid = (ok + too_far) / 2.0;
                if (arm::tcp_in_base(&along(mid)).translation.vector - p0).norm() > limit {
                    too_far = mid
                } else {
                    ok = mid
                }
            }
            s = ok;
            Self::count(self.quiet, &mut self.counts.tcp_speed, "tcp speed");
        }
        along(s)
    }
}

/// Whether `n` is 1, 10, 100, ...: the occurrences of a safety event that are logged.
fn is_power_of_ten(n: u64) -> bool {
    let mut m = n;
    while m >= 10 && m.is_multiple_of(10) {
        m /= 10;
    }
    m == 1
}

impl SafetyConfig {
    /// The section's rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > 0.0)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> crate::util::validate::FieldCheck {
        for (field, value) in [
            ("safety.max_joint_step_rad", self.max_joint_step_rad),
            ("safety.max_tcp_speed_m_per_s", self.max_tcp_speed_m_per_s),
        ] {
            if !(value > 0.0) {
                return Err((field, format!("must be positive, got {value}")));
            }
        }
        if !(self.workspace_tolerance_m >= 0.0) {
            return Err((
                "safety.workspace_tolerance_m",
                format!("must not be negative, got {}", self.workspace_tolerance_m),
            ));
        }
        Ok(())
    }
}
#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::arm::{JOINTS, TOOL_DOWN_POSE_RAD};
    use rand::{Rng, SeedableRng};

    fn layer() -> SafetyLayer {
        SafetyLayer::new(SafetyConfig::default(), WorkspaceConfig::default())
    }

    #[test]
    fn safety_events_are_logged_at_powers_of_ten_only() {
        let logged: Vec<u64> = (0..=2_000).filter(|&n| is_power_of_ten(n)).collect();
        assert_eq!(logged, [1, 10, 100, 1_000]);
        assert!(is_power_of_ten(10_000_000_000));
        assert!(!is_power_of_ten(110) && !is_power_of_ten(111) && !is_power_of_ten(11));
    }

    #[test]
    fn a_safe_step_passes_unchanged_and_uncounted() {
        let mut l = layer();
        let mut target = TOOL_DOWN_POSE_RAD;
        target[0] += 0.01;
        assert_eq!(l.filter(&TOOL_DOWN_POSE_RAD, &target, 0.1), target);
        assert_eq!((l.counts().commands, l.counts().interventions()), (1, 0));
    }

    #[test]
    fn joint_limits_and_steps_are_clipped_and_counted() {
        let mut l = layer();
        // J6 rolls the tool about its own axis, on which the TCP lies: only the joint rules act.
        let mut target = TOOL_DOWN_POSE_RAD;
        target[5] = 5.0; // beyond J6's 2.8798
        let q = l.filter(&TOOL_DOWN_POSE_RAD, &target, 0.1);
        assert_eq!(l.counts().joint_limit, 1);
        // Clamped to 2.8598; the step 2.8598 > 0.5 is scaled to 0.5.
        assert!((q[5] - 0.5).abs() < 1e-9, "{q:?}");
        assert_eq!((l.counts().workspace, l.counts().tcp_speed), (0, 0));
        assert!(q[5] <= JOINTS[5].upper_rad);
        assert_eq!(l.counts().joint_step, 1);
    }

    #[test]
    fn nothing_outside_the_box_passes_through() {
        let mut l = layer();
        let workspace = WorkspaceConfig::default();
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut clipped = 0;
        for _ in 0..300 {
            let target: [f64; ARM_DOF] =
                std::array::from_fn(|j| TOOL_DOWN_POSE_RAD[j] + rng.random_range(-0.45..0.45));
            let before = l.counts().workspace;
            let q = l.filter(&TOOL_DOWN_POSE_RAD, &target, 0.1);
            let p = arm::tcp_in_base(&q).translation.vector;
            for i in 0..3 {
                assert!(
                    p[i] >= workspace.tcp_min_in_base_m[i] - 0.002 - 1e-6
                        && p[i] <= workspace.tcp_max_in_base_m[i] + 0.002 + 1e-6
                );
            }
            let raw = arm::tcp_in_base(&target).translation.vector;
            let outside = (0..3).any(|i| {
                raw[i] < workspace.tcp_min_in_base_m[i] - 0.002
                    || raw[i] > workspace.tcp_max_in_base_m[i] + 0.002
            });
            if outside && l.counts().workspace > before {
                clipped += 1;
            }
            // TCP speed bound holds on every command.
            let moved = (p - arm::tcp_in_base(&TOOL_DOWN_POSE_RAD).translation.vector).norm();
            assert!(moved <= 0.5 * 0.1 + 1e-6, "{moved}");
        }
        assert!(clipped > 10, "the test reached the box's faces ({clipped} times)");
    }

    #[test]
    fn the_estop_and_non_finite_targets_hold() {
        let mut l = layer();
        let mut target = TOOL_DOWN_POSE_RAD;
        target[1] = f64::NAN;
        assert_eq!(l.filter(&TOOL_DOWN_POSE_RAD, &target, 0.1), TOOL_DOWN_POSE_RAD);
        l.estop().store(true, Ordering::SeqCst);
        let mut target = TOOL_DOWN_POSE_RAD;
        target[0] += 0.01;
        assert_eq!(l.filter(&TOOL_DOWN_POSE_RAD, &target, 0.1), TOOL_DOWN_POSE_RAD);
        assert_eq!((l.counts().non_finite, l.counts().estop), (1, 1));
    }
}
