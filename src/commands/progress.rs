//! `pact progress train` and `pact progress inspect`: the PACT progress model on its own.

use std::path::Path;
use std::path::PathBuf;
use std::sync::atomic::Ordering;

use anyhow::{Context, anyhow, bail};
use plotters::prelude::*;

use super::count;
use crate::config::Config;
use crate::pact::progress::{CAMERAS, ProgressModel, spearman};
use crate::pact::segments::{Segment, localise};
use crate::recording::{self, Episode, StepRecord};
use crate::rollout::derive_seed;
use crate::training::demos;
use crate::vision::ObservationMode;

#[derive(Debug, Clone)]
pub struct ProgressTrainSettings {
    pub config: Config,
    /// Demonstrations; recorded into `out/demos.mcap` when absent.
    pub demos: Option<PathBuf>,
    /// The last `holdout` demonstrations are kept out of training and evaluated on.
    pub holdout: usize,
    pub out: PathBuf,
}

#[derive(Debug, Clone)]
pub struct ProgressInspectSettings {
    pub file: PathBuf,
    /// The progress model's directory.
    pub model: PathBuf,
    pub episode: Option<u64>,
    pub out: super::Output,
    pub recover: bool,
}

/// DejaVu Sans (assets/fonts, with its licence): plot text without depending on system fonts.
const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

pub fn train(settings: &ProgressTrainSettings) -> anyhow::Result<()> {
    let config = &settings.config;
    std::fs::create_dir_all(&settings.out)
        .with_context(|| format!("cannot create {}", settings.out.display()))?;
    let episodes: Vec<Episode> = match &settings.demos {
        Some(path) => recording::read(path, false)?
            .episodes
            .into_iter()
            .filter(|e| e.summary.success)
            .collect(),
        None => {
            let path = settings.out.join("demos.mcap");
            let stop = crate::util::interrupt::flag();
            let wanted = config.demo.episodes;
            let recorded = demos::record(
                config,
                &path,
                true,
                wanted,
                config.demo.max_attempts,
                &mut |_, _, _| {},
                &|| stop.load(Ordering::SeqCst),
            )?;
            println!(
                "recorded {} -> {}",
                count(recorded.episodes.len(), "demonstration"),
                path.display()
            );
            recorded.episodes
        }
    };
    if episodes.len() <= settings.holdout {
        bail!(
            "{} successful demonstrations cannot spare {} for --holdout",
            episodes.len(),
            settings.holdout
        );
    }
    let (train, held) = episodes.split_at(episodes.len() - settings.holdout);
    fn steps(e: &[Episode]) -> Vec<&[StepRecord]> {
        e.iter().map(|e| e.steps.as_slice()).collect()
    }
    let gamma = config.sac.gamma;
    let seed = derive_seed(config.seed, 0x9A06);
    if config.vision.observations == ObservationMode::Pixels {
        return train_on_pixels(settings, train, held, seed);
    }
    let mut model = ProgressModel::train(
        &steps(train),
        &config.pact.progress,
        gamma,
        seed,
        &burn::tensor::Device::flex(),
    )?;
    model.meta.task = Some(config.task);
    model.save(&settings.out)?;
    print_model("progress model", &model, &settings.out);
    print_fit("training demos", &model, train)?;
    if !held.is_empty() {
        println!("held-out loss (Eq. 3): {:.5}", model.loss(&steps(held), gamma)?);
        print_fit("held-out demos", &model, held)?;
    }
    Ok(())
}

