//! The one validated configuration every command runs from.
//!
//! Every struct carries serde defaults, so an empty file (or no file at all) is the complete
//! default configuration, and a user file only names what it changes. Unknown keys are an error
//! that names the key (`deny_unknown_fields`), because a misspelt hyperparameter that silently
//! falls back to its default is the worst kind of bug in an RL experiment.
//!
//! `configs/defaults.toml` spells out every default; a test keeps it equal to `Config::default()`.

pub mod annotated;
mod deprecated;
pub mod run;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::env::control::ControlConfig;
use crate::pact::config::PactConfig;
use crate::rl::sac::config::SacConfig;
use crate::robot::Robot;
use crate::robot::driver::a1x::A1xConfig;
use crate::robot::safety::SafetyConfig;
use crate::robot::workspace::WorkspaceConfig;
use crate::task::TaskName;
use crate::task::assembly::AssemblyConfig;
use crate::task::insertion::InsertionConfig;
use crate::task::operator::OperatorConfig;
use crate::task::pick::PickConfig;
use crate::task::pick_place::PickPlaceConfig;
use crate::task::press::PressConfig;
use crate::teleop::InterventionDevice;
use crate::teleop::gamepad::GamepadConfig;
use crate::teleop::keyboard::KeyboardConfig;
use crate::teleop::spacemouse::SpaceMouseConfig;
use crate::util::validate::FieldCheck;
use crate::vision::VisionConfig;
use run::{DemoConfig, TrainingConfig};

