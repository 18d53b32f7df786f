//! `pact encoder pretrain`: the pixel encoder's keypoint heads ([`super::keypoints`]) trained
//! once on simulated camera frames of every task, saved as safetensors and cached, so that
//! `pact train --obs pixels` works offline with no weights given.
//!
//! The frames come from the scripted operator's demonstrations and from rollouts of a random
//! policy under the same operator (its takeovers included), in each of `vision.pretrain.tasks`:
//! the scenes, the arm's poses and the objects' places RL will see, from both cameras. Only the
//! frames are used, never the simulation's state. The episodes are seeded apart from any run's
//! demonstrations, validation and test episodes.
//!
//! The cache holds one directory per [`PretrainKey`] (everything the weights depend on, hashed):
//! `<cache>/encoders/keypoints-<digest>/{keypoints.safetensors, pretrain.json}`, written beside
//! and renamed into place, so a half-written entry is never read. The cache is
//! `vision.encoder_cache_dir`, else `$PACT_CACHE_DIR`, else `$XDG_CACHE_HOME/pact`, else
//! `$HOME/.cache/pact`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::Device;
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use crate::camera::CameraName;
use crate::rollout::derive_seed;
use crate::task::TaskName;
use crate::vision::VisionConfig;
use crate::vision::keypoints::{
    self, KEYPOINT_MAP_BLOCKS, KeypointConfig, KeypointData, KeypointError, KeypointHead,
    KeypointNet, KeypointTrainReport,
};
use crate::vision::observation::BackboneSource;
use crate::vision::resnet::ResNetConfig;

/// Bumped whenever the procedure changes what it produces from the same key: old entries are
/// then simply not found.
pub const PRETRAIN_VERSION: u32 = 1;
pub const WEIGHTS_FILE: &str = "keypoints.safetensors";
pub const META_FILE: &str = "pretrain.json";

/// Where the pretraining frames come from (`[vision.pretrain]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PretrainConfig {
    /// The tasks whose scenes are filmed (each with its embedded config).
    pub tasks: Vec<TaskName>,
    /// Scripted-operator demonstrations per task.
    pub demos_per_task: usize,
    /// Random-policy rollouts per task under the scripted operator.
    pub rollouts_per_task: usize,
    /// Seeds the episodes and the heads' training (not the run's seed: one cache entry serves
    /// every run).
    pub seed: u64,
}

impl Default for PretrainConfig {
    /// `[vision.pretrain]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "vision.pretrain")
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PretrainError {
    #[error("pretraining the encoder: {0}")]
    Env(String),
    #[error("pretraining the {camera} camera's keypoints: {cause}")]
    Keypoints { camera: &'static str, cause: KeypointError },
    #[error(transparent)]
    Weights(#[from] crate::vision::weights::WeightsError),
    #[error("pretrained encoder {path}: {detail}")]
    File { path: PathBuf, detail: String },
}

/// Everything a pretrained encoder's weights depend on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PretrainKey {
    pub version: u32,
    pub backbone: BackboneSource,
    /// Residual blocks of the backbone under the heads.
    pub map_blocks: usize,
    pub cameras: Vec<CameraName>,
    pub image_size_px: u32,
    pub pretrain: PretrainConfig,
    pub keypoints: KeypointConfig,
}

impl PretrainKey {
    pub fn of(vision: &VisionConfig) -> Self {
        Self {
            version: PRETRAIN_VERSION,
            backbone: vision.policy_backbone(),
            map_blocks: KEYPOINT_MAP_BLOCKS,
            cameras: vision.cameras.clone(),
            image_size_px: vision.image_size_px,
            pretrain: vision.pretrain.clone(),
            keypoints: vision.keypoints.clone(),
        }
    }

    /// 64-bit FNV-1a of the key's JSON, as hex: stable across builds and platforms (std's
    /// hasher is not promised to be).
    pub fn digest(&self) -> String {
        let text = serde_json::to_string(self).expect("a key serialises");
        let hash = text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        });
        format!("{hash:016x}")
    }
}

/// What a pretraining did, saved beside the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PretrainMeta {
    pub key: PretrainKey,
    /// Frames per camera from each task.
    pub frames_per_task: Vec<(TaskName, usize)>,
    /// One per camera, in the key's camera order.
    pub reports: Vec<KeypointTrainReport>,
    pub seconds: f64,
}

/// A pretrained encoder's heads, one per camera, with where they came from.
#[derive(Debug, Clone)]
pub struct Pretrained {
    pub meta: PretrainMeta,
    pub heads: Vec<KeypointHead>,
    pub dir: PathBuf,
}

