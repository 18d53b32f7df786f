//! `pact export --format lerobot`: a recording with camera frames exported as a LeRobot v3.0
//! dataset, read back with the Parquet reader and compared with the recording step by step.
//! (Loading it with the `lerobot` Python package is `tests/external/check_lerobot.py`, outside
//! CI: it needs PyTorch.)

use std::path::Path;

use pact::camera::CameraName;
use pact::config::Config;
use pact::env::Env;
use pact::export::ExportError;
use pact::export::lerobot::{self, CameraExport, LeRobotOptions};
use pact::export::mp4::VideoCodec;
use pact::recording::{self, RecordingWriter, RunHeader};
use pact::rollout::policy::RandomPolicy;
use pact::rollout::{derive_seed, run_episode};
use pact::teleop::scripted::{Mode, ScriptedOperator};
use pact::world::sim::SimEnv;
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::record::{ListAccessor, Row, RowAccessor};
use serde_json::Value;

const IMAGE_PX: u32 = 32;

/// Two supervised episodes of a random policy with both cameras attached.
fn record(path: &Path) {
    let mut config = Config::default();
    config.insertion.horizon_steps = 40;
    let (mut env, expert) = SimEnv::with_expert(&config).unwrap();
    env.attach_cameras(&CameraName::ALL, IMAGE_PX).unwrap();
    let mut operator = ScriptedOperator::new(
        config.operator.clone(),
        config.control.control_hz,
        Mode::Supervise,
        expert,
    );
    let mut policy = RandomPolicy::new();
    let mut writer =
        RecordingWriter::create(path, &RunHeader::new("test", config.to_toml(), env.spec()), false)
            .unwrap();
    for i in 0..2 {
        let episode = run_episode(
            &mut env,
            Some(&mut policy),
            Some(&mut operator),
            i,
            derive_seed(5, i),
            &|| false,
        )
        .unwrap();
        writer.write_episode(&episode.steps, &episode.summary).unwrap();
    }
    writer.finish().unwrap();
}

fn rows(path: &Path) -> Vec<Row> {
    let reader = SerializedFileReader::new(std::fs::File::open(path).unwrap()).unwrap();
    reader.get_row_iter(None).unwrap().map(Result::unwrap).collect()
}

/// The column index of `name` in a row.
fn column(row: &Row, name: &str) -> usize {
    row.get_column_iter().position(|(n, _)| n == name).unwrap_or_else(|| panic!("no column {name}"))
}

