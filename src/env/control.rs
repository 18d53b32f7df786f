//! `[control]`: the control loop's rate and the action's scaling, shared by the simulation and
//! the real arm.

use serde::{Deserialize, Serialize};

use crate::util::validate::{FieldCheck, at_least_one, in_open_closed};

/// Control loop and action scaling, shared by the simulation and the real arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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
    /// `[control]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "control")
    }
}

impl ControlConfig {
    /// Physics steps per env step (control_hz and physics_timestep_s are checked to divide).
    pub fn substeps(&self) -> usize {
        (1.0 / (self.control_hz * self.physics_timestep_s)).round() as usize
    }
}

impl ControlConfig {
    /// The section's rules; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > 0.0)` rejects NaN along with the values out of range"
    )]
    pub fn validate(&self) -> FieldCheck {
        if !(1.0..=1000.0).contains(&self.control_hz) {
            return Err((
                "control.control_hz",
                format!("must be in [1, 1000] Hz, got {}", self.control_hz),
            ));
        }
        in_open_closed("control.physics_timestep_s", self.physics_timestep_s, 0.01)?;
        let ratio = 1.0 / (self.control_hz * self.physics_timestep_s);
        if (ratio - ratio.round()).abs() > 1e-6 || ratio.round() < 1.0 {
            return Err((
                "control.control_hz",
                format!(
                    "1/control_hz must be a whole number of physics steps ({} s), got {ratio:.4}",
                    self.physics_timestep_s
                ),
            ));
        }
        for (field, value) in [
            ("control.max_translation_m_per_step", self.max_translation_m_per_step),
            ("control.max_rotation_rad_per_step", self.max_rotation_rad_per_step),
            ("control.ik_damping", self.ik_damping),
            ("control.ik_tolerance_m", self.ik_tolerance_m),
        ] {
            if !(value > 0.0 && value.is_finite()) {
                return Err((field, format!("must be positive, got {value}")));
            }
        }
        at_least_one("control.ik_max_iterations", self.ik_max_iterations)
    }
}
