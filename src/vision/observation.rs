//! Pixel observations for the policy, the critics and the grasp critic (`--obs pixels`).
//!
//! What they see in pixel mode is the robot's own state (TCP pose and velocity from the joint
//! encoders, gripper width, joint positions) and, per camera, the frozen ResNet-10's feature map
//! of the frame, its channels projected onto their leading principal components
//! ([`ChannelProjection`], fitted once on the demonstrations' frames), flattened
//! channel-major (`c * positions + p`). The task's geometry (object poses, offsets) never
//! reaches them: [`PixelEnv`] puts these features where the state vector had the task
//! features ([`Observation::image_features`]).
//!
//! The learned part of HIL-SERL's image head (spatial-embedding pooling, dense bottleneck,
//! LayerNorm, tanh, per network) is here each network's first layer over the flattened map
//! (dense, LayerNorm, tanh): the pooling and the bottleneck are both linear, so their
//! composition is one linear map of this input, of which a dense layer is the unconstrained
//! form. The backbone and the projection are frozen, so every frame is encoded once, on the
//! actor's thread, and the replay keeps the features (4 bytes x cameras x components x
//! positions per state), not the frames.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::camera::CameraName;
use crate::env::{Env, EnvError, EnvSpec, Frames, Observation, ROBOT_STATE_NAMES, StepOutcome};
use crate::recording::{Episode, StepRecord};
use crate::vision::inference::CpuResNet;
use crate::vision::keypoints::KeypointHead;
use crate::vision::pretrain::Pretrained;
use crate::vision::projection::{ChannelProjection, ProjectionError};
use crate::vision::resnet::{ResNetConfig, ResNetLayout};
use crate::vision::weights::{WeightsError, load_resnet};

/// The file a fitted encoder is kept in (in a run directory and in every checkpoint).
pub const ENCODER_FILE: &str = "pixel_encoder.json";

#[derive(Debug, thiserror::Error)]
pub enum PixelError {
    #[error(
        "episode {episode} step {step} has no {camera} camera frame (pixel observations need the cameras attached when recording)"
    )]
    MissingFrame { episode: u64, step: u32, camera: &'static str },
    #[error("a {camera} frame is {width} x {height}, the encoder takes {size_px} x {size_px}")]
    FrameSize { camera: &'static str, width: u32, height: u32, size_px: u32 },
    #[error("no frame of the {0} camera in this observation")]
    NoFrame(&'static str),
    #[error("fitting the {camera} camera's channel projection: {cause}")]
    Projection { camera: &'static str, cause: ProjectionError },
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error("{path}: {detail}")]
    File { path: PathBuf, detail: String },
}

/// Where a frozen backbone comes from (the policy's ResNet-10, the progress model's ResNet-18).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BackboneSource {
    /// torchvision's initialisation from this seed (no pretrained weights are at hand).
    Seeded { seed: u64 },
    /// A state dict (`.pth` or `.safetensors`, torchvision's names) of the network's shape, in
    /// `layout` (torchvision's, unless it is HIL-SERL's converted ResNet-10).
    Weights {
        path: PathBuf,
        #[serde(default, skip_serializing_if = "is_torchvision")]
        layout: ResNetLayout,
    },
}

/// Torchvision's layout is left out of saved specs, so the specs (and the encoder cache keys
/// digested from them) written before layouts existed stay what they were.
fn is_torchvision(layout: &ResNetLayout) -> bool {
    *layout == ResNetLayout::Torchvision
}

impl BackboneSource {
    /// The frozen `shape` network, BatchNorm folded, channels-last.
    pub fn build(&self, shape: ResNetConfig) -> Result<CpuResNet, WeightsError> {
        let device = Device::flex();
        let net = match self {
            BackboneSource::Seeded { seed } => shape.init_seeded(*seed, &device),
            BackboneSource::Weights { path, layout } => {
                load_resnet(shape.with_layout(*layout), path, &device)?
            }
        };
        Ok(CpuResNet::new(&net.to_frozen()))
    }
}

/// The seed of the policy's frozen ResNet-10 when no weights file is given.
pub const POLICY_ENCODER_SEED: u64 = 10;

/// What a fitted encoder is, as saved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PixelEncoderSpec {
    pub backbone: BackboneSource,
    /// In the order their features are concatenated.
    pub cameras: Vec<CameraName>,
    pub image_size_px: u32,
    pub features: ImageFeatures,
}

