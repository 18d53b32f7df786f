//! Vision: the frozen image encoders of the pixel pipeline and their weights.
//!
//! - [`resnet`]: ResNet-10 (HIL-SERL's policy encoder) and ResNet-18 (the paper's progress
//!   model encoder) in torchvision's layout or HIL-SERL's (GroupNorm), BatchNorm folded away for frozen use;
//! - [`inference`]: the same frozen network run channels-last with one gemm per convolution,
//!   what the actor runs on each frame (faster than burn's convolutions on the CPU);
//! - [`weights`]: loading torchvision `.pth` state dicts and safetensors files into them;
//! - [`keypoints`]: spatial-softmax keypoints over the backbone's stage-2 map, trained as a
//!   spatial autoencoder on frames alone (the default image features);
//! - [`pretrain`]: `pact encoder pretrain`: the keypoint heads trained once on simulated
//!   frames of every task, saved as safetensors, cached;
//! - [`projection`]: a frozen principal-component reduction of the feature map's channels,
//!   fitted on demonstration frames (what makes the heads and the replay affordable on a CPU);
//! - [`observation`]: the policy's pixel observations: the fitted frozen encoder from frames to
//!   the state vector's image part, and the env wrapper that adds them to every observation;

pub mod inference;
pub mod keypoints;
pub mod observation;
pub mod pretrain;
pub mod projection;
pub mod resnet;
pub mod weights;

use serde::{Deserialize, Serialize};

use crate::camera::CameraName;
use crate::recording::images::FrameRecording;

/// The seed of the pixel progress model's frozen ResNet-18 when no weights are given
/// (torchvision's initialisation, seeded): the same network every time it is built.
pub const PIXEL_ENCODER_SEED: u64 = 18;

/// What the learned models observe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObservationMode {
    /// The privileged state vector (the task's geometry): fast, simulation only.
    #[default]
    State,
    /// Camera frames and proprioception only, as the paper: the policy, the critics and the
    /// grasp critic see the robot's own state and the frozen ResNet-10's projected feature
    /// maps ([`observation`]); the progress model the ResNet-18 residuals of Eq. 2.
    Pixels,
}

impl std::fmt::Display for ObservationMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ObservationMode::State => "state",
            ObservationMode::Pixels => "pixels",
        })
    }
}

/// What the policy encoder makes of each camera's feature map (`vision.policy_features`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyFeatures {
    /// Spatial-softmax keypoints over the stage-2 map, pretrained self-supervised
    /// ([`keypoints`], [`pretrain`]): 2 x `keypoints.keypoints` values per camera.
    #[default]
    Keypoints,
    /// The last map's channels projected onto `policy_components` principal components fitted
    /// on the run's demonstrations, at every position ([`projection`]).
    Components,
}

