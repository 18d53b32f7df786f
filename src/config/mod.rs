//! The one validated configuration every command runs from: every section, composed, layered
//! and validated. Each section's type and rules live with the module that reads it.
//!
//! Layers, each merged table by table over the one before: `configs/defaults.toml` (every
//! shared default, written nowhere else), the task's `configs/<task>.toml` (its own section and
//! what it changes), a user's file, then the command line. So an empty file is the complete
//! default configuration and a user file only names what it changes. Unknown keys are an error
//! that names the key (`deny_unknown_fields`), because a misspelt hyperparameter that silently
//! falls back to its default is the worst kind of bug in an RL experiment; keys that moved or
//! went away are still read (`deprecated`).

pub mod annotated;
mod deprecated;
pub mod run;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::classifier::ClassifierConfig;
use crate::env::control::ControlConfig;
use crate::pact::config::PactConfig;
use crate::person::PersonConfig;
use crate::rl::extensions::ExtensionsConfig;
use crate::rl::sac::config::SacConfig;
use crate::robot::Robot;
use crate::robot::driver::a1x::A1xConfig;
use crate::robot::safety::SafetyConfig;
use crate::robot::workspace::WorkspaceConfig;
use crate::task::TaskName;
use crate::task::assembly::AssemblyConfig;
use crate::task::insertion::InsertionConfig;
use crate::task::operator::OperatorConfig;
use crate::task::operator::OperatorProfile;
use crate::task::pick::PickConfig;
use crate::task::pick_place::PickPlaceConfig;
use crate::task::press::PressConfig;
use crate::teleop::InterventionDevice;
use crate::teleop::gamepad::GamepadConfig;
use crate::teleop::keyboard::KeyboardConfig;
use crate::teleop::spacemouse::SpaceMouseConfig;
use crate::util::defaults;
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

/// A task's embedded `configs/<task>.toml` as a table.
fn embedded_table(task: TaskName) -> toml::Table {
    toml::from_str(task.embedded_config().1).expect("the embedded task configs parse (tested)")
}

/// The embedded layers for `task`: `configs/defaults.toml`, each task's own section from its
/// file (a run of one task still carries the others' sections, at their defaults), then
/// `task`'s whole file. Each file is parsed once.
fn embedded_layers(task: TaskName) -> toml::Table {
    let mut table: toml::Table =
        toml::from_str(defaults::SHARED.1).expect("the embedded defaults parse (tested)");
    let mut chosen = None;
    for each in TaskName::ALL {
        let file = embedded_table(each);
        let key = each.as_str().replace('-', "_");
        let section =
            file.get(&key).cloned().expect("every task's file has its own section (tested)");
        table.insert(key, section);
        if each == task {
            chosen = Some(file);
        }
    }
    merge_tables(&mut table, chosen.expect("TaskName::ALL holds every task"));
    table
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
#[serde(deny_unknown_fields)]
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
    /// A person in the loop (`--operator person`).
    pub person: PersonConfig,
    pub safety: SafetyConfig,
    pub vision: VisionConfig,
    /// How `pact classifier train` fits a success classifier.
    pub classifier: ClassifierConfig,
    /// The options beyond the paper and HIL-SERL (`rl::extensions`).
    pub extensions: ExtensionsConfig,
}

impl Default for Config {
    /// Insertion's embedded config: `configs/insertion.toml` over `configs/defaults.toml`.
    fn default() -> Self {
        Self::for_task(TaskName::Insertion).expect("the embedded configs are valid (tested)")
    }
}

/// The largest config file read (the full annotated config is about 30 KiB).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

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
        let text = crate::util::bounded::read_to_string(path, MAX_CONFIG_BYTES)
            .map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
        Self::layered(&text, &path.display().to_string(), task)
    }

    /// The embedded configuration for a task (its `configs/<task>.toml` over
    /// `configs/defaults.toml`, both compiled in), so that `--task insertion` needs no file.
    pub fn for_task(task: TaskName) -> Result<Self, ConfigError> {
        Self::layered("", task.embedded_config().0, Some(task))
    }

    /// `text` merged table by table over the task's embedded config, merged over the shared
    /// defaults, then deserialised (so unknown keys and bad values are still the text's errors)
    /// and validated. Every key is then present: the embedded files spell out every default.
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
        let mut merged = embedded_layers(task);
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
            self.classifier.validate(),
            self.operator.validate(),
            self.sac.validate(),
            self.training.validate(),
            self.pact.validate(),
            self.spacemouse.validate_section(),
            self.gamepad.validate(),
            self.keyboard.validate(),
            self.person.validate(),
            self.safety.validate(),
            self.a1x.validate(),
            self.demo.validate(),
            self.extensions.validate(),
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
        if self.operator.profile == OperatorProfile::Person && training.actors > 1 {
            return Err((
                "training.actors",
                format!(
                    "a person supervises one actor, got {}: set --actors 1 (or training.actors = 1)",
                    training.actors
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
mod tests;