/// Every camera's net, as one module (the safetensors file's tensors are
/// `cameras.<i>.<layer>.<weight|bias>`).
#[derive(Module, Debug)]
pub struct CameraNets {
    pub cameras: Vec<KeypointNet>,
}

/// The heads' map side for frames of `image_size_px`.
pub fn map_size(image_size_px: u32) -> usize {
    ResNetConfig::RESNET10.stage_output_size(image_size_px as usize, KEYPOINT_MAP_BLOCKS)
}

/// Films one task for pretraining, with `vision`'s cameras at its frame size: every step's
/// frames (the first observation's and each step's) of the task's demonstrations and
/// random-policy rollouts (`vision.pretrain`'s counts), the episodes seeded from the seed given.
/// It runs episodes in a world, which this layer cannot build: the caller supplies it
/// (`training::demos::film`).
pub type Film<'a> =
    dyn FnMut(TaskName, &VisionConfig, u64) -> Result<Vec<crate::env::Frames>, String> + 'a;

/// Films the tasks and trains one head per camera.
pub fn pretrain(
    vision: &VisionConfig,
    device: &Device,
    film: &mut Film,
    log: &mut dyn FnMut(&str),
    should_stop: &dyn Fn() -> bool,
) -> Result<(PretrainMeta, CameraNets), PretrainError> {
    let started = Instant::now();
    let key = PretrainKey::of(vision);
    let backbone = key.backbone.build(ResNetConfig::RESNET10)?.truncated(KEYPOINT_MAP_BLOCKS);
    let (size_px, map) = (vision.image_size_px as usize, map_size(vision.image_size_px));
    let mut data: Vec<KeypointData> = vision
        .cameras
        .iter()
        .map(|_| {
            KeypointData::new(map, backbone.output_channels(), vision.keypoints.target_size_px)
        })
        .collect();
    let mut frames_per_task = Vec::new();
    for (index, &task) in key.pretrain.tasks.iter().enumerate() {
        let filming = Instant::now();
        let episodes = film(task, vision, derive_seed(key.pretrain.seed, 0xE4C0 + index as u64))
            .map_err(|e| PretrainError::Env(format!("{task}: {e}")))?;
        let mut count = 0;
        for (camera_index, &camera) in vision.cameras.iter().enumerate() {
            let frames: Vec<&[u8]> = episodes
                .iter()
                .flat_map(|frames| {
                    frames.iter().filter(|(c, _)| *c == camera).map(|(_, f)| f.rgb.as_slice())
                })
                .collect();
            let (maps, _) = backbone.forward_frames_channels_last(&frames, size_px);
            for (map_hwc, rgb) in maps.iter().zip(&frames) {
                data[camera_index].push(map_hwc, rgb, size_px);
            }
            count = frames.len();
        }
        log(&format!(
            "filmed {task}: {count} frames per camera, encoded ({:.1} s)",
            filming.elapsed().as_secs_f64()
        ));
        frames_per_task.push((task, count));
    }
    let mut nets = Vec::new();
    let mut reports = Vec::new();
    for (index, (&camera, data)) in vision.cameras.iter().zip(&data).enumerate() {
        let seed = derive_seed(key.pretrain.seed, 0x4B90 + index as u64);
        let training = Instant::now();
        let (net, report) =
            keypoints::train(data, &vision.keypoints, seed, device, should_stop).map_err(
                |source| PretrainError::Keypoints { camera: camera.as_str(), cause: source },
            )?;
        log(&format!(
            "{} camera: {} keypoints on {} frames, reconstruction error {:.5} -> {:.5} (the mean image's: {:.5}) in {:.1} s",
            camera.as_str(),
            vision.keypoints.keypoints,
            report.frames,
            report.initial_loss,
            report.final_loss,
            report.mean_image_loss,
            training.elapsed().as_secs_f64()
        ));
        nets.push(net);
        reports.push(report);
    }
    let meta =
        PretrainMeta { key, frames_per_task, reports, seconds: started.elapsed().as_secs_f64() };
    Ok((meta, CameraNets { cameras: nets }))
}

