//! The pixel pipeline's speed: frames rendered per second per camera, and the frozen encoders'
//! images/s, burn against PyTorch eager CPU on the identical network and input, in one run;
//! then what the learner's heads would cost over the frozen map (HIL-SERL's head on all 512
//! channels against the same on channels projected to 64), and how much of the maps' variance
//! the projection keeps on held-out expert frames. The learner: the pixel learner's updates/s
//! (the state learner over the cached image features, at the sizes each feature kind makes)
//! against PyTorch eager CPU on the identical update (`benches/common/sac_torch.rs`), in
//! interleaved rounds, with the ratio.
//!
//! Encoders: ResNet-10 (HIL-SERL's policy backbone) and ResNet-18 (the progress model's), to the
//! feature map, BatchNorm folded (burn) / eval mode under `inference_mode` (PyTorch), at batch 1
//! (the actor's step) and batch 64 (encoding a demo or a replay chunk), 128 x 128 RGB, on one
//! thread (the learner's setting: the second core runs the actor) and PyTorch's default
//! threads. PyTorch runs `benches/vision_torch.py` with `python3` (or `$PACT_TORCH_PYTHON`,
//! needing torch and torchvision); when it cannot, the baseline is reported as missing.

use std::time::Instant;

use burn::tensor::{Device, Distribution, Tensor};
use pact::vision::inference::CpuResNet;
use pact::vision::resnet::{FrozenResNet, ResNetConfig};

#[path = "../tests/common/synthetic.rs"]
mod synthetic;

#[path = "common/sac_torch.rs"]
mod sac_torch;
use sac_torch::{TORCH, TorchFormulation, run_torch_script, strongest, torch_updates_per_s};

/// HIL-SERL's pooling head, measured here against the learner's dense first layer (ARCHITECTURE.md,
/// "Pixel mode sees no task state"); its tests run as `tests/vision_pooling.rs`.
#[path = "vision/pooling.rs"]
#[allow(
    dead_code,
    unused_imports,
    reason = "the bench measures the camera head only; the tests run as tests/vision_pooling.rs"
)]
mod pooling;

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const IMAGE_SIZE_PX: usize = 128;
const ROUNDS: usize = 3;
const SECONDS_PER_MEASUREMENT: f64 = 2.0;

fn burn_images_per_s(net: &FrozenResNet, batch: usize, device: &Device) -> f64 {
    let x = Tensor::<4>::random(
        [batch, 3, IMAGE_SIZE_PX, IMAGE_SIZE_PX],
        Distribution::Normal(0.0, 1.0),
        device,
    );
    for _ in 0..2 {
        let _ = net.forward(x.clone()).into_data();
    }
    let (mut images, start) = (0, Instant::now());
    while start.elapsed().as_secs_f64() < SECONDS_PER_MEASUREMENT {
        let _ = net.forward(x.clone()).into_data();
        images += batch;
    }
    images as f64 / start.elapsed().as_secs_f64()
}

/// The channels-last network, normalisation included: batch 1 is the actor's path (a frame
/// per step), a larger batch one batched pass as the progress model and the demonstrations'
/// encoding run it.
fn cpu_images_per_s(net: &CpuResNet, batch: usize) -> f64 {
    let frames: Vec<Vec<u8>> = (0..batch)
        .map(|b| {
            (0..3 * IMAGE_SIZE_PX * IMAGE_SIZE_PX).map(|i| ((i * 31 + b * 7) % 256) as u8).collect()
        })
        .collect();
    let refs: Vec<&[u8]> = frames.iter().map(Vec::as_slice).collect();
    let run = || net.forward_frames(&refs, IMAGE_SIZE_PX).0.iter().map(|m| m[0]).sum::<f32>();
    std::hint::black_box(run());
    let (mut images, start) = (0, Instant::now());
    while start.elapsed().as_secs_f64() < SECONDS_PER_MEASUREMENT {
        std::hint::black_box(run());
        images += batch;
    }
    images as f64 / start.elapsed().as_secs_f64()
}