/// What the encoder makes of the backbone's map, per camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageFeatures {
    /// The last map's channels projected onto their principal components at every position
    /// (`vision.policy_features = "components"`).
    Components {
        /// The backbone's feature map is `feature_map_size` x `feature_map_size`.
        feature_map_size: usize,
        /// One per camera, in `cameras` order.
        projections: Vec<ChannelProjection>,
    },
    /// Spatial-softmax keypoints over the map after `map_blocks` residual blocks
    /// ([`crate::vision::keypoints`], the default).
    Keypoints {
        map_blocks: usize,
        /// One per camera, in `cameras` order.
        heads: Vec<KeypointHead>,
        /// The pretraining's key digest (its cache entry).
        pretrained: String,
    },
}

/// The frozen encoder from frames to the state vector's image part.
#[derive(Debug, Clone)]
pub struct PixelEncoder {
    pub spec: PixelEncoderSpec,
    /// The backbone as far as the features read it (cut after `map_blocks` for keypoints).
    backbone: CpuResNet,
}

impl PixelEncoder {
    /// Fits each camera's projection (`components` channels) on every frame of `episodes` and
    /// rewrites their states as [`PixelEncoder::restate`] does, running each frame through the
    /// backbone once for both.
    pub fn fit_and_restate(
        backbone: BackboneSource,
        cameras: &[CameraName],
        image_size_px: u32,
        components: usize,
        episodes: &mut [Episode],
    ) -> Result<Self, PixelError> {
        let frames = episode_frames(cameras, episodes)?;
        let net = backbone.build(ResNetConfig::RESNET10)?;
        let maps = backbone_maps(&net, cameras, image_size_px, &frames, Layout::ChannelsFirst)?;
        let encoder = Self::fit_maps(backbone, net, cameras, image_size_px, components, &maps)?;
        let states: Vec<Vec<f32>> = maps.iter().map(|m| encoder.features_of_maps(m)).collect();
        encoder.restate_episodes_with(episodes, states)?;
        Ok(encoder)
    }

    /// Fits each camera's projection on its frame in each of `frames`.
    pub fn fit_frames(
        backbone: BackboneSource,
        cameras: &[CameraName],
        image_size_px: u32,
        components: usize,
        frames: &[&Frames],
    ) -> Result<Self, PixelError> {
        let net = backbone.build(ResNetConfig::RESNET10)?;
        let maps = backbone_maps(&net, cameras, image_size_px, frames, Layout::ChannelsFirst)?;
        Self::fit_maps(backbone, net, cameras, image_size_px, components, &maps)
    }

    /// The encoder of pretrained keypoint heads ([`crate::vision::pretrain`]).
    pub fn from_pretrained(pretrained: &Pretrained) -> Result<Self, PixelError> {
        let key = &pretrained.meta.key;
        let spec = PixelEncoderSpec {
            backbone: key.backbone.clone(),
            cameras: key.cameras.clone(),
            image_size_px: key.image_size_px,
            features: ImageFeatures::Keypoints {
                map_blocks: key.map_blocks,
                heads: pretrained.heads.clone(),
                pretrained: key.digest(),
            },
        };
        Self::from_spec(spec)
            .map_err(|detail| PixelError::File { path: pretrained.dir.clone(), detail })
    }

    /// The encoder a spec describes, its backbone built; an inconsistent spec is refused, saying
    /// what does not fit.
    pub fn from_spec(spec: PixelEncoderSpec) -> Result<Self, String> {
        let full = spec.backbone.build(ResNetConfig::RESNET10).map_err(|e| e.to_string())?;
        let backbone = match &spec.features {
            ImageFeatures::Components { feature_map_size, projections } => {
                let consistent = projections.len() == spec.cameras.len()
                    && projections.iter().all(|p| {
                        p.channels == full.output_channels()
                            && p.mean.len() == p.channels
                            && p.basis.len() == p.channels * p.components
                    })
                    && *feature_map_size
                        == ResNetConfig::RESNET10.output_size(spec.image_size_px as usize);
                if !consistent {
                    return Err(
                        "its projections do not fit its cameras, backbone or image size".into()
                    );
                }
                full
            }
            ImageFeatures::Keypoints { map_blocks, heads, .. } => {
                if !(1..=full.block_count()).contains(map_blocks) {
                    return Err(format!(
                        "its keypoints read block {map_blocks} of a {}-block backbone",
                        full.block_count()
                    ));
                }
                let cut = full.truncated(*map_blocks);
                let map_size = ResNetConfig::RESNET10
                    .stage_output_size(spec.image_size_px as usize, *map_blocks);
                if heads.len() != spec.cameras.len() {
                    return Err(format!(
                        "it has {} keypoint heads for {} cameras",
                        heads.len(),
                        spec.cameras.len()
                    ));
                }
                for (camera, head) in spec.cameras.iter().zip(heads) {
                    head.check().map_err(|e| format!("{} camera: {e}", camera.as_str()))?;
                    if head.channels != cut.output_channels() || head.map_size != map_size {
                        return Err(format!(
                            "the {} camera's keypoint head reads a {} x {} x {} map; the backbone gives {map_size} x {map_size} x {} at {} px",
                            camera.as_str(),
                            head.map_size,
                            head.map_size,
                            head.channels,
                            cut.output_channels(),
                            spec.image_size_px
                        ));
                    }
                }
                cut
            }
        };
        Ok(Self { spec, backbone })
    }