/// Cameras and their frames (`[vision]` in a config file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionConfig {
    /// What the learned models observe (`--obs`).
    pub observations: ObservationMode,
    /// The views, in the order the encoders concatenate them (the paper's platform: a wrist
    /// and a side RealSense D435i).
    pub cameras: Vec<CameraName>,
    /// Square frame size, pixels (HIL-SERL's 128; the paper's 256 is selectable).
    pub image_size_px: u32,
    /// The real arm's capture devices (`[vision.devices]`); the simulation renders instead.
    pub devices: crate::camera::CameraDevices,
    /// Recordings keep every this many steps' frames as JPEG (0: none), when cameras are on.
    pub record_frames_every_steps: u32,
    /// JPEG quality of recorded frames, 1-100.
    pub jpeg_quality: u8,
    /// Keypoints (the default) or principal components.
    pub policy_features: PolicyFeatures,
    /// The keypoint heads' sizes and training (`[vision.keypoints]`).
    pub keypoints: keypoints::KeypointConfig,
    /// Where the keypoint heads' training frames come from (`[vision.pretrain]`).
    pub pretrain: pretrain::PretrainConfig,
    /// The pretrained encoders' cache; unset, `$PACT_CACHE_DIR`, else `$XDG_CACHE_HOME/pact`,
    /// else `~/.cache/pact`.
    #[serde(default)]
    pub encoder_cache_dir: Option<std::path::PathBuf>,
    /// With `policy_features = "components"`: principal components kept per camera of the policy encoder's 512 channels, at every
    /// position of its feature map ([`projection`]); the state vector's image part is
    /// cameras x components x positions long (2 x 16 x 16 = 512 at 128 px).
    pub policy_components: usize,
    /// A ResNet-10 state dict (`.pth` / `.safetensors`, torchvision's names) for the policy
    /// encoder; unset, the seeded torchvision initialisation (no pretrained weights are
    /// shipped).
    #[serde(default)]
    pub policy_encoder_weights: Option<std::path::PathBuf>,
    /// The layout of `policy_encoder_weights`: `torchvision` (BatchNorm) or `hil_serl`
    /// (HIL-SERL's GroupNorm ResNet-10, converted by `assets/weights/convert_hil_serl_resnet10.py`).
    pub policy_encoder_layout: resnet::ResNetLayout,
    /// A torchvision `resnet18` state dict (`.pth` / `.safetensors`, such as torchvision's
    /// public ImageNet weights) for the pixel progress model's encoder (Eq. 2's g_res); unset,
    /// the seeded torchvision initialisation.
    #[serde(default)]
    pub progress_encoder_weights: Option<std::path::PathBuf>,
}

impl Default for VisionConfig {
    /// `[vision]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "vision")
    }
}

