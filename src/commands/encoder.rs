//! `pact encoder pretrain`: the pixel encoder's keypoint heads, pretrained once on simulated
//! frames of every task and cached (what `pact train --obs pixels` does by itself when the cache
//! has none), with pictures of where the keypoints land.

use std::path::Path;
use std::path::PathBuf;
use std::sync::atomic::Ordering;

use anyhow::Context;

use crate::config::Config;
use crate::vision::pretrain::{self, PretrainKey};

#[derive(Debug, Clone)]
pub struct EncoderPretrainSettings {
    pub config: Config,
    /// The entry to write; unset, the cache's entry for the config's key.
    pub out: Option<PathBuf>,
    /// Train again even if the entry exists.
    pub force: bool,
    pub device: burn::tensor::Device,
}

#[cfg(not(feature = "render"))]
pub fn pretrain(_settings: &EncoderPretrainSettings) -> anyhow::Result<()> {
    anyhow::bail!(
        "this pact was built without the `render` feature (on by default): pretraining films the simulated cameras"
    )
}

#[cfg(feature = "render")]
pub fn pretrain(settings: &EncoderPretrainSettings) -> anyhow::Result<()> {
    let vision = &settings.config.vision;
    let dir = match &settings.out {
        Some(dir) => dir.clone(),
        None => {
            let root = pretrain::cache_root(vision)
                .context("finding where to write the encoder (--out DIR names a place)")?;
            pretrain::entry_dir(&root, vision)
        }
    };
    let cached = dir.join(pretrain::META_FILE).is_file() && !settings.force;
    let pretrained = match cached {
        true => {
            let pretrained = pretrain::load(&dir)?;
            anyhow::ensure!(
                pretrained.meta.key == PretrainKey::of(vision),
                "{} holds an encoder pretrained from other settings; give --force to replace it",
                dir.display()
            );
            println!("already pretrained (--force to train again): {}", dir.display());
            pretrained
        }
        false => {
            // Minutes of work follow: an --out that cannot be written is said now.
            writable(&dir)?;
            let stop = crate::util::interrupt::flag();
            println!(
                "pretraining the keypoint encoder on simulated frames of {} -> {}",
                task_list(vision),
                dir.display()
            );
            let should_stop = || stop.load(Ordering::SeqCst);
            let mut film = |task, vision: &_, seed| {
                crate::training::demos::film(task, vision, seed, &should_stop)
            };
            let (meta, nets) = pretrain::pretrain(
                vision,
                &settings.device,
                &mut film,
                &mut |line| println!("{line}"),
                &should_stop,
            )?;
            pretrain::save(&dir, &meta, &nets)?;
            println!("pretrained in {:.1} s -> {}", meta.seconds, dir.display());
            pretrain::load(&dir)?
        }
    };
    for (camera, report) in pretrained.meta.key.cameras.iter().zip(&pretrained.meta.reports) {
        println!(
            "  {}: {} frames, reconstruction error {:.5} (the mean image's {:.5}, {:.0}% of it)",
            camera.as_str(),
            report.frames,
            report.final_loss,
            report.mean_image_loss,
            100.0 * report.final_loss / report.mean_image_loss.max(1e-12)
        );
    }
    let written = overlays::write(settings, &pretrained, &dir)?;
    println!(
        "keypoints drawn on an expert episode of {}: {}",
        settings.config.task,
        written.display()
    );
    Ok(())
}

#[cfg(feature = "render")]
fn task_list(vision: &crate::vision::VisionConfig) -> String {
    vision.pretrain.tasks.iter().map(|t| t.as_str()).collect::<Vec<_>>().join(", ")
}

#[cfg(feature = "render")]
mod overlays {
    use super::*;
    use crate::env::Env;
    use crate::vision::observation::PixelEncoder;
    use crate::vision::pretrain::Pretrained;
    use crate::world::sim::SimEnv;

    /// Frames of the picture (one row per camera, every few steps of one expert episode).
    const COLUMNS: usize = 4;

