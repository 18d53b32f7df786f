//! `pact eval`: the trained policy alone (mean action, no operator) on held-out seeds.

use std::path::PathBuf;
use std::sync::atomic::Ordering;

use super::Output;
use super::count;
use crate::config::Config;
use crate::recording::video::GifWriter;
use crate::recording::{RecordingWriter, RunHeader};
use crate::training::checkpoint;
use crate::training::evaluation::{EvalOutputs, EvalSeeds, Watcher, evaluate};

#[derive(Debug, Clone)]
pub struct EvalSettings {
    /// The checkpoint's own config (with any --seed applied).
    pub config: Config,
    pub checkpoint: PathBuf,
    pub episodes: usize,
    pub record: Option<Output>,
    pub video: Option<VideoOutput>,
    /// Nobody (the task's rule judges), or a person in real time.
    pub watcher: Watcher,
    pub device: burn::tensor::Device,
}

/// A GIF of one camera's view.
#[derive(Debug, Clone)]
pub struct VideoOutput {
    pub output: Output,
    pub camera: crate::camera::CameraName,
}

pub fn run(settings: &EvalSettings) -> anyhow::Result<()> {
    let config = &settings.config;
    let (learner, state, spec) =
        checkpoint::load_learner(config, &settings.checkpoint, &settings.device)?;
    let policy = match learner.sac.policy_average {
        Some(_) => {
            format!(", its policy average at rate {}", config.extensions.policy_average_rate)
        }
        None => String::new(),
    };
    println!(
        "evaluating {} ({} env steps, {} learner steps{policy}) on {}",
        settings.checkpoint.display(),
        state.env_steps,
        state.learner_steps,
        count(settings.episodes, "held-out seed")
    );
    let mut writer = match &settings.record {
        Some(output) => Some(
            RecordingWriter::create(
                &output.path,
                &RunHeader::new("eval", config.to_toml(), &spec),
                output.overwrite,
            )?
            .with_frames(config.vision.frame_recording()),
        ),
        None => None,
    };
    let mut video = match &settings.video {
        Some(video) => Some((
            GifWriter::create(
                &video.output.path,
                config.control.control_hz,
                video.output.overwrite,
            )?,
            video.camera,
        )),
        None => None,
    };
    let stop = crate::util::interrupt::flag();
    let outputs = EvalOutputs {
        record: writer.as_mut(),
        video: video.as_mut().map(|(gif, camera)| (gif, *camera)),
    };
    let report = evaluate(
        config,
        &learner.deployed_snapshot(),
        settings.episodes,
        EvalSeeds::Test,
        outputs,
        settings.watcher,
        &|| stop.load(Ordering::SeqCst),
    )?;
    if let Some(writer) = writer {
        writer.finish()?;
    }
    if let Some((gif, camera)) = video {
        let frames = gif.frames();
        let path = gif.finish()?;
        println!("video: {} ({frames} frames of the {} camera)", path.display(), camera.as_str());
    }
    println!("{}", summary_line(&report));
    Ok(())
}

/// The evaluation in one line; the length on successes only where there were some.
fn summary_line(report: &crate::training::evaluation::EvalReport) -> String {
    let on_successes = match report.successes {
        0 => String::new(),
        _ => format!(" ({:.1} on successes)", report.mean_success_length),
    };
    let taken_over = match report.taken_over {
        0 => String::new(),
        n => format!(
            "; the person took over in {} (none counted a success)",
            count(n as u64, "episode")
        ),
    };
    format!(
        "success rate {:.1}% ({}/{}), mean episode length {:.1} steps{on_successes}{taken_over}",
        100.0 * report.success_rate,
        report.successes,
        report.episodes,
        report.mean_length,
    )
}

#[cfg(test)]
mod tests {
    use super::summary_line;
    use crate::training::evaluation::EvalReport;

    #[test]
    fn the_length_on_successes_is_said_only_where_there_were_some() {
        let mut report = EvalReport {
            episodes: 4,
            successes: 0,
            taken_over: 0,
            success_rate: 0.0,
            mean_length: 60.0,
            mean_success_length: 0.0,
            rule_successes: None,
            classifier: None,
        };
        assert_eq!(
            summary_line(&report),
            "success rate 0.0% (0/4), mean episode length 60.0 steps"
        );
        report.successes = 1;
        report.success_rate = 0.25;
        report.mean_success_length = 21.0;
        assert_eq!(
            summary_line(&report),
            "success rate 25.0% (1/4), mean episode length 60.0 steps (21.0 on successes)"
        );
    }
}