/// `over` merged into `base`: tables key by key, recursively; any other value replaces.
fn merge_tables(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(base_table)), toml::Value::Table(over_table)) => {
                merge_tables(base_table, over_table)
            }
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
        toml::Value::Array(items) => {
            items.iter().enumerate().find_map(|(i, v)| first_non_finite(v, &format!("{path}[{i}]")))
        }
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
    pub robot: Robot,
    /// The person's device on the real arm and in `pact teleop` (`--device`).
    pub intervention_device: InterventionDevice,
    pub control: ControlConfig,
    pub workspace: WorkspaceConfig,
    pub insertion: InsertionConfig,
    pub press: PressConfig,
    pub pick: PickConfig,
    pub pick_place: PickPlaceConfig,
    pub assembly: AssemblyConfig,
    pub operator: OperatorConfig,
    pub demo: DemoConfig,
    pub sac: SacConfig,
    pub pact: PactConfig,
    pub training: TrainingConfig,
    pub a1x: A1xConfig,
    pub spacemouse: SpaceMouseConfig,
    pub gamepad: GamepadConfig,
    pub keyboard: KeyboardConfig,
    pub safety: SafetyConfig,
    pub vision: VisionConfig,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            task: TaskName::Insertion,
            seed: 0,
            robot: Robot::Sim,
            intervention_device: InterventionDevice::Spacemouse,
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
            spacemouse: SpaceMouseConfig::default(),
            gamepad: GamepadConfig::default(),
            keyboard: KeyboardConfig::default(),
            safety: SafetyConfig::default(),
            vision: VisionConfig::default(),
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
        let config: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        config.validate(origin)?;
        Ok(config)
    }

    /// `text` merged table by table over the task's embedded config, then deserialised (so
    /// unknown keys and bad values are still the text's errors) and validated.
    fn layered(text: &str, origin: &str, task: Option<TaskName>) -> Result<Self, ConfigError> {
        let parse_error =
            |message: String| ConfigError::Parse { origin: origin.to_string(), message };
        let mut user: toml::Table = toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
        deprecated::upgrade(&mut user, origin)?;
        let task = match (task, user.get("task")) {
            (Some(task), _) => task,
            (None, Some(value)) => {
                let name = value
                    .as_str()
                    .ok_or_else(|| parse_error(format!("`task` must be a string, got {value}")))?;
                name.parse().map_err(parse_error)?
            }
            (None, None) => TaskName::Insertion,
        };
        let (_, embedded) = task.embedded_config();
        let mut merged: toml::Table =
            toml::from_str(embedded).expect("the embedded task configs parse (tested)");
        merge_tables(&mut merged, user);
        merged.insert("task".into(), toml::Value::String(task.as_str().into()));
        let config: Config =
            merged.try_into().map_err(|e: toml::de::Error| parse_error(e.to_string()))?;
        config.validate(origin)?;
        Ok(config)
    }

    /// Checks every section's rules (each section's own `validate`, which names the exact
    /// field) and the rules across sections, after one rule for every float.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let tree = toml::Value::try_from(self).map_err(|e| ConfigError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        if let Some((field, value)) = first_non_finite(&tree, "") {
            return Err(ConfigError::NotFinite { origin: origin.to_string(), field, value });
        }
        let sections = [
            self.control.validate(),
            self.workspace.validate(),
            self.insertion.validate(),
            self.press.validate(),
            self.pick.validate(),
            self.pick_place.validate(),
            self.assembly.validate(),
            self.vision.validate(),
            self.operator.validate(),
            self.sac.validate(),
            self.training.validate(),
            self.pact.validate(),
            self.spacemouse.validate_section(),
            self.gamepad.validate(),
            self.keyboard.validate(),
            self.safety.validate(),
            self.a1x.validate(),
            self.demo.validate(),
            self.across_sections(),
        ];
        match sections.into_iter().find_map(Result::err) {
            Some((field, problem)) => {
                Err(ConfigError::Invalid { origin: origin.to_string(), field, problem })
            }
            None => Ok(()),
        }
    }

    /// The rules that relate two sections.
    fn across_sections(&self) -> FieldCheck {
        let training = &self.training;
        if training.replay_capacity < training.training_starts.max(self.sac.batch_size) {
            return Err((
                "training.replay_capacity",
                format!(
                    "must hold at least training_starts ({}) and a batch ({}) of transitions, got {}",
                    training.training_starts, self.sac.batch_size, training.replay_capacity
                ),
            ));
        }
        if self.intervention_device == InterventionDevice::Keyboard && self.robot == Robot::A1x {
            return Err((
                "intervention_device",
                "the keyboard has no dead-man behaviour (a terminal reports presses, not releases): use the SpaceMouse or a gamepad on the real arm".into(),
            ));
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
                    [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -1.0, 0.0, 1e30]
                        .map(toml::Value::Float)
                        .to_vec()
                } else {
                    [0, -1, 1 << 40, i64::MAX].map(toml::Value::Integer).to_vec()
                };
                for candidate in candidates {
                    let mut mutated = base.clone();
                    *leaf_mut(&mut mutated, path) = candidate.clone();
                    let text = toml::to_string(&mutated).unwrap();
                    let field = path.join(".");
                    let result = std::panic::catch_unwind(|| Config::from_toml_str(&text, "walk"));
                    let result =
                        result.unwrap_or_else(|_| panic!("{task}: {field} = {candidate} panicked"));
                    if let toml::Value::Float(x) = candidate
                        && !x.is_finite()
                    {
                        let err = result
                            .expect_err(&format!("{task}: {field} = {x} was accepted"))
                            .to_string();
                        let named = path.iter().rfind(|k| k.parse::<usize>().is_err()).unwrap();
                        assert!(err.contains(named.as_str()), "{task}: {field} = {x}: {err}");
                    }
                }
            }
        }
    }

    #[test]
    fn defaults_file_matches_serde_defaults() {
        let text = include_str!("../../configs/defaults.toml");
        assert_eq!(
            Config::from_toml_str(text, "configs/defaults.toml").unwrap(),
            Config::default()
        );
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
            let sac = SacConfig {
                grasp_epsilon: default.sac.grasp_epsilon,
                policy_average_rate: default.sac.policy_average_rate,
                ..config.sac.clone()
            };
            assert_eq!(
                sac, default.sac,
                "{task}: the SAC hyperparameters are the paper's for every task"
            );
        }
        // The three options beyond the paper (docs/lab/pick-place-2026-12-16.md) for pick & place
        // and assembly, the rest of their PACT sections as the paper's.
        for task in [TaskName::PickPlace, TaskName::Assembly] {
            let config = Config::for_task(task).unwrap();
            assert_eq!(
                (
                    config.training.takeover_penalty,
                    config.sac.grasp_epsilon,
                    config.pact.gripper_preference_weight
                ),
                (0.1, 0.03, 1.0),
                "{task}"
            );
            assert_eq!(
                PactConfig { gripper_preference_weight: 0.0, ..config.pact.clone() },
                Config::default().pact,
                "{task}"
            );
        }
        assert_eq!(Config::for_task(TaskName::PickPlace).unwrap().sac.policy_average_rate, 0.001);
        // Pick from pixels: its own budget and the average.
        let pick = Config::for_task(TaskName::Pick).unwrap();
        assert_eq!(
            (pick.training.pixel_max_env_steps, pick.sac.policy_average_rate),
            (Some(50_000), 0.001)
        );
        assert!(
            TaskName::ALL.iter().filter(|&&t| t != TaskName::Pick).all(|&t| Config::for_task(t)
                .unwrap()
                .training
                .pixel_max_env_steps
                .is_none())
        );
        let others = [TaskName::Press, TaskName::Insertion, TaskName::Pick]
            .map(|t| Config::for_task(t).unwrap());
        assert!(others.iter().all(|c| c.training.takeover_penalty == 0.0
            && c.sac.grasp_epsilon == 0.0
            && c.pact.gripper_preference_weight == 0.0));
    }

    #[test]
    fn a_task_table_is_validated_by_name() {
        let err = Config::from_toml_str("[pick]\nbanana_mass_kg = -1.0\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("pick.banana_mass_kg"), "{err}");
        let err = Config::from_toml_str("[press]\nsuccess_travel_m = 0.05\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("press.success_travel_m"), "{err}");
    }

    #[test]
    fn a_user_file_layers_over_its_tasks_embedded_config() {
        // The pick task's own workspace (lower, for grasping) survives a file that changes
        // something else, and the file's change is applied.
        let config =
            Config::from_toml_str("task = \"pick\"\n[training]\nmax_env_steps = 123\n", "x.toml")
                .unwrap();
        assert_eq!(config.workspace, Config::for_task(TaskName::Pick).unwrap().workspace);
        assert_eq!(config.training.max_env_steps, 123);
        assert_eq!(config.pick, Config::for_task(TaskName::Pick).unwrap().pick);
        // A file's value inside a task table replaces only that key.
        let config = Config::from_toml_str(
            "task = \"assembly\"\n[assembly]\npeg_height_m = 0.03\n",
            "x.toml",
        )
        .unwrap();
        assert_eq!(config.assembly.peg_height_m, 0.03);
        assert_eq!(
            config.assembly.peg_spacing_m,
            Config::for_task(TaskName::Assembly).unwrap().assembly.peg_spacing_m
        );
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
            let err =
                Config::from_toml_str(&format!("[sac]\npolicy_average_rate = {bad}\n"), "x.toml")
                    .unwrap_err()
                    .to_string();
            assert!(err.contains("sac.policy_average_rate"), "{bad}: {err}");
        }
        assert_eq!(
            Config::from_toml_str("[sac]\npolicy_average_rate = 0.001\n", "x.toml")
                .unwrap()
                .sac
                .policy_average_rate,
            0.001
        );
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