    /// The projections fitted on `maps[frame][camera]` (channels-first maps).
    fn fit_maps(
        backbone: BackboneSource,
        net: CpuResNet,
        cameras: &[CameraName],
        image_size_px: u32,
        components: usize,
        maps: &[Vec<Vec<f32>>],
    ) -> Result<Self, PixelError> {
        let feature_map_size = ResNetConfig::RESNET10.output_size(image_size_px as usize);
        let positions = feature_map_size * feature_map_size;
        let channels = net.output_channels();
        let mut projections = Vec::with_capacity(cameras.len());
        for (index, &camera) in cameras.iter().enumerate() {
            // One row of `channels` per position of every map.
            let mut rows = Vec::with_capacity(maps.len() * positions * channels);
            for map in maps.iter().map(|m| &m[index]) {
                rows.extend(
                    (0..positions)
                        .flat_map(|p| (0..channels).map(move |c| (c, p)))
                        .map(|(c, p)| map[c * positions + p]),
                );
            }
            let projection =
                ChannelProjection::fit(&rows, channels, components).map_err(|source| {
                    PixelError::Projection { camera: camera.as_str(), cause: source }
                })?;
            projections.push(projection);
        }
        let spec = PixelEncoderSpec {
            backbone,
            cameras: cameras.to_vec(),
            image_size_px,
            features: ImageFeatures::Components { feature_map_size, projections },
        };
        Ok(Self { spec, backbone: net })
    }

    /// Features per state: cameras x components x positions, or cameras x 2 x keypoints.
    pub fn feature_dim(&self) -> usize {
        match &self.spec.features {
            ImageFeatures::Components { feature_map_size, projections } => {
                projections.iter().map(|p| p.components * feature_map_size * feature_map_size).sum()
            }
            ImageFeatures::Keypoints { heads, .. } => {
                heads.iter().map(KeypointHead::feature_dim).sum()
            }
        }
    }

    /// The whole pixel state vector's names: the robot's, then [`PixelEncoder::feature_names`].
    pub fn state_names(&self) -> Vec<String> {
        ROBOT_STATE_NAMES.iter().map(|s| s.to_string()).chain(self.feature_names()).collect()
    }

    /// `spec` as a policy through this encoder observes it: its state names are the pixel
    /// state's.
    pub fn env_spec(&self, spec: &EnvSpec) -> EnvSpec {
        EnvSpec { state_names: self.state_names(), ..spec.clone() }
    }

    /// `<camera>_pc<k>_r<row>c<col>` (components) or `<camera>_kp<k>_<x|y>` (keypoints), in
    /// the features' order.
    pub fn feature_names(&self) -> Vec<String> {
        let mut names = Vec::with_capacity(self.feature_dim());
        match &self.spec.features {
            ImageFeatures::Components { feature_map_size: n, projections } => {
                for (camera, projection) in self.spec.cameras.iter().zip(projections) {
                    for k in 0..projection.components {
                        for p in 0..n * n {
                            names.push(format!(
                                "{}_pc{k:02}_r{}c{}",
                                camera.as_str(),
                                p / n,
                                p % n
                            ));
                        }
                    }
                }
            }
            ImageFeatures::Keypoints { heads, .. } => {
                for (camera, head) in self.spec.cameras.iter().zip(heads) {
                    for k in 0..head.keypoints {
                        names.extend(
                            ["x", "y"].map(|axis| format!("{}_kp{k:02}_{axis}", camera.as_str())),
                        );
                    }
                }
            }
        }
        names
    }

