//! `pact render`: the simulated wrist and side cameras over one expert episode, as PNG files,
//! and how fast they render (to check camera placement, and the renderer on a machine).

use std::path::PathBuf;

use crate::config::Config;

#[derive(Debug, Clone)]
pub struct RenderSettings {
    pub config: Config,
    /// Square frame size, pixels.
    pub size: u32,
    /// Frames of every this many env steps are written.
    pub every: usize,
    pub out: PathBuf,
}

#[cfg(not(feature = "render"))]
pub fn run(_settings: &RenderSettings) -> anyhow::Result<()> {
    anyhow::bail!(
        "this pact was built without the `render` feature (on by default): rebuild without --no-default-features"
    )
}

#[cfg(feature = "render")]
pub fn run(settings: &RenderSettings) -> anyhow::Result<()> {
    use std::time::Instant;

    use anyhow::Context;

    use crate::camera::CameraName;
    use crate::camera::sim::SimCameras;
    use crate::env::Env;
    use crate::world::sim::SimEnv;

    let config = &settings.config;
    let (mut env, expert) = SimEnv::with_expert(config)?;
    let mut cameras = SimCameras::new(env.model(), &CameraName::ALL, settings.size)?;
    std::fs::create_dir_all(&settings.out)
        .with_context(|| format!("creating {}", settings.out.display()))?;
    println!(
        "rendering {} (seed {}), {} x {} frames every {} -> {}",
        config.task,
        config.seed,
        settings.size,
        settings.size,
        if settings.every == 1 { "step".to_string() } else { format!("{} steps", settings.every) },
        settings.out.display()
    );
    let mut observation = env.reset(config.seed)?;
    let (mut rendered, mut render_s, mut written) = (0usize, 0.0f64, 0usize);
    let mut save = |env: &mut SimEnv, step: usize| -> anyhow::Result<()> {
        let started = Instant::now();
        let frames = env.render(&mut cameras)?;
        render_s += started.elapsed().as_secs_f64();
        rendered += frames.len();
        for (camera, frame) in frames {
            let path = settings.out.join(format!("{}-{step:04}.png", camera.as_str()));
            frame.save_png(&path)?;
            written += 1;
        }
        Ok(())
    };
    for step in 0.. {
        if step % settings.every == 0 {
            save(&mut env, step)?;
        }
        let outcome = env.step(&expert.action(&observation))?;
        if outcome.done() {
            // The state the episode ended in, whatever --every skipped to.
            save(&mut env, step + 1)?;
            println!(
                "episode ended at step {} ({})",
                step + 1,
                if outcome.success { "success" } else { "not a success" }
            );
            break;
        }
        observation = outcome.observation;
    }
    println!(
        "wrote {written} frames; rendering took {:.2} ms per frame ({:.0} frames/s per camera, the actor's thread, CPU EGL here)",
        1e3 * render_s / rendered.max(1) as f64,
        rendered as f64 / render_s.max(1e-9)
    );
    Ok(())
}