fn floats(row: &Row, name: &str) -> Vec<f32> {
    let list = row.get_list(column(row, name)).unwrap();
    (0..list.len()).map(|i| list.get_float(i).unwrap()).collect()
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn an_export_holds_every_step_of_the_recording_as_lerobot_lays_it_out() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("run.mcap");
    record(&mcap);
    let recording = recording::read_with_frames(&mcap, false, &[0, 1]).unwrap();
    let out = dir.path().join("dataset");
    let options = LeRobotOptions {
        out: out.clone(),
        overwrite: false,
        recover: false,
        cameras: CameraExport::Images,
    };
    let summary = lerobot::export(&mcap, &options).unwrap();
    let steps: Vec<_> = recording.episodes.iter().flat_map(|e| &e.steps).collect();
    assert_eq!((summary.episodes, summary.frames, summary.fps), (2, steps.len(), 10));
    assert_eq!(summary.cameras, CameraName::ALL.to_vec());

    // info.json: totals, and a feature for every column with its shape and names.
    let info = json(&out.join("meta/info.json"));
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["total_frames"], steps.len());
    assert_eq!(info["splits"]["train"], "0:2");
    assert_eq!(
        info["features"]["observation.state"]["names"],
        serde_json::json!(recording.header.state_names)
    );
    assert_eq!(info["features"]["action"]["shape"], serde_json::json!([7]));
    assert_eq!(info["features"]["observation.images.wrist"]["dtype"], "image");
    assert_eq!(
        info["features"]["observation.images.side"]["shape"],
        serde_json::json!([IMAGE_PX, IMAGE_PX, 3])
    );
    assert!(info["video_path"].is_null(), "images, not videos");

    // The data rows are the recording's steps in order.
    let data = rows(&out.join("data/chunk-000/file-000.parquet"));
    assert_eq!(data.len(), steps.len());
    let features: Vec<&String> = info["features"].as_object().unwrap().keys().collect();
    let columns: Vec<&String> = data[0].get_column_iter().map(|(n, _)| n).collect();
    assert_eq!(columns.len(), features.len(), "a column per feature: {columns:?} vs {features:?}");
    // LeRobot's gripper index: 0 close (below -0.5), 1 stay, 2 open (above +0.5); an operator
    // step that left the gripper as it was is "stay", whatever the device sent.
    let index = |command: f64| {
        if command < -0.5 {
            0.0
        } else if command > 0.5 {
            2.0
        } else {
            1.0
        }
    };
    let penalty = Config::default().sac.grasp_penalty as f32;
    for (i, (row, step)) in data.iter().zip(&steps).enumerate() {
        assert_eq!(floats(row, "observation.state"), step.state, "row {i}");
        let mut action: Vec<f32> = step.executed_action.iter().map(|&a| a as f32).collect();
        let operator_step = step.intervention || step.policy_action.is_none();
        action[6] = if operator_step && !step.gripper_toggled {
            1.0
        } else {
            index(step.executed_action[6])
        };
        assert_eq!(floats(row, "action"), action, "row {i}");
        let policy = step.policy_action.as_ref().unwrap();
        let mut proposed: Vec<f32> = policy.iter().map(|&a| a as f32).collect();
        proposed[6] = index(policy[6]);
        assert_eq!(floats(row, "complementary_info.policy_action"), proposed);
        assert_eq!(
            row.get_float(column(row, "complementary_info.discrete_penalty")).unwrap(),
            if step.gripper_toggled { penalty } else { 0.0 },
            "row {i}"
        );
        assert_eq!(
            row.get_bool(column(row, "complementary_info.is_intervention")).unwrap(),
            step.intervention
        );
        assert_eq!(
            row.get_bool(column(row, "complementary_info.takeover_start")).unwrap(),
            step.takeover_start
        );
        assert_eq!(
            row.get_bool(column(row, "next.done")).unwrap(),
            step.terminated || step.truncated
        );
        assert_eq!(row.get_float(column(row, "next.reward")).unwrap(), step.reward as f32);
        assert_eq!(row.get_long(column(row, "frame_index")).unwrap(), i64::from(step.step));
        assert_eq!(row.get_long(column(row, "episode_index")).unwrap(), step.episode as i64);
        assert_eq!(row.get_long(column(row, "index")).unwrap(), i as i64);
        assert!(
            (row.get_float(column(row, "timestamp")).unwrap() - step.step as f32 / 10.0).abs()
                < 1e-6
        );
        // The PNG decodes to the recorded frame exactly (the recording's JPEG, decoded once).
        let image = row.get_group(column(row, "observation.images.wrist")).unwrap();
        let png = image::load_from_memory(image.get_bytes(0).unwrap().data()).unwrap().into_rgb8();
        assert_eq!(
            png.as_raw(),
            &step.frames.iter().find(|(c, _)| *c == CameraName::Wrist).unwrap().1.rgb,
            "row {i}"
        );
    }
    assert!(
        steps.iter().any(|s| s.intervention),
        "the operator took over somewhere (else the flags went untested)"
    );

    // One episode row per episode, spanning its frames.
    let episodes = rows(&out.join("meta/episodes/chunk-000/file-000.parquet"));
    assert_eq!(episodes.len(), 2);
    let first = recording.episodes[0].steps.len() as i64;
    let long = |row: &Row, name: &str| row.get_long(column(row, name)).unwrap();
    assert_eq!(
        (long(&episodes[0], "dataset_from_index"), long(&episodes[0], "dataset_to_index")),
        (0, first)
    );
    assert_eq!(
        (long(&episodes[1], "dataset_from_index"), long(&episodes[1], "length")),
        (first, recording.episodes[1].steps.len() as i64)
    );
    assert_eq!(
        episodes[1].get_string(column(&episodes[1], "pact/seed")).unwrap(),
        &recording.episodes[1].summary.seed.to_string()
    );
    let tasks = episodes[0].get_list(column(&episodes[0], "tasks")).unwrap();
    assert_eq!(tasks.get_string(0).unwrap(), pact::task::TaskName::Insertion.instruction());

    // tasks.parquet is indexed by the instruction, as pandas writes it.
    let tasks = rows(&out.join("meta/tasks.parquet"));
    assert_eq!(
        tasks[0].get_string(column(&tasks[0], "__index_level_0__")).unwrap(),
        pact::task::TaskName::Insertion.instruction()
    );

    // stats.json: the mean action over every step; pixel means in [0, 1] per channel.
    let stats = json(&out.join("meta/stats.json"));
    let mean_x = steps.iter().map(|s| f64::from(s.executed_action[0] as f32)).sum::<f64>()
        / steps.len() as f64;
    assert!((stats["action"]["mean"][0].as_f64().unwrap() - mean_x).abs() < 1e-9);
    assert_eq!(stats["action"]["count"], serde_json::json!([steps.len()]));
    // meta/episodes: each episode's own statistics, as LeRobot's writer flattens them.
    for (row, episode) in episodes.iter().zip(&recording.episodes) {
        let doubles = |name: &str| -> Vec<f64> {
            let list = row.get_list(column(row, name)).unwrap();
            (0..list.len()).map(|i| list.get_double(i).unwrap()).collect()
        };
        let x: Vec<f64> =
            episode.steps.iter().map(|s| f64::from(s.executed_action[0] as f32)).collect();
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        assert!((doubles("stats/action/mean")[0] - mean).abs() < 1e-9);
        let max = x.iter().copied().fold(f64::MIN, f64::max);
        assert_eq!(doubles("stats/action/max")[0], max);
        assert_eq!(doubles("stats/action/q50").len(), 7, "one per action component");
        let count = row.get_list(column(row, "stats/action/count")).unwrap();
        assert_eq!(count.get_long(0).unwrap(), episode.steps.len() as i64);
        let red = doubles("stats/observation.images.side/mean");
        assert!(red.len() == 3 && red.iter().all(|v| *v > 0.0 && *v < 1.0), "{red:?}");
        let frames = row.get_list(column(row, "stats/observation.images.side/count")).unwrap();
        assert_eq!(frames.get_long(0).unwrap(), episode.steps.len() as i64);
    }
    let red = stats["observation.images.side"]["mean"][0][0][0].as_f64().unwrap();
    assert!(red > 0.0 && red < 1.0, "side camera red mean {red}");
    assert!(!dir.path().join(".dataset.partial").exists(), "the staging folder is renamed away");

    // A second export is refused, then replaces the first with --force.
    assert!(matches!(lerobot::export(&mcap, &options), Err(ExportError::Exists { .. })));
    let skip = LeRobotOptions { overwrite: true, cameras: CameraExport::Skip, ..options };
    assert!(lerobot::export(&mcap, &skip).unwrap().cameras.is_empty());
    assert!(
        json(&out.join("meta/info.json"))["features"].get("observation.images.wrist").is_none()
    );
}