/// Writes `nets` and `meta` as the entry `dir` (replacing one there), whole or not at all.
pub fn save(dir: &Path, meta: &PretrainMeta, nets: &CameraNets) -> Result<(), PretrainError> {
    let file_error = |detail: String| PretrainError::File { path: dir.to_path_buf(), detail };
    let partial = dir.with_extension("partial");
    if partial.exists() {
        std::fs::remove_dir_all(&partial)
            .map_err(|e| file_error(format!("cannot clear {}: {e}", partial.display())))?;
    }
    std::fs::create_dir_all(&partial)
        .map_err(|e| file_error(format!("cannot create {}: {e}", partial.display())))?;
    let mut store = SafetensorsStore::from_file(partial.join(WEIGHTS_FILE))
        .metadata("pact_pretrain_key", meta.key.digest());
    nets.save_into(&mut store)
        .map_err(|e| file_error(format!("cannot write {WEIGHTS_FILE}: {e}")))?;
    let text = serde_json::to_string_pretty(meta).expect("a pretrain record serialises");
    std::fs::write(partial.join(META_FILE), text)
        .map_err(|e| file_error(format!("cannot write {META_FILE}: {e}")))?;
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| file_error(format!("cannot replace it: {e}")))?;
    }
    std::fs::rename(&partial, dir)
        .map_err(|e| file_error(format!("cannot move {} into place: {e}", partial.display())))
}

/// Reads the entry `dir`: its record and its heads.
pub fn load(dir: &Path) -> Result<Pretrained, PretrainError> {
    let file_error = |detail: String| PretrainError::File { path: dir.to_path_buf(), detail };
    let text = std::fs::read(dir.join(META_FILE))
        .map_err(|e| file_error(format!("cannot read {META_FILE}: {e}")))?;
    let meta: PretrainMeta = serde_json::from_slice(&text)
        .map_err(|e| file_error(format!("{META_FILE} is not a pretrain record: {e}")))?;
    let key = &meta.key;
    let device = Device::flex();
    // ResNet-10 has one block per stage: the heads read stage `map_blocks`'s channels (known
    // from the shape alone, so the backbone is not built here; the encoder builds it once).
    if !(1..=4).contains(&key.map_blocks) {
        return Err(file_error(format!(
            "{META_FILE}: its heads read block {} of a 4-block backbone",
            key.map_blocks
        )));
    }
    let channels = ResNetConfig::RESNET10.stage_channels(key.map_blocks);
    let mut rng = StdRng::seed_from_u64(0);
    let mut nets = CameraNets {
        cameras: key
            .cameras
            .iter()
            .map(|_| {
                KeypointNet::new(
                    channels,
                    key.keypoints.target_size_px,
                    &key.keypoints,
                    &mut rng,
                    &device,
                )
            })
            .collect(),
    };
    let path = dir.join(WEIGHTS_FILE);
    let mut store = SafetensorsStore::from_file(&path).validate(true).allow_partial(false);
    let result =
        nets.load_from(&mut store).map_err(|e| file_error(format!("{WEIGHTS_FILE}: {e}")))?;
    if let Some(error) = result.errors.first() {
        return Err(file_error(format!("{WEIGHTS_FILE}: {error}")));
    }
    if let Some((tensor, _)) = result.missing.first() {
        return Err(file_error(format!("{WEIGHTS_FILE}: tensor `{tensor}` is missing")));
    }
    let map = map_size(key.image_size_px);
    let heads: Vec<KeypointHead> = nets.cameras.iter().map(|n| n.head(map)).collect();
    Ok(Pretrained { meta, heads, dir: dir.to_path_buf() })
}

/// The cache's root (see the module's docs).
pub fn cache_root(vision: &VisionConfig) -> Result<PathBuf, PretrainError> {
    let env = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty()).map(PathBuf::from);
    vision
        .encoder_cache_dir
        .clone()
        .or_else(|| env("PACT_CACHE_DIR"))
        .or_else(|| env("XDG_CACHE_HOME").map(|p| p.join("pact")))
        .or_else(|| env("HOME").map(|p| p.join(".cache").join("pact")))
        .ok_or_else(|| PretrainError::File {
            path: PathBuf::from("~/.cache/pact"),
            detail: "no cache directory: set vision.encoder_cache_dir, PACT_CACHE_DIR or HOME"
                .into(),
        })
}

/// The cache entry for `vision`'s key under `root`.
pub fn entry_dir(root: &Path, vision: &VisionConfig) -> PathBuf {
    root.join("encoders").join(format!("keypoints-{}", PretrainKey::of(vision).digest()))
}

