//! The config's layering and validation, against the embedded files.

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

/// Each section's `Default` reads its own table of the embedded files, so it equals that
/// section of the composed default config (a `Default` pointed at the wrong table, or a file
/// missing a key, fails here).
#[test]
fn every_sections_default_is_its_table_of_the_embedded_files() {
    let c = Config::default();
    assert_eq!(c.control, ControlConfig::default());
    assert_eq!(c.workspace, WorkspaceConfig::default());
    assert_eq!(c.operator, OperatorConfig::default());
    assert_eq!(c.operator.human_like, crate::task::operator::HumanLikeConfig::default());
    assert_eq!(c.demo, DemoConfig::default());
    assert_eq!(c.sac, SacConfig::default());
    assert_eq!(c.pact, PactConfig::default());
    assert_eq!(c.pact.progress, crate::pact::config::ProgressConfig::default());
    assert_eq!(c.pact.segments, crate::pact::config::SegmentConfig::default());
    assert_eq!(c.training, TrainingConfig::default());
    assert_eq!(c.a1x, A1xConfig::default());
    assert_eq!(c.spacemouse, SpaceMouseConfig::default());
    assert_eq!(c.gamepad, GamepadConfig::default());
    assert_eq!(c.keyboard, KeyboardConfig::default());
    assert_eq!(c.safety, SafetyConfig::default());
    assert_eq!(c.vision, VisionConfig::default());
    assert_eq!(c.vision.keypoints, crate::vision::keypoints::KeypointConfig::default());
    assert_eq!(c.vision.pretrain, crate::vision::pretrain::PretrainConfig::default());
    assert_eq!(c.vision.devices, crate::camera::CameraDevices::default());
    assert_eq!(c.insertion, InsertionConfig::default());
    assert_eq!(c.press, PressConfig::default());
    assert_eq!(c.pick, PickConfig::default());
    assert_eq!(c.pick_place, PickPlaceConfig::default());
    assert_eq!(c.assembly, AssemblyConfig::default());
}

/// The shared defaults file, given as a user file, changes nothing; nor does insertion's.
#[test]
fn the_embedded_files_as_user_files_give_the_default_config() {
    let text = include_str!("../../configs/defaults.toml");
    assert_eq!(Config::from_toml_str(text, "configs/defaults.toml").unwrap(), Config::default());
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
        // The paper's SAC and PACT hyperparameters for every task: what a task adds beyond
        // the paper is in its [extensions].
        assert_eq!(config.sac, default.sac, "{task}: the SAC hyperparameters are the paper's");
        assert_eq!(config.pact, default.pact, "{task}: the PACT hyperparameters are the paper's");
    }
    // The options beyond the paper (docs/lab/pick-place-2026-12-16.md) for pick & place and
    // assembly.
    for task in [TaskName::PickPlace, TaskName::Assembly] {
        let config = Config::for_task(task).unwrap();
        assert_eq!(
            (
                config.extensions.takeover_penalty,
                config.extensions.grasp_epsilon,
                config.extensions.gripper_preference_weight
            ),
            (0.1, 0.03, 1.0),
            "{task}"
        );
    }
    assert_eq!(
        Config::for_task(TaskName::PickPlace).unwrap().extensions.policy_average_rate,
        0.001
    );
    // Pick from pixels: its own budget and the average.
    let pick = Config::for_task(TaskName::Pick).unwrap();
    assert_eq!(
        (pick.training.pixel_max_env_steps, pick.extensions.policy_average_rate),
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
    assert!(others.iter().all(|c| c.extensions.takeover_penalty == 0.0
        && c.extensions.grasp_epsilon == 0.0
        && c.extensions.gripper_preference_weight == 0.0));
}

#[test]
fn a_task_table_is_validated_by_name() {
    let err =
        Config::from_toml_str("[pick]\nbanana_mass_kg = -1.0\n", "x.toml").unwrap_err().to_string();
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
    let config =
        Config::from_toml_str("task = \"assembly\"\n[assembly]\npeg_height_m = 0.03\n", "x.toml")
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
        let text = format!("[extensions]\npolicy_average_rate = {bad}\n");
        let err = Config::from_toml_str(&text, "x.toml").unwrap_err().to_string();
        assert!(err.contains("extensions.policy_average_rate"), "{bad}: {err}");
    }
    // The old spelling, as recorded runs carry it, still reads (deprecated).
    for text in
        ["[extensions]\npolicy_average_rate = 0.001\n", "[sac]\npolicy_average_rate = 0.001\n"]
    {
        let config = Config::from_toml_str(text, "x.toml").unwrap();
        assert_eq!(config.extensions.policy_average_rate, 0.001, "{text}");
    }
}

#[test]
fn the_human_like_profile_is_spelled_as_on_the_command_line_and_the_old_spelling_reads() {
    use crate::task::operator::OperatorProfile;
    for spelling in ["human-like", "human_like"] {
        let text = format!("[operator]\nprofile = \"{spelling}\"\n");
        let config = Config::from_toml_str(&text, "x.toml").unwrap();
        assert_eq!(config.operator.profile, OperatorProfile::HumanLike, "{spelling}");
        assert!(config.to_toml().contains("profile = \"human-like\""));
    }
}

#[test]
fn zeros_that_would_measure_or_train_nothing_are_refused() {
    for (text, field) in [
        ("[training]\nrecent_episodes = 0\n", "training.recent_episodes"),
        ("[pact.progress]\ntrain_steps = 0\n", "pact.progress.train_steps"),
    ] {
        let err = Config::from_toml_str(text, "x.toml").unwrap_err().to_string();
        assert!(err.contains(field) && err.contains("at least 1"), "{text}: {err}");
    }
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