    /// One line on what the features are, for logs.
    pub fn describe(&self) -> String {
        match &self.spec.features {
            ImageFeatures::Components { projections, .. } => {
                let kept: Vec<String> = self
                    .spec
                    .cameras
                    .iter()
                    .zip(projections)
                    .map(|(c, p)| {
                        format!("{} {:.1}%", c.as_str(), 100.0 * p.explained_variance_ratio)
                    })
                    .collect();
                format!(
                    "{} principal-component features per state, map variance kept {}",
                    self.feature_dim(),
                    kept.join(", ")
                )
            }
            ImageFeatures::Keypoints { heads, map_blocks, pretrained } => format!(
                "{} keypoints per camera ({} features per state) over the backbone's block-{map_blocks} map, pretrained {pretrained}",
                heads.first().map_or(0, |h| h.keypoints),
                self.feature_dim()
            ),
        }
    }

    /// The image features of one step's frames.
    pub fn encode(&self, frames: &Frames) -> Result<Vec<f32>, PixelError> {
        Ok(self.encode_many(&[frames])?.pop().expect("one step, one state"))
    }

    /// The image features of many steps' frames, each camera's frames in batched passes.
    pub fn encode_many(&self, frames: &[&Frames]) -> Result<Vec<Vec<f32>>, PixelError> {
        let layout = match self.spec.features {
            ImageFeatures::Components { .. } => Layout::ChannelsFirst,
            ImageFeatures::Keypoints { .. } => Layout::ChannelsLast,
        };
        let maps = backbone_maps(
            &self.backbone,
            &self.spec.cameras,
            self.spec.image_size_px,
            frames,
            layout,
        )?;
        Ok(maps.iter().map(|m| self.features_of_maps(m)).collect())
    }

    /// The features of one step's backbone maps (one per camera, in the features' layout).
    fn features_of_maps(&self, maps: &[Vec<f32>]) -> Vec<f32> {
        match &self.spec.features {
            ImageFeatures::Components { feature_map_size, projections } => {
                let positions = feature_map_size * feature_map_size;
                projections
                    .iter()
                    .zip(maps)
                    .flat_map(|(projection, map)| projection.apply_chw(map, positions))
                    .collect()
            }
            ImageFeatures::Keypoints { heads, .. } => {
                heads.iter().zip(maps).flat_map(|(head, map)| head.keypoints(map)).collect()
            }
        }
    }

    /// Rewrites recorded steps' s_t and s_{t+1} as pixel states: the robot part as recorded,
    /// then the features of `frames` and `next_frames` in place of the task features. A step's
    /// `next_frames` are usually the next step's `frames` (the same shared frames), encoded once.
    pub fn restate(&self, steps: &mut [StepRecord]) -> Result<(), PixelError> {
        let states: Vec<Vec<f32>> = steps
            .iter()
            .map(|step| self.encode(&step.frames).map_err(|e| named(e, step)))
            .collect::<Result<_, _>>()?;
        self.restate_with(steps, states)
    }

    /// [`PixelEncoder::restate`] of every episode, all their frames encoded in batched passes.
    pub fn restate_episodes(&self, episodes: &mut [Episode]) -> Result<(), PixelError> {
        let frames = episode_frames(&self.spec.cameras, episodes)?;
        let states = self.encode_many(&frames)?;
        self.restate_episodes_with(episodes, states)
    }

    /// Restates each episode given the features of each of its steps' own frames, in order.
    fn restate_episodes_with(
        &self,
        episodes: &mut [Episode],
        states: Vec<Vec<f32>>,
    ) -> Result<(), PixelError> {
        let mut states = states.into_iter();
        for episode in episodes.iter_mut() {
            let own: Vec<Vec<f32>> = states.by_ref().take(episode.steps.len()).collect();
            self.restate_with(&mut episode.steps, own)?;
        }
        Ok(())
    }

