//! Property tests of every decoder of outside input: arbitrary and mutated bytes give an error
//! or a valid value, never a panic. Failing cases proptest finds are kept in
//! `tests/fuzz.proptest-regressions` and replayed first on every run.

use std::sync::OnceLock;

use proptest::prelude::*;

use pact::config::Config;
use pact::robot::driver::a1x::codec;
use pact::robot::driver::transport::CanFrame;
use pact::task::TaskName;
use pact::teleop::spacemouse::{Readings, ReportLayout, apply_report};

/// A valid config's text (insertion's embedded defaults, resolved).
fn config_text() -> &'static str {
    static TEXT: OnceLock<String> = OnceLock::new();
    TEXT.get_or_init(|| Config::for_task(TaskName::Insertion).unwrap().to_toml())
}

/// A valid one-episode recording's bytes.
fn recording_bytes() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("demo.mcap");
        let config = Config::for_task(TaskName::Insertion).unwrap();
        pact::training::demos::record(&config, &path, false, 1, 5, &mut |_, _, _| {}, &|| false)
            .unwrap();
        std::fs::read(&path).unwrap()
    })
}

/// Byte edits: (position as a fraction of the length, new byte), and a truncation fraction.
fn mutate(original: &[u8], edits: &[(f64, u8)], keep: f64) -> Vec<u8> {
    let mut bytes = original.to_vec();
    for &(at, value) in edits {
        let i = ((at * bytes.len() as f64) as usize).min(bytes.len() - 1);
        bytes[i] = value;
    }
    bytes.truncate(((keep * bytes.len() as f64) as usize).max(1));
    bytes
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn any_text_is_a_config_or_an_error(text in ".{0,400}") {
        let _ = Config::from_toml_str(&text, "fuzz");
    }

    #[test]
    fn a_mutated_config_is_a_config_or_an_error(edits in prop::collection::vec((0.0..1.0f64, 0x20u8..0x7f), 1..6), keep in 0.5..=1.0f64) {
        let bytes = mutate(config_text().as_bytes(), &edits, keep);
        let _ = Config::from_toml_str(&String::from_utf8_lossy(&bytes), "fuzz");
    }

    #[test]
    fn any_spacemouse_report_is_readings_or_an_error(report in prop::collection::vec(any::<u8>(), 0..40)) {
        for layout in [ReportLayout::Wired, ReportLayout::Wireless] {
            let mut readings = Readings::default();
            let _ = apply_report(layout, &report, &mut readings);
        }
    }

    #[test]
    fn any_can_frame_decodes_or_is_an_error(id in any::<u32>(), data in prop::collection::vec(any::<u8>(), 0..72)) {
        let frame = CanFrame { id, data };
        let _ = codec::decode_feedback(&frame);
        let _ = codec::decode_status(&frame);
        let _ = codec::decode_version(&frame);
        let _ = codec::decode_joint_command(&frame);
        let _ = codec::decode_gripper_command(&frame);
    }
}

proptest! {
    // Each case writes and reads a file: fewer cases.
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn a_mutated_recording_reads_or_is_an_error(edits in prop::collection::vec((0.0..1.0f64, any::<u8>()), 0..8), keep in 0.0..=1.0f64) {
        let bytes = mutate(recording_bytes(), &edits, keep);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mutated.mcap");
        std::fs::write(&path, &bytes).unwrap();
        for recover in [false, true] {
            if let Ok(recording) = pact::recording::read(&path, recover) {
                // What is returned is whole: every episode's steps are consecutive.
                for episode in &recording.episodes {
                    for (i, step) in episode.steps.iter().enumerate() {
                        prop_assert_eq!(step.step as usize, i);
                    }
                }
            }
        }
    }

    #[test]
    fn any_checkpoint_manifest_verifies_or_is_an_error(text in ".{0,300}") {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("manifest.json"), &text).unwrap();
        std::fs::write(dir.path().join("state.json"), "{}").unwrap();
        let _ = pact::training::checkpoint::verify(dir.path());
    }
}