#[test]
fn a_missing_encoder_is_named_and_leaves_no_partial_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("run.mcap");
    record(&mcap);
    let out = dir.path().join("dataset");
    // SAFETY: this test binary's other test does not read PACT_FFMPEG.
    unsafe { std::env::set_var("PACT_FFMPEG", dir.path().join("no-such-ffmpeg")) };
    let options = LeRobotOptions {
        out: out.clone(),
        overwrite: false,
        recover: false,
        cameras: CameraExport::Video(VideoCodec::Av1),
    };
    let error = lerobot::export(&mcap, &options).unwrap_err().to_string();
    assert!(
        error.contains("no-such-ffmpeg")
            && error.contains("not found")
            && error.contains("--cameras images"),
        "{error}"
    );
    assert!(!out.exists() && !dir.path().join(".dataset.partial").exists());
}

/// An export never deletes or overwrites what it did not write: an `--out` that holds the
/// recording (`.` beside it, its own folder) is refused even with `--force`, and `--force`
/// moves an earlier export aside whole instead of removing it.
#[test]
fn an_export_never_destroys_its_input_or_an_earlier_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("rec.mcap");
    record(&mcap);
    let options = |out: &Path| LeRobotOptions {
        out: out.to_path_buf(),
        overwrite: true,
        recover: false,
        cameras: CameraExport::Skip,
    };
    // A previous export into the recording's own folder makes it look replaceable.
    std::fs::create_dir_all(dir.path().join("meta")).unwrap();
    std::fs::write(dir.path().join("meta/info.json"), "{}").unwrap();
    for out in [dir.path().to_path_buf(), dir.path().join("."), dir.path().join("meta/..")] {
        let error = lerobot::export(&mcap, &options(&out)).unwrap_err().to_string();
        assert!(error.contains("would hold the recording being exported"), "{error}");
        assert!(mcap.is_file(), "the recording survives an export into {}", out.display());
    }

    let out = dir.path().join("dataset");
    let first = lerobot::export(&mcap, &options(&out)).unwrap();
    assert!(first.replaced.is_none());
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let second = lerobot::export(&mcap, &options(&out)).unwrap();
    let aside = second.replaced.unwrap();
    assert_eq!(aside, std::fs::canonicalize(dir.path()).unwrap().join("dataset-replaced"));
    assert_eq!(std::fs::read_to_string(aside.join("notes.txt")).unwrap(), "mine");
    assert!(out.join("meta/info.json").is_file() && !out.join("notes.txt").exists());
    assert!(mcap.is_file());
}

/// A training run's directory exports its episode logs as one: a resumed run's episodes in
/// order, each once, frames and all.
#[test]
fn a_run_directory_exports_its_episode_logs_as_one() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    std::fs::create_dir_all(&run).unwrap();
    // Both logs hold episodes 0 and 1: the later process logged them again.
    record(&run.join("episodes.mcap"));
    record(&run.join("episodes-1.mcap"));
    let later = pact::recording::read(&run.join("episodes-1.mcap"), false).unwrap();
    let options = LeRobotOptions {
        out: dir.path().join("dataset"),
        overwrite: false,
        recover: false,
        cameras: CameraExport::Images,
    };
    let summary = lerobot::export(&run, &options).unwrap();
    assert_eq!(summary.episodes, 2);
    assert_eq!(summary.frames, later.episodes.iter().map(|e| e.steps.len()).sum::<usize>());
    assert_eq!(summary.cameras.len(), 2);
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let error = lerobot::export(&empty, &options).unwrap_err().to_string();
    assert!(error.contains("holds no episode log"), "{error}");
}