    /// [`PixelEncoder::restate`] given the features of each step's own frames.
    fn restate_with(
        &self,
        steps: &mut [StepRecord],
        states: Vec<Vec<f32>>,
    ) -> Result<(), PixelError> {
        let mut nexts = Vec::with_capacity(steps.len());
        for (t, step) in steps.iter().enumerate() {
            match steps.get(t + 1) {
                Some(after) if Arc::ptr_eq(&step.next_frames, &after.frames) => {
                    nexts.push(states[t + 1].clone())
                }
                _ => nexts.push(self.encode(&step.next_frames).map_err(|e| named(e, step))?),
            }
        }
        let robot = ROBOT_STATE_NAMES.len();
        for ((step, state), next) in steps.iter_mut().zip(states).zip(nexts) {
            step.state.truncate(robot);
            step.state.extend(state);
            step.next_state.truncate(robot);
            step.next_state.extend(next);
        }
        Ok(())
    }

    pub fn save(&self, path: &Path) -> Result<(), PixelError> {
        let text = serde_json::to_string(&self.spec).expect("an encoder spec serialises");
        // Whole or not at all: written beside, then renamed over.
        let partial = path.with_extension("json.partial");
        let write_error = |e: std::io::Error| PixelError::File {
            path: path.to_path_buf(),
            detail: format!("cannot write: {e}"),
        };
        std::fs::write(&partial, text).map_err(write_error)?;
        std::fs::rename(&partial, path).map_err(write_error)
    }

    pub fn load(path: &Path) -> Result<Self, PixelError> {
        let file_error = |detail: String| PixelError::File { path: path.to_path_buf(), detail };
        let text = std::fs::read(path).map_err(|e| file_error(format!("cannot read: {e}")))?;
        let spec: PixelEncoderSpec = serde_json::from_slice(&text)
            .map_err(|e| file_error(format!("not a pixel encoder file: {e}")))?;
        Self::from_spec(spec).map_err(file_error)
    }
}

/// Every step's frames of `episodes`, each checked to have every camera's frame.
fn episode_frames<'a>(
    cameras: &[CameraName],
    episodes: &'a [Episode],
) -> Result<Vec<&'a Frames>, PixelError> {
    for step in episodes.iter().flat_map(|e| &e.steps) {
        if let Some(camera) =
            cameras.iter().find(|c| !step.frames.iter().any(|(name, _)| name == *c))
        {
            return Err(PixelError::MissingFrame {
                episode: step.episode,
                step: step.step,
                camera: camera.as_str(),
            });
        }
    }
    Ok(episodes.iter().flat_map(|e| &e.steps).map(|s| &s.frames).collect())
}

/// A missing frame named by the step it is missing from.
fn named(error: PixelError, step: &StepRecord) -> PixelError {
    match error {
        PixelError::NoFrame(camera) => {
            PixelError::MissingFrame { episode: step.episode, step: step.step, camera }
        }
        e => e,
    }
}

/// How a feature map is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    /// `[C, H, W]`
    ChannelsFirst,
    /// `[H, W, C]`
    ChannelsLast,
}

/// `maps[frame][camera]`: each of `cameras`' frame in each of `frames` through the backbone,
/// a camera's frames batched.
fn backbone_maps(
    net: &CpuResNet,
    cameras: &[CameraName],
    size_px: u32,
    frames: &[&Frames],
    layout: Layout,
) -> Result<Vec<Vec<Vec<f32>>>, PixelError> {
    let mut maps: Vec<Vec<Vec<f32>>> =
        frames.iter().map(|_| Vec::with_capacity(cameras.len())).collect();
    for &camera in cameras {
        let images: Vec<&[u8]> =
            frames.iter().map(|step| frame_of(step, camera, size_px)).collect::<Result<_, _>>()?;
        let computed = match layout {
            Layout::ChannelsFirst => net.forward_frames(&images, size_px as usize).0,
            Layout::ChannelsLast => net.forward_frames_channels_last(&images, size_px as usize).0,
        };
        for (step, map) in maps.iter_mut().zip(computed) {
            step.push(map);
        }
    }
    Ok(maps)
}

fn frame_of(frames: &Frames, camera: CameraName, size_px: u32) -> Result<&[u8], PixelError> {
    let (_, frame) =
        frames.iter().find(|(c, _)| *c == camera).ok_or(PixelError::NoFrame(camera.as_str()))?;
    if frame.width != size_px || frame.height != size_px {
        return Err(PixelError::FrameSize {
            camera: camera.as_str(),
            width: frame.width,
            height: frame.height,
            size_px,
        });
    }
    Ok(&frame.rgb)
}

