//! MCAP recordings: round trip, crash safety, and clear errors for damaged files.

use std::path::Path;

use pact::config::Config;
use pact::env::Env;
use pact::recording::{self, Episode, RecordingError, RecordingWriter, RunHeader};
use pact::rollout::policy::RandomPolicy;
use pact::rollout::{derive_seed, run_episode};
use pact::teleop::scripted::{Mode, ScriptedOperator};
use pact::world::sim::SimEnv;

/// The episodes as the reader returns them: body poses go to the 3D channels, not back into
/// step records.
fn as_read(episodes: &[Episode]) -> Vec<Episode> {
    let mut episodes = episodes.to_vec();
    for step in episodes.iter_mut().flat_map(|e| e.steps.iter_mut()) {
        step.body_poses_in_world = None;
    }
    episodes
}

fn episodes(count: u64) -> (RunHeader, Vec<Episode>) {
    let config = Config::default();
    let (mut env, expert) = SimEnv::with_expert(&config).unwrap();
    let mut operator = ScriptedOperator::new(
        config.operator.clone(),
        config.control.control_hz,
        Mode::Supervise,
        expert,
    );
    let mut policy = RandomPolicy::new();
    let mut out = Vec::new();
    for i in 0..count {
        let ep = run_episode(
            &mut env,
            Some(&mut policy),
            Some(&mut operator),
            i,
            derive_seed(1, i),
            &|| false,
        )
        .unwrap();
        out.push(ep);
    }
    let spec = env.spec();
    let header = RunHeader {
        pact_version: "test".into(),
        command: "test".into(),
        task: spec.task.to_string(),
        control_hz: spec.control_hz,
        state_names: spec.state_names.clone(),
        action_dim: spec.action_dim,
        config_toml: config.to_toml(),
    };
    (header, out)
}

fn write(path: &Path, header: &RunHeader, episodes: &[Episode]) -> RecordingWriter {
    let mut writer = RecordingWriter::create(path, header, false).unwrap();
    // With the 3D scene, so crash recovery is tested on files with attachments and the
    // Foxglove channels too.
    writer.set_scene(SimEnv::new(&Config::default()).unwrap().body_shapes()).unwrap();
    for episode in episodes {
        writer.write_episode(&episode.steps, &episode.summary).unwrap();
    }
    writer
}

/// The bytes of a finished recording of `count` episodes written to `path`.
fn finished_bytes(path: &Path, count: u64) -> Vec<u8> {
    let (header, episodes) = episodes(count);
    write(path, &header, &episodes).finish().unwrap();
    std::fs::read(path).unwrap()
}

#[test]
fn a_recording_round_trips_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let (header, episodes) = episodes(3);
    write(&path, &header, &episodes).finish().unwrap();
    let read = recording::read(&path, false).unwrap();
    assert_eq!(read.header, header);
    assert_eq!(read.episodes, as_read(&episodes));
    assert!(read.truncation.is_none());
    // Supervised random-policy episodes carry both actions and the intervention flags.
    assert!(
        read.episodes
            .iter()
            .flat_map(|e| &e.steps)
            .any(|s| s.intervention && s.policy_action.is_some())
    );
}

#[test]
fn a_crash_mid_recording_loses_at_most_the_episode_in_progress() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crashed.mcap");
    let (header, episodes) = episodes(3);
    let writer = write(&path, &header, &episodes);
    // What a crash right now would leave on disk: the writer never finishes.
    let crashed = dir.path().join("copy.mcap");
    std::fs::copy(&path, &crashed).unwrap();
    drop(writer);

    let err = recording::read(&crashed, false).unwrap_err();
    assert!(matches!(err, RecordingError::Truncated { complete_episodes: 3, .. }), "{err}");
    let message = err.to_string();
    assert!(message.contains("copy.mcap") && message.contains("--recover"), "{message}");

    let recovered = recording::read(&crashed, true).unwrap();
    assert_eq!(recovered.episodes, as_read(&episodes));
    assert!(recovered.truncation.is_some());
}

#[test]
fn a_file_cut_anywhere_recovers_a_prefix_of_whole_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    let (header, episodes) = episodes(3);
    write(&path, &header, &episodes).finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let cut_path = dir.path().join("cut.mcap");
    let mut recovered_counts = Vec::new();
    for fraction in [0.35, 0.5, 0.7, 0.9, 0.99] {
        let cut = (bytes.len() as f64 * fraction) as usize;
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        match recording::read(&cut_path, true) {
            Ok(recording) => {
                let n = recording.episodes.len();
                assert_eq!(recording.episodes[..], as_read(&episodes)[..n], "cut at {fraction}");
                recovered_counts.push(n);
            }
            Err(RecordingError::Corrupt { .. }) => {
                panic!("a cut file must be recoverable, not corrupt (cut at {fraction})")
            }
            Err(e) => panic!("cut at {fraction}: {e}"),
        }
    }
    assert!(recovered_counts.windows(2).all(|w| w[0] <= w[1]), "{recovered_counts:?}");
    assert!(
        recovered_counts[0] < 3,
        "a cut in the data loses the episode it falls in: {recovered_counts:?}"
    );
    assert_eq!(*recovered_counts.last().unwrap(), 3, "a cut in the summary loses no episode");
}