/// The pixel model: ResNet-18 residual features of both cameras and proprioception. The
/// encoder is the seeded torchvision-init ResNet-18 (no pretrained weights can be fetched
/// here; `PIXEL_ENCODER_SEED` makes it the same network every time).
fn train_on_pixels(
    settings: &ProgressTrainSettings,
    train: &[Episode],
    held: &[Episode],
    seed: u64,
) -> anyhow::Result<()> {
    let config = &settings.config;
    let started = std::time::Instant::now();
    let train_steps: Vec<&[StepRecord]> = train.iter().map(|e| e.steps.as_slice()).collect();
    let stop = crate::util::interrupt::flag();
    let model = ProgressModel::train_on_frames(
        &train_steps,
        &config.vision.progress_backbone(),
        &config.pact.progress,
        config.sac.gamma,
        seed,
        &burn::tensor::Device::flex(),
        &|| stop.load(Ordering::SeqCst),
    )?;
    let frames: usize = train_steps.iter().map(|e| e.len()).sum::<usize>() * CAMERAS;
    println!(
        "encoded {frames} frames (ResNet-18, seeded init) and fitted in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    let mut model = model;
    model.meta.task = Some(settings.config.task);
    model.save(&settings.out)?;
    print_model("pixel progress model", &model, &settings.out);
    print_fit("training demos", &model, train)?;
    if !held.is_empty() {
        print_fit("held-out demos", &model, held)?;
    }
    Ok(())
}

fn print_model(what: &str, model: &ProgressModel, out: &Path) {
    let r = &model.meta.report;
    println!(
        "{what}: {}, {}; loss {:.5} -> {:.5} over {} full-batch steps -> {}",
        count(r.episodes, "demonstration"),
        count(r.transitions, "step"),
        r.initial_loss,
        r.final_loss,
        r.steps,
        out.display()
    );
}

/// Spearman's rho between the model's predicted curve and t/T, per episode.
fn print_fit(what: &str, model: &ProgressModel, episodes: &[Episode]) -> anyhow::Result<()> {
    let mut rhos = Vec::new();
    for e in episodes {
        let p = model.predict(&e.steps)?;
        let t: Vec<f32> = (0..p.len()).map(|t| t as f32).collect();
        rhos.push(spearman(&p, &t));
    }
    let mean = rhos.iter().sum::<f64>() / rhos.len().max(1) as f64;
    let min = rhos.iter().copied().fold(f64::INFINITY, f64::min);
    println!(
        "{what}: Spearman rho(predicted progress, t/T) mean {mean:.3}, min {min:.3} over {}",
        count(rhos.len(), "episode")
    );
    Ok(())
}

pub fn inspect(settings: &ProgressInspectSettings) -> anyhow::Result<()> {
    let out = &settings.out;
    if out.path.exists() && !out.overwrite {
        anyhow::bail!(
            "{} already exists; pass --force to overwrite it or choose another --out",
            out.path.display()
        );
    }
    let model = ProgressModel::load(&settings.model, &burn::tensor::Device::flex())?;
    let recording = recording::read(&settings.file, settings.recover)?;
    if let Some(trained) = model.meta.task
        && recording.header.task != trained.as_str()
    {
        anyhow::bail!(
            "progress model {}: it was trained on `{trained}` demonstrations, {} holds `{}` episodes",
            settings.model.display(),
            settings.file.display(),
            recording.header.task
        );
    }
    let episode = match settings.episode {
        Some(n) => recording
            .episodes
            .iter()
            .find(|e| e.summary.episode == n)
            .ok_or_else(|| anyhow!("{} has no episode {n}", settings.file.display()))?,
        None => recording
            .episodes
            .iter()
            .find(|e| e.summary.takeovers > 0)
            .or(recording.episodes.first())
            .ok_or_else(|| anyhow!("{} holds no complete episode", settings.file.display()))?,
    };
    // The segment rules the recording's run used; a header this version cannot read (another
    // pact version) falls back to the defaults, said out loud.
    let config = crate::config::Config::from_toml_str(
        &recording.header.config_toml,
        &format!("{} (run header)", settings.file.display()),
    )
    .unwrap_or_else(|e| {
        eprintln!("warning: {e}; localising segments with the default [pact.segments]");
        crate::config::Config::default()
    });
    // A pixel model reads the episode's frames, decoded from the recording's camera channels
    // (JPEG, so close to, not equal to, what the run saw).
    let with_frames;
    let episode = match model.image_encoder {
        Some(_) => {
            let id = episode.summary.episode;
            with_frames = recording::read_with_frames(&settings.file, settings.recover, &[id])?;
            with_frames
                .episodes
                .iter()
                .find(|e| e.summary.episode == id)
                .expect("the same file holds the same episodes")
        }
        None => episode,
    };
    let progress = model.predict(&episode.steps)?;
    let intervening: Vec<bool> = episode.steps.iter().map(|s| s.intervention).collect();
    let segments = localise(&progress, &intervening, &config.pact.segments);
    plot(&out.path, episode, &progress, &intervening, &segments)?;
    println!(
        "episode {} ({}, {}, {}): {} {}{} -> {}",
        episode.summary.episode,
        count(episode.steps.len() as u64, "step"),
        if episode.summary.success { "success" } else { "failure" },
        count(episode.summary.takeovers, "takeover"),
        segments.len(),
        if segments.len() == 1 { "segment" } else { "segments" },
        segments
            .iter()
            .map(|s| format!(" [{}, {}] before {}", s.start, s.end, s.intervention_step))
            .collect::<String>(),
        out.path.display()
    );
    Ok(())
}

/// Contiguous runs [start, end) of true flags.
fn runs(flags: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut t = 0;
    while t < flags.len() {
        if flags[t] {
            let start = t;
            while t < flags.len() && flags[t] {
                t += 1;
            }
            out.push((start, t));
        } else {
            t += 1;
        }
    }
    out
}

fn plot(
    path: &Path,
    episode: &Episode,
    progress: &[f32],
    intervening: &[bool],
    segments: &[Segment],
) -> anyhow::Result<()> {
    let draw_error = |e: &dyn std::fmt::Display| anyhow!("cannot draw {}: {e}", path.display());
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| anyhow!("the embedded font is invalid"))?;
    let root = BitMapBackend::new(path, (1100, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_error(&e))?;
    let t_max = progress.len().max(2) as f64 - 0.5;
    let title = format!(
        "episode {}: predicted progress ({}, {}, {})",
        episode.summary.episode,
        count(progress.len(), "step"),
        if episode.summary.success { "success" } else { "failure" },
        count(episode.summary.takeovers, "takeover")
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(42)
        .y_label_area_size(56)
        .build_cartesian_2d(-0.5f64..t_max, 0f64..1.05f64)
        .map_err(|e| draw_error(&e))?;
    chart
        .configure_mesh()
        .x_desc("step t")
        .y_desc("f_psi(o_t)")
        .x_label_formatter(&|t| format!("{t:.0}"))
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| draw_error(&e))?;
    let operator = RGBColor(70, 130, 180);
    let segment = RGBColor(230, 120, 20);
    let span = |(a, b): (f64, f64), color: RGBColor| {
        Rectangle::new([(a - 0.5, 0.0), (b - 0.5, 1.05)], color.mix(0.22).filled())
    };
    chart
        .draw_series(
            runs(intervening).into_iter().map(|(a, b)| span((a as f64, b as f64), operator)),
        )
        .map_err(|e| draw_error(&e))?
        .label("operator in control")
        .legend(move |(x, y)| {
            Rectangle::new([(x, y - 6), (x + 16, y + 6)], operator.mix(0.4).filled())
        });
    chart
        .draw_series(segments.iter().map(|s| span((s.start as f64, s.end as f64 + 1.0), segment)))
        .map_err(|e| draw_error(&e))?
        .label("detected segment [t_a, t_r]")
        .legend(move |(x, y)| {
            Rectangle::new([(x, y - 6), (x + 16, y + 6)], segment.mix(0.5).filled())
        });
    chart
        .draw_series(segments.iter().map(|s| {
            let t = s.intervention_step as f64 - 0.5;
            PathElement::new(vec![(t, 0.0), (t, 1.05)], RED.stroke_width(2))
        }))
        .map_err(|e| draw_error(&e))?
        .label("intervention point t_h")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], RED.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(
            progress.iter().enumerate().map(|(t, p)| (t as f64, *p as f64)),
            BLACK.stroke_width(2),
        ))
        .map_err(|e| draw_error(&e))?
        .label("predicted progress")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(2)));
    chart
        .draw_series(
            progress
                .iter()
                .enumerate()
                .map(|(t, p)| Circle::new((t as f64, *p as f64), 3, BLACK.filled())),
        )
        .map_err(|e| draw_error(&e))?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| draw_error(&e))?;
    root.present().map_err(|e| draw_error(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::runs;

    #[test]
    fn runs_of_flags() {
        assert_eq!(
            runs(&[true, true, false, true, false, false, true]),
            vec![(0, 2), (3, 4), (6, 7)]
        );
        assert!(runs(&[false, false]).is_empty());
    }
}