/// An env whose observations carry the encoder's image features (and whose spec names them in
/// place of the task features). The cameras are attached at construction.
pub struct PixelEnv {
    inner: Box<dyn Env>,
    encoder: Arc<PixelEncoder>,
    spec: EnvSpec,
}

impl PixelEnv {
    pub fn new(mut inner: Box<dyn Env>, encoder: Arc<PixelEncoder>) -> Result<Self, EnvError> {
        inner.attach_cameras(&encoder.spec.cameras, encoder.spec.image_size_px)?;
        let spec = encoder.env_spec(inner.spec());
        Ok(Self { inner, encoder, spec })
    }

    /// `env` as a policy through `encoder` sees it: wrapped when there is one (pixel mode).
    pub fn wrap(
        env: Box<dyn Env>,
        encoder: Option<&Arc<PixelEncoder>>,
    ) -> Result<Box<dyn Env>, EnvError> {
        match encoder {
            Some(encoder) => Ok(Box::new(PixelEnv::new(env, encoder.clone())?)),
            None => Ok(env),
        }
    }

    fn observe(&self, mut observation: Observation) -> Result<Observation, EnvError> {
        let features = self
            .encoder
            .encode(&observation.frames)
            .map_err(|e| EnvError::Encoder(e.to_string()))?;
        observation.image_features = Some(features.into());
        Ok(observation)
    }
}

impl Env for PixelEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn arrangement(&self) -> Option<String> {
        self.inner.arrangement()
    }

    fn reset(&mut self, seed: u64) -> Result<Observation, EnvError> {
        let observation = self.inner.reset(seed)?;
        self.observe(observation)
    }

    fn step(&mut self, action: &crate::env::Action) -> Result<StepOutcome, EnvError> {
        let mut outcome = self.inner.step(action)?;
        outcome.observation = self.observe(outcome.observation)?;
        Ok(outcome)
    }

    fn reset_summary(&self) -> serde_json::Value {
        self.inner.reset_summary()
    }

    fn safety_counts(&self) -> Option<crate::robot::safety::SafetyCounts> {
        self.inner.safety_counts()
    }

    fn body_shapes(&self) -> Option<Arc<crate::env::bodies::BodyShapes>> {
        self.inner.body_shapes()
    }

    fn body_poses_in_world(&self) -> Option<crate::env::bodies::BodyPoses> {
        self.inner.body_poses_in_world()
    }

    /// The encoder's cameras are attached already: asking for any of them at its size is
    /// granted (an evaluation video of the side camera); others would change what the encoder
    /// sees and are refused.
    fn attach_cameras(&mut self, cameras: &[CameraName], size_px: u32) -> Result<(), EnvError> {
        let ours = &self.encoder.spec;
        if size_px == ours.image_size_px && cameras.iter().all(|c| ours.cameras.contains(c)) {
            return Ok(());
        }
        Err(EnvError::Encoder(format!(
            "the pixel encoder's cameras are {} at {} px; cannot attach {} at {size_px} px as well",
            ours.cameras.iter().map(|c| c.as_str()).collect::<Vec<_>>().join(", "),
            ours.image_size_px,
            cameras.iter().map(|c| c.as_str()).collect::<Vec<_>>().join(", ")
        )))
    }
}