    /// Draws each camera's keypoints on frames of one expert episode of the configured task:
    /// `<dir>/keypoints-<task>.png`.
    pub fn write(
        settings: &EncoderPretrainSettings,
        pretrained: &Pretrained,
        dir: &Path,
    ) -> anyhow::Result<std::path::PathBuf> {
        let config = &settings.config;
        let encoder = PixelEncoder::from_pretrained(pretrained)?;
        let cameras = encoder.spec.cameras.clone();
        let size = encoder.spec.image_size_px;
        let (mut env, expert) = SimEnv::with_expert(config)?;
        env.attach_cameras(&cameras, size)?;
        let mut observation = env.reset(config.seed)?;
        let mut frames = vec![observation.frames.clone()];
        loop {
            let outcome = env.step(&expert.action(&observation))?;
            frames.push(outcome.observation.frames.clone());
            if outcome.done() {
                break;
            }
            observation = outcome.observation;
        }
        let picked: Vec<_> = (0..COLUMNS)
            .map(|i| frames[i * (frames.len() - 1) / (COLUMNS - 1).max(1)].clone())
            .collect();
        let scale = 2u32;
        let cell = size * scale;
        let mut canvas = image::RgbImage::new(cell * COLUMNS as u32, cell * cameras.len() as u32);
        for (column, step_frames) in picked.iter().enumerate() {
            let features = encoder.encode(step_frames)?;
            let per_camera = features.len() / cameras.len();
            for (row, camera) in cameras.iter().enumerate() {
                let (_, frame) =
                    step_frames.iter().find(|(c, _)| c == camera).context("a frame per camera")?;
                let image = image::RgbImage::from_raw(frame.width, frame.height, frame.rgb.clone())
                    .context("an RGB frame")?;
                let image = image::imageops::resize(
                    &image,
                    cell,
                    cell,
                    image::imageops::FilterType::Nearest,
                );
                image::imageops::replace(
                    &mut canvas,
                    &image,
                    i64::from(column as u32 * cell),
                    i64::from(row as u32 * cell),
                );
                let keypoints = &features[row * per_camera..(row + 1) * per_camera];
                for (k, xy) in keypoints.chunks_exact(2).enumerate() {
                    let px = |v: f32| ((v + 1.0) / 2.0 * cell as f32) as i64;
                    cross(
                        &mut canvas,
                        column as i64 * i64::from(cell) + px(xy[0]),
                        row as i64 * i64::from(cell) + px(xy[1]),
                        colour(k),
                    );
                }
            }
        }
        let path = dir.join(format!("keypoints-{}.png", config.task));
        canvas.save(&path).with_context(|| format!("cannot write {}", path.display()))?;
        Ok(path)
    }

    /// A distinct colour per keypoint (hues around the wheel).
    fn colour(k: usize) -> image::Rgb<u8> {
        let hue = (k as f32 * 0.618_034).fract() * 6.0;
        let x = 1.0 - (hue % 2.0 - 1.0).abs();
        let (r, g, b) = match hue as u32 {
            0 => (1.0, x, 0.0),
            1 => (x, 1.0, 0.0),
            2 => (0.0, 1.0, x),
            3 => (0.0, x, 1.0),
            4 => (x, 0.0, 1.0),
            _ => (1.0, 0.0, x),
        };
        image::Rgb([(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8])
    }

    fn cross(canvas: &mut image::RgbImage, x: i64, y: i64, colour: image::Rgb<u8>) {
        for d in -3i64..=3 {
            for (px, py) in [(x + d, y), (x, y + d)] {
                if px >= 0
                    && py >= 0
                    && (px as u32) < canvas.width()
                    && (py as u32) < canvas.height()
                {
                    canvas.put_pixel(px as u32, py as u32, colour);
                }
            }
        }
    }
}

/// Whether `dir` can be created and written: a file made and removed again in the nearest
/// folder of it that exists.
#[cfg(feature = "render")]
fn writable(dir: &Path) -> anyhow::Result<()> {
    let existing = dir.ancestors().find(|a| a.is_dir()).unwrap_or(Path::new("."));
    let probe = existing.join(format!(".pact-write-check-{}", std::process::id()));
    std::fs::write(&probe, b"").and_then(|()| std::fs::remove_file(&probe)).with_context(|| {
        format!("cannot write {} (checked in {})", dir.display(), existing.display())
    })
}
