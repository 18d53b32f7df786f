//! The simulated cameras: MuJoCo's offscreen renderer on this machine (software EGL), the
//! wrist and side views of a task's scene.
#![cfg(feature = "render")]

use pact::camera::sim::SimCameras;
use pact::camera::{CameraError, CameraName, Frame};
use pact::config::Config;
use pact::env::{Action, Env};
use pact::world::sim::SimEnv;

/// Distinct colours in a frame (a blank or failed render has one or two).
fn colours(frame: &Frame) -> usize {
    let mut seen: Vec<[u8; 3]> = frame.rgb.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
    seen.sort();
    seen.dedup();
    seen.len()
}

fn mean_abs_difference(a: &Frame, b: &Frame) -> f64 {
    a.rgb.iter().zip(&b.rgb).map(|(x, y)| (*x as f64 - *y as f64).abs()).sum::<f64>()
        / a.rgb.len() as f64
}

#[test]
fn both_cameras_render_the_scene_and_see_the_arm_move() {
    let config = Config::default();
    let (mut env, _) = SimEnv::with_expert(&config).unwrap();
    env.reset(3).unwrap();
    let mut cameras = SimCameras::new(env.model(), &CameraName::ALL, 128).unwrap();
    let before = env.render(&mut cameras).unwrap();
    assert_eq!(before.iter().map(|(c, _)| *c).collect::<Vec<_>>(), CameraName::ALL);
    for (camera, frame) in &before {
        assert_eq!((frame.width, frame.height, frame.rgb.len()), (128, 128, 128 * 128 * 3));
        assert!(colours(frame) > 20, "{camera:?}: a flat image ({} colours)", colours(frame));
    }
    assert!(
        mean_abs_difference(&before[0].1, &before[1].1) > 5.0,
        "wrist and side show the same picture"
    );
    // The same state renders the same frames.
    let again = env.render(&mut cameras).unwrap();
    assert_eq!(again, before);
    // Move the arm: both views change (the side camera sees the arm, the wrist camera moves
    // with it).
    for _ in 0..10 {
        env.step(&Action([1.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0])).unwrap();
    }
    let after = env.render(&mut cameras).unwrap();
    for ((camera, a), (_, b)) in before.iter().zip(&after) {
        assert!(mean_abs_difference(a, b) > 0.5, "{camera:?} did not change as the arm moved");
    }
    // A frame saves as a PNG that reads back identically.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("side.png");
    after[1].1.save_png(&path).unwrap();
    let read = image::open(&path).unwrap().to_rgb8();
    assert_eq!(read.into_raw(), after[1].1.rgb);
}

#[test]
fn a_size_beyond_the_offscreen_buffer_is_refused_by_name() {
    let (env, _) = SimEnv::with_expert(&Config::default()).unwrap();
    let err = SimCameras::new(env.model(), &CameraName::ALL, 4096).err().unwrap();
    assert!(matches!(err, CameraError::TooLarge { size: 4096, .. }), "{err}");
    assert!(err.to_string().contains("offwidth"), "{err}");
}