/// The cached heads for `vision`, else pretrained now and cached (`log` hears which).
pub fn cached_or_pretrain(
    vision: &VisionConfig,
    device: &Device,
    film: &mut Film,
    log: &mut dyn FnMut(&str),
    should_stop: &dyn Fn() -> bool,
) -> Result<Pretrained, PretrainError> {
    let dir = entry_dir(&cache_root(vision)?, vision);
    if dir.join(META_FILE).is_file() {
        let pretrained = load(&dir)?;
        if pretrained.meta.key == PretrainKey::of(vision) {
            log(&format!("pretrained keypoint encoder (cached): {}", dir.display()));
            return Ok(pretrained);
        }
        log(&format!(
            "{} was made from another key (a digest collision); pretraining again",
            dir.display()
        ));
    }
    log(&format!(
        "pretraining the keypoint encoder once on simulated frames of {} tasks -> {}",
        vision.pretrain.tasks.len(),
        dir.display()
    ));
    let (meta, nets) = pretrain(vision, device, film, log, should_stop)?;
    save(&dir, &meta, &nets)?;
    log(&format!("pretrained in {:.1} s", meta.seconds));
    load(&dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_key_digest_changes_with_what_the_weights_depend_on() {
        let vision = VisionConfig::default();
        let base = PretrainKey::of(&vision).digest();
        assert_eq!(base.len(), 16);
        assert_eq!(base, PretrainKey::of(&vision.clone()).digest(), "stable");
        let changed = [
            VisionConfig { image_size_px: 64, ..vision.clone() },
            VisionConfig { cameras: vec![CameraName::Wrist], ..vision.clone() },
            VisionConfig {
                pretrain: PretrainConfig { seed: 1, ..Default::default() },
                ..vision.clone()
            },
            VisionConfig {
                keypoints: KeypointConfig { keypoints: 8, ..Default::default() },
                ..vision.clone()
            },
            VisionConfig {
                policy_encoder_weights: Some("r10.safetensors".into()),
                ..vision.clone()
            },
        ];
        let weights = VisionConfig {
            policy_encoder_weights: Some("r10.safetensors".into()),
            ..vision.clone()
        };
        let group_norm = VisionConfig {
            policy_encoder_layout: crate::vision::resnet::ResNetLayout::HilSerl,
            ..weights.clone()
        };
        assert_ne!(
            PretrainKey::of(&weights).digest(),
            PretrainKey::of(&group_norm).digest(),
            "the layout is part of the function"
        );
        for other in changed {
            assert_ne!(PretrainKey::of(&other).digest(), base, "{other:?}");
        }
        // What the weights do not depend on leaves it alone.
        assert_eq!(
            PretrainKey::of(&VisionConfig { jpeg_quality: 50, ..vision.clone() }).digest(),
            base
        );
    }

    #[test]
    fn a_saved_entry_loads_to_the_same_heads_and_a_damaged_one_is_named() {
        let vision = VisionConfig {
            image_size_px: 32,
            keypoints: KeypointConfig {
                keypoints: 4,
                hidden_dim: 8,
                target_size_px: 8,
                ..Default::default()
            },
            ..Default::default()
        };
        let key = PretrainKey::of(&vision);
        let device = Device::flex();
        let mut rng = StdRng::seed_from_u64(5);
        let nets = CameraNets {
            cameras: vision
                .cameras
                .iter()
                .map(|_| KeypointNet::new(128, 8, &vision.keypoints, &mut rng, &device))
                .collect(),
        };
        let meta = PretrainMeta {
            key,
            frames_per_task: vec![(TaskName::Press, 3)],
            reports: Vec::new(),
            seconds: 1.0,
        };
        let root = tempfile::tempdir().unwrap();
        let dir = entry_dir(root.path(), &vision);
        save(&dir, &meta, &nets).unwrap();
        assert!(!dir.with_extension("partial").exists(), "written beside, then moved into place");
        let loaded = load(&dir).unwrap();
        assert_eq!(loaded.meta, meta);
        let expected: Vec<KeypointHead> =
            nets.cameras.iter().map(|n| n.head(map_size(32))).collect();
        assert_eq!(loaded.heads, expected);
        assert_eq!(map_size(32), 4);
        // Saving again replaces the entry whole.
        save(&dir, &meta, &nets).unwrap();
        assert_eq!(load(&dir).unwrap().heads, expected);
        // A weights file cut short is refused, naming the entry and the file.
        let weights = dir.join(WEIGHTS_FILE);
        let bytes = std::fs::read(&weights).unwrap();
        std::fs::write(&weights, &bytes[..bytes.len() / 2]).unwrap();
        let err = load(&dir).unwrap_err().to_string();
        assert!(err.contains(&dir.display().to_string()) && err.contains(WEIGHTS_FILE), "{err}");
        // So is a record that is not one.
        std::fs::write(dir.join(META_FILE), "{}").unwrap();
        assert!(load(&dir).unwrap_err().to_string().contains(META_FILE));
    }
}