#[cfg(all(test, feature = "render"))]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::env::ROBOT_STATE_DIM;
    use crate::world::sim::SimEnv;

    const SIZE_PX: u32 = 64;

    /// An encoder fitted on three reset frames of insertion (64 px: a 2 x 2 map).
    fn fitted(config: &Config) -> PixelEncoder {
        let (mut env, _) = SimEnv::with_expert(config).unwrap();
        env.attach_cameras(&CameraName::ALL, SIZE_PX).unwrap();
        let frames: Vec<Frames> = (0..3).map(|seed| env.reset(seed).unwrap().frames).collect();
        let frames: Vec<&Frames> = frames.iter().collect();
        PixelEncoder::fit_frames(
            BackboneSource::Seeded { seed: POLICY_ENCODER_SEED },
            &CameraName::ALL,
            SIZE_PX,
            4,
            &frames,
        )
        .unwrap()
    }

    /// An encoder of untrained keypoint heads (8 per camera) over the block-2 map (64 px: 8 x 8).
    fn keypoint_encoder() -> PixelEncoder {
        use crate::vision::keypoints::{KeypointConfig, KeypointNet};
        use rand::SeedableRng;
        let backbone = BackboneSource::Seeded { seed: POLICY_ENCODER_SEED };
        let channels =
            backbone.build(ResNetConfig::RESNET10).unwrap().truncated(2).output_channels();
        let config = KeypointConfig { keypoints: 8, hidden_dim: 8, ..Default::default() };
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let heads = CameraName::ALL
            .iter()
            .map(|_| KeypointNet::new(channels, 8, &config, &mut rng, &Device::flex()).head(8))
            .collect();
        let spec = PixelEncoderSpec {
            backbone,
            cameras: CameraName::ALL.to_vec(),
            image_size_px: SIZE_PX,
            features: ImageFeatures::Keypoints { map_blocks: 2, heads, pretrained: "test".into() },
        };
        PixelEncoder::from_spec(spec).unwrap()
    }

    #[test]
    fn a_pixel_env_shows_the_learner_only_the_robot_and_the_frames() {
        let config = Config::default();
        // Principal components (2 cameras x 4 x a 2 x 2 map) and keypoints (2 cameras x 8 x (x, y)).
        for encoder in [fitted(&config), keypoint_encoder()] {
            let encoder = Arc::new(encoder);
            assert_eq!(encoder.feature_dim(), 2 * 4 * 4);
            assert_eq!(encoder.feature_names().len(), encoder.feature_dim());
            let (sim, _) = SimEnv::with_expert(&config).unwrap();
            let task_names: Vec<String> = sim.spec().state_names[ROBOT_STATE_DIM..].to_vec();
            assert!(!task_names.is_empty());
            let mut env = PixelEnv::new(Box::new(sim), encoder.clone()).unwrap();
            assert_eq!(env.spec().state_dim(), ROBOT_STATE_DIM + encoder.feature_dim());
            assert!(
                env.spec().state_names.iter().all(|n| !task_names.contains(n)),
                "{:?}",
                env.spec().state_names
            );
            // Every state is a function of the robot's own state and the frames: the robot part,
            // then the encoder's features of this step's frames, after a reset and after a step.
            let check = |observation: &Observation| {
                let state = observation.state_vector();
                assert_eq!(state.len(), ROBOT_STATE_DIM + encoder.feature_dim());
                let robot = Observation {
                    image_features: None,
                    task_features: Vec::new(),
                    ..observation.clone()
                }
                .state_vector();
                assert_eq!(&state[..ROBOT_STATE_DIM], robot.as_slice());
                assert_eq!(
                    &state[ROBOT_STATE_DIM..],
                    encoder.encode(&observation.frames).unwrap().as_slice()
                );
            };
            let first = env.reset(11).unwrap();
            check(&first);
            let outcome =
                env.step(&crate::env::Action([0.3, 0.0, -0.2, 0.0, 0.0, 0.0, -1.0])).unwrap();
            check(&outcome.observation);
            assert_ne!(
                first.state_vector()[ROBOT_STATE_DIM..],
                outcome.observation.state_vector()[ROBOT_STATE_DIM..],
                "the arm moved in view"
            );
            // Its cameras may be asked for again (a video); others, or another size, may not.
            assert!(env.attach_cameras(&[CameraName::Side], SIZE_PX).is_ok());
            assert!(env.attach_cameras(&[CameraName::Side], 128).is_err());
        }
    }

    #[test]
    fn keypoint_features_are_image_places_and_survive_a_save() {
        let config = Config::default();
        let encoder = keypoint_encoder();
        let (mut env, _) = SimEnv::with_expert(&config).unwrap();
        env.attach_cameras(&CameraName::ALL, SIZE_PX).unwrap();
        let frames: Vec<Frames> = (0..3).map(|seed| env.reset(seed).unwrap().frames).collect();
        let refs: Vec<&Frames> = frames.iter().collect();
        let batched = encoder.encode_many(&refs).unwrap();
        for (one, many) in refs.iter().map(|f| encoder.encode(f).unwrap()).zip(&batched) {
            assert_eq!(&one, many, "batched encoding is the one-at-a-time encoding");
            assert!(one.iter().all(|v| (-1.0..=1.0).contains(v)), "{one:?}");
        }
        assert_eq!(
            encoder.feature_names()[..2],
            ["wrist_kp00_x".to_string(), "wrist_kp00_y".to_string()]
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(ENCODER_FILE);
        encoder.save(&path).unwrap();
        let loaded = PixelEncoder::load(&path).unwrap();
        assert_eq!(loaded.encode(&frames[0]).unwrap(), batched[0]);
        // A head that reads another map than the backbone gives is refused, naming the camera.
        let mut spec = encoder.spec.clone();
        let ImageFeatures::Keypoints { map_blocks, .. } = &mut spec.features else {
            unreachable!()
        };
        *map_blocks = 3;
        std::fs::write(&path, serde_json::to_string(&spec).unwrap()).unwrap();
        let err = PixelEncoder::load(&path).unwrap_err().to_string();
        assert!(
            err.contains(ENCODER_FILE) && err.contains("wrist camera's keypoint head"),
            "{err}"
        );
    }

    #[test]
    fn restating_a_demonstration_gives_each_state_the_features_of_its_frames() {
        let config = Config::default();
        let encoder = fitted(&config);
        let (mut env, expert) = SimEnv::with_expert(&config).unwrap();
        env.attach_cameras(&CameraName::ALL, SIZE_PX).unwrap();
        let mut operator = crate::world::make_operator(
            &config,
            expert,
            crate::teleop::scripted::Mode::Demonstrate,
        );
        let mut episode =
            crate::rollout::run_episode(&mut env, None, Some(operator.as_mut()), 0, 3, &|| false)
                .unwrap();
        assert!(episode.steps.len() > 2);
        let recorded = episode.steps.clone();
        encoder.restate(&mut episode.steps).unwrap();
        for (before, after) in recorded.iter().zip(&episode.steps) {
            assert_eq!(after.state[..ROBOT_STATE_DIM], before.state[..ROBOT_STATE_DIM]);
            assert_eq!(after.state[ROBOT_STATE_DIM..], encoder.encode(&before.frames).unwrap()[..]);
            assert_eq!(after.next_state[..ROBOT_STATE_DIM], before.next_state[..ROBOT_STATE_DIM]);
            assert_eq!(
                after.next_state[ROBOT_STATE_DIM..],
                encoder.encode(&before.next_frames).unwrap()[..]
            );
        }
        // Fitting and restating in one pass (each frame through the backbone once) gives the
        // states its own encoder's `restate` gives.
        let mut fitted_here = vec![crate::recording::Episode {
            summary: episode.summary.clone(),
            steps: recorded.clone(),
        }];
        let backbone = BackboneSource::Seeded { seed: POLICY_ENCODER_SEED };
        let own =
            PixelEncoder::fit_and_restate(backbone, &CameraName::ALL, SIZE_PX, 4, &mut fitted_here)
                .unwrap();
        let mut by_restate = recorded.clone();
        own.restate(&mut by_restate).unwrap();
        assert_eq!(fitted_here[0].steps, by_restate);
        // A step recorded without frames is named.
        let mut bare = recorded[..1].to_vec();
        bare[0].frames = Frames::default();
        let err = encoder.restate(&mut bare).unwrap_err().to_string();
        assert!(err.contains("episode 0 step 0") && err.contains("wrist"), "{err}");
    }

    #[test]
    fn a_saved_encoder_loads_to_the_same_features_and_a_bad_file_is_named() {
        let config = Config::default();
        let encoder = fitted(&config);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(ENCODER_FILE);
        encoder.save(&path).unwrap();
        let loaded = PixelEncoder::load(&path).unwrap();
        let (mut env, _) = SimEnv::with_expert(&config).unwrap();
        env.attach_cameras(&CameraName::ALL, SIZE_PX).unwrap();
        let frames = env.reset(5).unwrap().frames;
        assert_eq!(encoder.encode(&frames).unwrap(), loaded.encode(&frames).unwrap());
        // A projection that does not fit the backbone is refused, naming the file.
        let mut spec = encoder.spec.clone();
        let ImageFeatures::Components { projections, .. } = &mut spec.features else {
            panic!("fitted components")
        };
        projections[0].channels = 7;
        std::fs::write(&path, serde_json::to_string(&spec).unwrap()).unwrap();
        let err = PixelEncoder::load(&path).unwrap_err().to_string();
        assert!(err.contains(ENCODER_FILE) && err.contains("projections"), "{err}");
        // Frames without a camera the encoder reads are an error naming it.
        let wrist_only: Frames = frames
            .iter()
            .filter(|(c, _)| *c == CameraName::Wrist)
            .cloned()
            .collect::<Vec<_>>()
            .into();
        assert!(encoder.encode(&wrist_only).unwrap_err().to_string().contains("side"));
    }
}