#[test]
fn a_corrupt_file_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("damaged.mcap");
    let mut bytes = finished_bytes(&path, 2);
    let middle = bytes.len() / 2;
    for b in &mut bytes[middle..middle + 16] {
        *b ^= 0x5a;
    }
    std::fs::write(&path, &bytes).unwrap();
    for recover in [false, true] {
        let err = recording::read(&path, recover).unwrap_err();
        assert!(matches!(err, RecordingError::Corrupt { .. }), "{err}");
        assert!(err.to_string().contains("damaged.mcap"), "{err}");
    }
}

/// Found by tests/fuzz.rs: a damaged uncompressed-size field in a chunk header made the mcap
/// crate reserve exabytes and abort the process.
#[test]
fn a_chunk_claiming_an_absurd_uncompressed_size_is_an_error_not_an_abort() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.mcap");
    let mut bytes = finished_bytes(&path, 2);
    // The first chunk record (opcode 0x06) after the magic and the header record.
    let mut pos = 8;
    while bytes[pos] != 0x06 {
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        pos += 9 + len;
    }
    // Its uncompressed size: content offset 16 (after the start and end times).
    bytes[pos + 9 + 16..pos + 9 + 24].copy_from_slice(&0x2c79_f3a8_0000_0000u64.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    for recover in [false, true] {
        let err = recording::read(&path, recover).unwrap_err().to_string();
        assert!(err.contains("huge.mcap") && err.contains("uncompressed"), "{err}");
    }
}

#[test]
fn a_file_that_is_not_mcap_is_named_as_such() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.mcap");
    std::fs::write(&path, b"these are not the bytes you are looking for").unwrap();
    let err = recording::read(&path, true).unwrap_err();
    assert!(matches!(err, RecordingError::NotMcap { .. }), "{err}");
    assert!(err.to_string().contains("notes.mcap"));
    std::fs::write(&path, b"").unwrap();
    assert!(matches!(recording::read(&path, true), Err(RecordingError::NotMcap { .. })));
    let missing = recording::read(&dir.path().join("missing.mcap"), false).unwrap_err();
    assert!(
        matches!(missing, RecordingError::Io { .. })
            && missing.to_string().contains("missing.mcap")
    );
}

#[test]
fn an_existing_file_is_not_overwritten_without_asking() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("keep.mcap");
    std::fs::write(&path, b"precious").unwrap();
    let (header, _) = episodes(0);
    let err = RecordingWriter::create(&path, &header, false).err().unwrap();
    assert!(matches!(err, RecordingError::Exists { .. }), "{err}");
    assert_eq!(std::fs::read(&path).unwrap(), b"precious");
    RecordingWriter::create(&path, &header, true).unwrap().finish().unwrap();
    assert!(recording::read(&path, false).unwrap().episodes.is_empty());
}

/// A full disk says so, with the file: not the mcap crate's "I/O error from writing, or
/// reading a compression stream".
#[cfg(target_os = "linux")]
#[test]
fn a_full_disk_is_named_with_the_file() {
    let full = Path::new("/dev/full");
    if !full.exists() {
        return;
    }
    let (header, episodes) = episodes(1);
    let error = RecordingWriter::create(full, &header, true)
        .and_then(|mut writer| {
            writer.write_episode(&episodes[0].steps, &episodes[0].summary)?;
            writer.finish()
        })
        .unwrap_err()
        .to_string();
    assert!(error.contains("/dev/full") && error.contains("No space left on device"), "{error}");
}

/// A resumed run's episode logs read as one: in order, each episode once, the later record of
/// one logged again after a resume winning.
#[test]
fn a_resumed_runs_episode_logs_read_back_in_order_each_episode_once() {
    let dir = tempfile::tempdir().unwrap();
    let (header, recorded) = episodes(4);
    let write = |name: &str, episodes: &[Episode]| {
        let mut writer = RecordingWriter::create(&dir.path().join(name), &header, false).unwrap();
        for episode in episodes {
            writer.write_episode(&episode.steps, &episode.summary).unwrap();
        }
        writer.finish().unwrap();
    };
    // The first process logged 0, 1, 2 and checkpointed after 1; the resumed one logged 2
    // again (its record differs: another return) and then 3.
    write("episodes.mcap", &recorded[..3]);
    let mut again = recorded[2].clone();
    again.summary.episode_return += 0.5;
    again.steps.last_mut().unwrap().reward += 0.5;
    write("episodes-1.mcap", &[again.clone(), recorded[3].clone()]);
    let read = pact::report::runs::training_episodes(dir.path()).unwrap();
    let indices: Vec<u64> = read.iter().map(|e| e.summary.episode).collect();
    assert_eq!(indices, [0, 1, 2, 3]);
    assert_eq!(read[2].summary.episode_return, again.summary.episode_return);
    // A run without any log says which file it lacks.
    let empty = tempfile::tempdir().unwrap();
    let err = pact::report::runs::training_episodes(empty.path()).unwrap_err().to_string();
    assert!(err.contains("episodes.mcap"), "{err}");
}