impl VisionConfig {
    /// Checks the table's own rules; the error names the field.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.cameras.is_empty() {
            return Err(("vision.cameras", "must name at least one camera (wrist, side)".into()));
        }
        if let Some(camera) = self
            .cameras
            .iter()
            .enumerate()
            .find_map(|(i, c)| self.cameras[..i].contains(c).then_some(c))
        {
            return Err(("vision.cameras", format!("names `{}` twice", camera.as_str())));
        }
        if !(16..=1024).contains(&self.image_size_px) {
            return Err((
                "vision.image_size_px",
                format!("must be in [16, 1024] pixels, got {}", self.image_size_px),
            ));
        }
        if !(1..=512).contains(&self.policy_components) {
            return Err((
                "vision.policy_components",
                format!(
                    "must be in [1, 512] (the encoder's channels), got {}",
                    self.policy_components
                ),
            ));
        }
        let k = &self.keypoints;
        if !(1..=256).contains(&k.keypoints) {
            return Err((
                "vision.keypoints.keypoints",
                format!("must be in [1, 256], got {}", k.keypoints),
            ));
        }
        if !(1..=4096).contains(&k.hidden_dim) {
            return Err((
                "vision.keypoints.hidden_dim",
                format!("must be in [1, 4096], got {}", k.hidden_dim),
            ));
        }
        if k.target_size_px == 0 || !(self.image_size_px as usize).is_multiple_of(k.target_size_px)
        {
            return Err((
                "vision.keypoints.target_size_px",
                format!(
                    "must divide vision.image_size_px ({}), got {}",
                    self.image_size_px, k.target_size_px
                ),
            ));
        }
        if k.train_steps == 0 || k.batch_size == 0 {
            return Err((
                "vision.keypoints.train_steps",
                format!(
                    "train_steps and batch_size must be at least 1, got {} and {}",
                    k.train_steps, k.batch_size
                ),
            ));
        }
        if !(k.learning_rate > 0.0 && k.learning_rate <= 1.0) {
            return Err((
                "vision.keypoints.learning_rate",
                format!("must be in (0, 1], got {}", k.learning_rate),
            ));
        }
        let p = &self.pretrain;
        if p.tasks.is_empty() {
            return Err(("vision.pretrain.tasks", "must name at least one task".into()));
        }
        if p.demos_per_task + p.rollouts_per_task == 0 {
            return Err((
                "vision.pretrain.demos_per_task",
                "demos_per_task and rollouts_per_task cannot both be 0".into(),
            ));
        }
        if self.policy_encoder_layout != resnet::ResNetLayout::Torchvision
            && self.policy_encoder_weights.is_none()
        {
            return Err((
                "vision.policy_encoder_layout",
                format!(
                    "`{}` describes a weights file: set vision.policy_encoder_weights too (the seeded encoder is torchvision's)",
                    self.policy_encoder_layout.as_str()
                ),
            ));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err((
                "vision.jpeg_quality",
                format!("must be in [1, 100], got {}", self.jpeg_quality),
            ));
        }
        Ok(())
    }

    /// The policy encoder's backbone.
    pub fn policy_backbone(&self) -> observation::BackboneSource {
        match &self.policy_encoder_weights {
            Some(path) => observation::BackboneSource::Weights {
                path: path.clone(),
                layout: self.policy_encoder_layout,
            },
            None => observation::BackboneSource::Seeded { seed: observation::POLICY_ENCODER_SEED },
        }
    }

    /// The pixel progress model's backbone.
    pub fn progress_backbone(&self) -> observation::BackboneSource {
        match &self.progress_encoder_weights {
            Some(path) => observation::BackboneSource::Weights {
                path: path.clone(),
                layout: resnet::ResNetLayout::Torchvision,
            },
            None => observation::BackboneSource::Seeded { seed: PIXEL_ENCODER_SEED },
        }
    }

    /// The length of the state vector's image part in pixel mode.
    pub fn policy_feature_dim(&self) -> usize {
        match self.policy_features {
            PolicyFeatures::Keypoints => self.cameras.len() * 2 * self.keypoints.keypoints,
            PolicyFeatures::Components => {
                let map = resnet::ResNetConfig::RESNET10.output_size(self.image_size_px as usize);
                self.cameras.len() * self.policy_components * map * map
            }
        }
    }

    pub fn frame_recording(&self) -> FrameRecording {
        FrameRecording {
            every_steps: self.record_frames_every_steps,
            jpeg_quality: self.jpeg_quality,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_vision_tables_name_their_field() {
        assert!(VisionConfig::default().validate().is_ok());
        let cases = [
            (VisionConfig { cameras: vec![], ..Default::default() }, "vision.cameras"),
            (
                VisionConfig {
                    cameras: vec![CameraName::Side, CameraName::Side],
                    ..Default::default()
                },
                "vision.cameras",
            ),
            (VisionConfig { image_size_px: 8, ..Default::default() }, "vision.image_size_px"),
            (VisionConfig { jpeg_quality: 0, ..Default::default() }, "vision.jpeg_quality"),
            (
                VisionConfig {
                    policy_encoder_layout: resnet::ResNetLayout::HilSerl,
                    ..Default::default()
                },
                "vision.policy_encoder_layout",
            ),
            (
                VisionConfig { policy_components: 0, ..Default::default() },
                "vision.policy_components",
            ),
            (
                VisionConfig { policy_components: 513, ..Default::default() },
                "vision.policy_components",
            ),
            (
                VisionConfig {
                    keypoints: keypoints::KeypointConfig { keypoints: 0, ..Default::default() },
                    ..Default::default()
                },
                "vision.keypoints.keypoints",
            ),
            (
                VisionConfig {
                    keypoints: keypoints::KeypointConfig {
                        target_size_px: 48,
                        ..Default::default()
                    },
                    ..Default::default()
                },
                "vision.keypoints.target_size_px",
            ),
            (
                VisionConfig {
                    keypoints: keypoints::KeypointConfig {
                        learning_rate: 0.0,
                        ..Default::default()
                    },
                    ..Default::default()
                },
                "vision.keypoints.learning_rate",
            ),
            (
                VisionConfig {
                    pretrain: pretrain::PretrainConfig { tasks: vec![], ..Default::default() },
                    ..Default::default()
                },
                "vision.pretrain.tasks",
            ),
        ];
        for (config, field) in cases {
            assert_eq!(config.validate().unwrap_err().0, field);
        }
    }
}