fn torch_images_per_s(blocks: usize, batch: usize, threads: usize) -> Result<f64, String> {
    let args = [
        ("--blocks", blocks.to_string()),
        ("--batch", batch.to_string()),
        ("--size", IMAGE_SIZE_PX.to_string()),
        ("--threads", threads.to_string()),
        ("--seconds", SECONDS_PER_MEASUREMENT.to_string()),
    ]
    .into_iter()
    .flat_map(|(flag, value)| [flag.to_string(), value])
    .collect::<Vec<_>>();
    run_torch_script("vision_torch.py", &args, "images_per_s")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[cfg(feature = "render")]
fn render_frames_per_s() -> Result<f64, String> {
    use pact::camera::CameraName;
    use pact::camera::sim::SimCameras;
    use pact::config::Config;
    use pact::env::Env;
    use pact::task::TaskName;
    use pact::world::sim::SimEnv;

    let config = Config::for_task(TaskName::PickPlace).map_err(|e| e.to_string())?;
    let (mut env, expert) = SimEnv::with_expert(&config).map_err(|e| e.to_string())?;
    let mut cameras = SimCameras::new(env.model(), &CameraName::ALL, IMAGE_SIZE_PX as u32)
        .map_err(|e| e.to_string())?;
    let mut observation = env.reset(0).map_err(|e| e.to_string())?;
    let (mut frames, mut render_s) = (0usize, 0.0);
    for _ in 0..100 {
        let start = Instant::now();
        frames += env.render(&mut cameras).map_err(|e| e.to_string())?.len();
        render_s += start.elapsed().as_secs_f64();
        let outcome = env.step(&expert.action(&observation)).map_err(|e| e.to_string())?;
        observation = if outcome.done() {
            env.reset(frames as u64).map_err(|e| e.to_string())?
        } else {
            outcome.observation
        };
    }
    Ok(frames as f64 / render_s)
}

#[cfg(not(feature = "render"))]
fn render_frames_per_s() -> Result<f64, String> {
    Err("built without the `render` feature".into())
}

/// One camera head's forward + backward at batch 256 (what a learner update pays per camera
/// and network), ms.
fn head_ms(channels: usize) -> f64 {
    use crate::pooling::CameraHeadConfig;
    use rand::SeedableRng;
    let device = Device::flex().autodiff();
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let head = CameraHeadConfig {
        channels,
        feature_map_size: 4,
        spatial_features: 8,
        bottleneck_dim: 256,
        dropout: 0.0,
    }
    .init(&mut rng, &device);
    let x = Tensor::<4>::random([256, channels, 4, 4], Distribution::Normal(0.0, 1.0), &device);
    let time = |f: &dyn Fn()| {
        f();
        let (mut n, start) = (0, Instant::now());
        while start.elapsed().as_secs_f64() < SECONDS_PER_MEASUREMENT {
            f();
            n += 1;
        }
        1e3 * start.elapsed().as_secs_f64() / n as f64
    };
    time(&|| drop(head.forward(x.clone()).sum().backward()))
}

/// Held-out share of variance that `components` principal channels keep, per camera, on the
/// frozen ResNet-10 maps of expert episodes (10 fitted, 2 held out, every third step).
#[cfg(feature = "render")]
fn projection_kept(
    net: &CpuResNet,
    task: pact::task::TaskName,
    components: usize,
) -> Result<Vec<(&'static str, f64)>, String> {
    use pact::camera::CameraName;
    use pact::config::Config;
    use pact::env::Env;
    use pact::vision::projection::ChannelProjection;
    use pact::world::sim::SimEnv;

    let config = Config::for_task(task).map_err(|e| e.to_string())?;
    let (mut env, expert) = SimEnv::with_expert(&config).map_err(|e| e.to_string())?;
    env.attach_cameras(&CameraName::ALL, IMAGE_SIZE_PX as u32).map_err(|e| e.to_string())?;
    let channels = net.output_channels();
    let (mut fit, mut held) = (vec![Vec::new(); 2], vec![Vec::new(); 2]);
    for episode in 0..12u64 {
        let mut observation = env.reset(episode).map_err(|e| e.to_string())?;
        for t in 0..config_horizon(&env) {
            if t % 3 == 0 {
                for (camera, (_, frame)) in observation.frames.iter().enumerate() {
                    let (map, [c, h, w]) = net.forward_frame(&frame.rgb, IMAGE_SIZE_PX);
                    let rows = if episode < 10 { &mut fit[camera] } else { &mut held[camera] };
                    for p in 0..h * w {
                        rows.extend((0..c).map(|ch| map[ch * h * w + p]));
                    }
                }
            }
            let outcome = env.step(&expert.action(&observation)).map_err(|e| e.to_string())?;
            if outcome.done() {
                break;
            }
            observation = outcome.observation;
        }
    }
    let mut kept = Vec::new();
    for (camera, name) in ["wrist", "side"].into_iter().enumerate() {
        let p = ChannelProjection::fit(&fit[camera], channels, components)
            .map_err(|e| e.to_string())?;
        let (mut total, mut residual) = (0.0f64, 0.0f64);
        for x in held[camera].chunks_exact(channels) {
            let y = p.apply_chw(x, 1);
            for (c, (value, mean)) in x.iter().zip(&p.mean).enumerate() {
                let recon =
                    mean + (0..components).map(|k| p.basis[c * components + k] * y[k]).sum::<f32>();
                total += f64::from(value - mean).powi(2);
                residual += f64::from(value - recon).powi(2);
            }
        }
        kept.push((name, 1.0 - residual / total));
    }
    Ok(kept)
}

#[cfg(feature = "render")]
fn config_horizon(env: &pact::world::sim::SimEnv) -> usize {
    use pact::env::Env;
    env.spec().horizon_steps
}

/// Updates per round of the learner measurements, burn's and PyTorch's alike.
const UPDATES_PER_ROUND: usize = 60;

/// A learner on synthetic states of `state_dim` values (the pixel learner is the state learner
/// over the cached image features: its networks, batch and critic-to-actor ratio are the
/// config's), warmed up; with its replay's bytes per transition in memory and in a checkpoint.
fn learner(state_dim: usize) -> (pact::training::learner::Learner, f64, f64) {
    use pact::config::Config;
    use pact::training::learner::Learner;
    let config = Config::default();
    let shape =
        synthetic::Shape { state_dim, action_dim: 6, episode_steps: 20, intervention_every: None };
    let (demos, online) =
        (synthetic::transitions(&shape, 1_000, 1), synthetic::transitions(&shape, 1_000, 2));
    let mut learner =
        Learner::new(&config, state_dim, 6, &demos, &Device::flex()).expect("a learner");
    for t in &online {
        learner.add(t).expect("a transition");
    }
    learner.step().expect("warm-up");
    let saved = serde_json::to_vec(&learner.online).expect("serialises").len() as f64
        / learner.online.len() as f64;
    // s and s' per transition, f32, plus the action, the policy's and the bookkeeping.
    let in_memory = (2 * state_dim + 2 * 6) as f64 * 4.0 + 40.0;
    (learner, in_memory, saved)
}

fn burn_updates_per_s(learner: &mut pact::training::learner::Learner) -> f64 {
    let start = Instant::now();
    for _ in 0..UPDATES_PER_ROUND {
        learner.step().expect("an update");
    }
    UPDATES_PER_ROUND as f64 / start.elapsed().as_secs_f64()
}

/// The learner at `state_dim` against PyTorch's CPU formulations of the identical update, in
/// [`ROUNDS`] interleaved rounds: burn's median updates/s, and each formulation's median (or
/// why it was not measured).
fn learner_against_torch(
    learner: &mut pact::training::learner::Learner,
    state_dim: usize,
    formulations: &[&TorchFormulation],
) -> (f64, Vec<Result<f64, String>>) {
    let mut burn = Vec::new();
    let mut torch: Vec<Result<Vec<f64>, String>> =
        formulations.iter().map(|_| Ok(Vec::new())).collect();
    for _ in 0..ROUNDS {
        burn.push(burn_updates_per_s(learner));
        for (formulation, rounds) in formulations.iter().zip(torch.iter_mut()) {
            if let Ok(values) = rounds {
                match torch_updates_per_s(formulation, state_dim, UPDATES_PER_ROUND) {
                    Ok(v) => values.push(v),
                    Err(e) => *rounds = Err(e),
                }
            }
        }
    }
    (median(burn), torch.into_iter().map(|r| r.map(median)).collect())
}

/// What the pixel encoder makes of the maps, for the actor-step measurement.
#[derive(Debug, Clone, Copy)]
enum Features {
    /// The default: 32 keypoints per camera over the block-2 map (untrained heads of the
    /// default size: the cost is the trained ones').
    Keypoints,
    Components(usize),
}

/// The actor's step in pixel mode, insertion at 128 px: the policy's action on the last
/// observation, then the env step (physics, rendering both cameras, encoding both frames):
/// (p50, p99) ms over `steps` steps.
#[cfg(feature = "render")]
fn pixel_actor_step_ms(features: Features, steps: usize) -> Result<(f64, f64), String> {
    use std::sync::Arc;

    use pact::camera::CameraName;
    use pact::config::Config;
    use pact::env::Env;
    use pact::rollout::policy::Policy;
    use pact::training::actor::{ActionMode, SacPolicy};
    use pact::training::learner::Learner;
    use pact::vision::keypoints::{KEYPOINT_MAP_BLOCKS, KeypointConfig, KeypointNet};
    use pact::vision::observation::{
        BackboneSource, ImageFeatures, POLICY_ENCODER_SEED, PixelEncoder, PixelEncoderSpec,
        PixelEnv,
    };
    use pact::world::sim::SimEnv;
    use rand::SeedableRng;

    let config = Config::default();
    let (mut env, _) = SimEnv::with_expert(&config).map_err(|e| e.to_string())?;
    env.attach_cameras(&CameraName::ALL, IMAGE_SIZE_PX as u32).map_err(|e| e.to_string())?;
    let backbone = BackboneSource::Seeded { seed: POLICY_ENCODER_SEED };
    let encoder = match features {
        Features::Components(components) => {
            let frames: Vec<_> = (0..8)
                .map(|seed| env.reset(seed).map(|o| o.frames))
                .collect::<Result<_, _>>()
                .map_err(|e| e.to_string())?;
            let frames: Vec<_> = frames.iter().collect();
            PixelEncoder::fit_frames(
                backbone,
                &CameraName::ALL,
                IMAGE_SIZE_PX as u32,
                components,
                &frames,
            )
            .map_err(|e| e.to_string())?
        }
        Features::Keypoints => {
            let channels = backbone
                .build(ResNetConfig::RESNET10)
                .map_err(|e| e.to_string())?
                .truncated(KEYPOINT_MAP_BLOCKS)
                .output_channels();
            let map = pact::vision::pretrain::map_size(IMAGE_SIZE_PX as u32);
            let mut rng = rand::rngs::StdRng::seed_from_u64(0);
            let keypoints = KeypointConfig::default();
            let heads = CameraName::ALL
                .iter()
                .map(|_| {
                    KeypointNet::new(
                        channels,
                        keypoints.target_size_px,
                        &keypoints,
                        &mut rng,
                        &Device::flex(),
                    )
                    .head(map)
                })
                .collect();
            let features = ImageFeatures::Keypoints {
                map_blocks: KEYPOINT_MAP_BLOCKS,
                heads,
                pretrained: "bench".into(),
            };
            PixelEncoder::from_spec(PixelEncoderSpec {
                backbone,
                cameras: CameraName::ALL.to_vec(),
                image_size_px: IMAGE_SIZE_PX as u32,
                features,
            })?
        }
    };
    let mut env = PixelEnv::new(Box::new(env), Arc::new(encoder)).map_err(|e| e.to_string())?;
    let learner = Learner::new(&config, env.spec().state_dim(), 6, &[], &Device::flex())
        .map_err(|e| e.to_string())?;
    let mut policy = SacPolicy::new(
        Arc::new(learner.snapshot()),
        learner.sac.inner_device().clone(),
        ActionMode::Sample,
    );
    policy.reset(0);
    let mut observation = env.reset(0).map_err(|e| e.to_string())?;
    let mut times = Vec::with_capacity(steps);
    for i in 0..steps {
        let start = Instant::now();
        let action = policy.act(&observation);
        let outcome = env.step(&action).map_err(|e| e.to_string())?;
        times.push(1e3 * start.elapsed().as_secs_f64());
        observation = if outcome.done() {
            env.reset(i as u64).map_err(|e| e.to_string())?
        } else {
            outcome.observation
        };
    }
    times.sort_by(f64::total_cmp);
    Ok((times[steps / 2], times[steps * 99 / 100]))
}

#[cfg(not(feature = "render"))]
fn pixel_actor_step_ms(_features: Features, _steps: usize) -> Result<(f64, f64), String> {
    Err("built without the `render` feature".into())
}

fn main() {
    println!(
        "vision benchmark: {IMAGE_SIZE_PX} x {IMAGE_SIZE_PX} RGB, medians of {ROUNDS} interleaved rounds"
    );
    match render_frames_per_s() {
        Ok(fps) => println!(
            "  rendering (MuJoCo offscreen, pick-place scene): {fps:.0} frames/s per camera"
        ),
        Err(e) => println!("  rendering: not measured ({e})"),
    }
    // One rayon thread for burn, as the learner runs; PyTorch at 1 thread and at its default.
    pact::nn::device::set_compute_threads(1);
    let device = Device::flex();
    println!(
        "  {:<10} {:>5} {:>13} {:>13} {:>13} {:>9} {:>9} {:>15} {:>9}",
        "encoder",
        "batch",
        "burn",
        "pact NHWC",
        "torch",
        "burn/t",
        "NHWC/t",
        "torch all thr",
        "NHWC/all"
    );
    for (name, config) in
        [("resnet-10", ResNetConfig::RESNET10), ("resnet-18", ResNetConfig::RESNET18)]
    {
        let net = config.init_seeded(0, &device).to_frozen();
        let fast = CpuResNet::new(&net);
        let blocks = config.blocks_per_stage[0];
        for batch in [1, 64] {
            let (mut ours, mut nhwc, mut torch1, mut torch_all, mut error) =
                (Vec::new(), Vec::new(), Vec::new(), Vec::new(), None);
            for _ in 0..ROUNDS {
                ours.push(burn_images_per_s(&net, batch, &device));
                nhwc.push(cpu_images_per_s(&fast, batch));
                if error.is_none() {
                    match torch_images_per_s(blocks, batch, 1)
                        .and_then(|one| torch_images_per_s(blocks, batch, 0).map(|all| (one, all)))
                    {
                        Ok((one, all)) => {
                            torch1.push(one);
                            torch_all.push(all);
                        }
                        Err(e) => error = Some(e),
                    }
                }
            }
            let (ours, nhwc) = (median(ours), median(nhwc));
            match error {
                None => {
                    let (one, all) = (median(torch1), median(torch_all));
                    println!(
                        "  {name:<10} {batch:>5} {ours:>8.1} im/s {nhwc:>8.1} im/s {one:>8.1} im/s {:>8.2}x {:>8.2}x {all:>10.1} im/s {:>8.2}x",
                        ours / one,
                        nhwc / one,
                        nhwc / all
                    );
                }
                Some(e) => println!(
                    "  {name:<10} {batch:>5} {ours:>8.1} im/s {nhwc:>8.1} im/s   PyTorch baseline missing: {e}"
                ),
            }
        }
    }
    println!(
        "  all on one thread (burn's rayon pool, torch.set_num_threads(1)) except the last two columns;"
    );
    println!(
        "  pact NHWC = vision::inference::CpuResNet, the actor's path (frames in, normalisation included)"
    );

    // Pixel mode end to end: the actor's step and the learner's update at pixel state sizes.
    for (features, label) in [
        (Features::Keypoints, "32 keypoints per camera (the default)"),
        (Features::Components(16), "16 components"),
    ] {
        match pixel_actor_step_ms(features, 300) {
            Ok((p50, p99)) => println!(
                "  pixel-mode actor step (policy + physics + 2 cameras rendered + 2 frames encoded, {label}): p50 {p50:.1} ms, p99 {p99:.1} ms (10 Hz control: 100 ms)"
            ),
            Err(e) => println!("  pixel-mode actor step ({label}): not measured ({e})"),
        }
    }
    let map = ResNetConfig::RESNET10.output_size(IMAGE_SIZE_PX);
    // The learner: state mode, then the pixel learner at each feature size, each against
    // PyTorch's CPU formulations of the same update on the same sizes (interleaved rounds).
    let formulations: Vec<&TorchFormulation> = TORCH.iter().filter(|f| !f.gpu).collect();
    println!(
        "  learner updates/s, batch 256, burn-flex on 1 thread against PyTorch eager CPU (the identical update, {ROUNDS} interleaved rounds of {UPDATES_PER_ROUND}); ratios to the strongest multi-threaded formulation:"
    );
    let keypoint_dim = pact::env::ROBOT_STATE_DIM
        + 2 * 2 * pact::vision::keypoints::KeypointConfig::default().keypoints;
    let sizes = [
        (24, "state mode (insertion)".to_string()),
        (keypoint_dim, "pixel mode, 32 keypoints per camera (the default)".to_string()),
    ]
    .into_iter()
    .chain([16, 32].map(|c| {
        (pact::env::ROBOT_STATE_DIM + 2 * c * map * map, format!("pixel mode, {c} components"))
    }));
    let mut state_rate = None;
    for (dim, label) in sizes {
        let (mut learner, memory, saved) = learner(dim);
        let (rate, torch) = learner_against_torch(&mut learner, dim, &formulations);
        let state = *state_rate.get_or_insert(rate);
        let medians: Vec<Option<f64>> = torch.iter().map(|r| r.as_ref().ok().copied()).collect();
        let against = match strongest(&formulations, &medians, false) {
            Some((name, t)) => format!("{:.2}x {name}", rate / t),
            None => "PyTorch not measured".into(),
        };
        println!(
            "    {label} ({dim} values): burn-flex {rate:.1} updates/s ({:.2}x state mode), {against}; replay {:.1} KB per transition in memory, {:.1} KB in a checkpoint",
            rate / state,
            memory / 1e3,
            saved / 1e3
        );
        for (formulation, result) in formulations.iter().zip(&torch) {
            match result {
                Ok(t) => println!(
                    "      {:<16} {t:>6.1} updates/s ({}; burn-flex {:.2}x)",
                    formulation.name,
                    formulation.what,
                    rate / t
                ),
                Err(e) => {
                    println!("      {:<16} not measured: {e} (pip install torch)", formulation.name)
                }
            }
        }
    }

    // The learner's side: one camera head (spatial embeddings x 8, bottleneck 256) at batch 256.
    for channels in [512, 64] {
        println!(
            "  camera head over {channels:>3} x 4 x 4 channels, batch 256: forward + backward {:.1} ms",
            head_ms(channels)
        );
    }
    #[cfg(feature = "render")]
    {
        let net = CpuResNet::new(&ResNetConfig::RESNET10.init_seeded(0, &device).to_frozen());
        for task in [pact::task::TaskName::Insertion, pact::task::TaskName::PickPlace] {
            for components in [16, 32, 64] {
                match projection_kept(&net, task, components) {
                    Ok(kept) => println!(
                        "  {task}: {components} principal channels keep {} of the held-out ResNet-10 (seeded init) map variance",
                        kept.iter()
                            .map(|(c, v)| format!("{:.1}% ({c})", 100.0 * v))
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                    Err(e) => println!("  {task}: projection not measured ({e})"),
                }
            }
        }
    }
}
