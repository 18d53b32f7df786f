//! Pretrained encoder weights from files: PyTorch state dicts (`.pth` / `.pt`, as torchvision
//! publishes `resnet18`) and safetensors (`.safetensors`), in torchvision's naming and OIHW
//! layout. HIL-SERL's Flax ResNet-10 parameters (HWIO kernels, GroupNorm, Flax's module names)
//! become such a file through `assets/weights/convert_hil_serl_resnet10.py` and load into the
//! [`ResNetLayout::HilSerl`] network.
//!
//! burn's store API reads both; the PyTorch-to-burn adapter renames the normalisation layers'
//! `weight` / `bias` to `gamma` / `beta`, and one remap turns torchvision's `downsample.0` /
//! `downsample.1` into this crate's `downsample.conv` / `downsample.bn`. Tensors the backbone
//! does not use (`fc.*`, `num_batches_tracked`) are ignored; a tensor the backbone needs that is
//! missing or of another shape refuses the file, naming the tensor as the file spells it, and
//! so does a layout mismatch (BatchNorm statistics in a file read as GroupNorm, or none where
//! BatchNorm needs them), which would otherwise load as a different function.

use std::path::{Path, PathBuf};

use burn::store::{
    ApplyError, ApplyResult, ModuleSnapshot, PyTorchToBurnAdapter, PytorchStore, SafetensorsStore,
};
use burn::tensor::Device;

use super::resnet::{ResNet, ResNetConfig, ResNetLayout};

#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("encoder weights {path}: unknown file type (expected .pth, .pt or .safetensors)")]
    UnknownFormat { path: PathBuf },
    #[error("encoder weights {path}: cannot read: {message}")]
    Read { path: PathBuf, message: String },
    #[error("encoder weights {path}: tensor `{tensor}` is missing (and {more} more){hint}")]
    Missing { path: PathBuf, tensor: String, more: usize, hint: &'static str },
    #[error(
        "encoder weights {path}: tensor `{tensor}` is BatchNorm's running statistic, but the network is read in HIL-SERL's GroupNorm layout (vision.policy_encoder_layout = \"hil_serl\"); a torchvision-layout file needs \"torchvision\""
    )]
    BatchNormInGroupNormLayout { path: PathBuf, tensor: String },
    #[error(
        "encoder weights {path}: tensor `{tensor}` has shape {found:?}, the network needs {expected:?}"
    )]
    Shape { path: PathBuf, tensor: String, expected: Vec<usize>, found: Vec<usize> },
    #[error("encoder weights {path}: tensor `{tensor}`: {message}")]
    Tensor { path: PathBuf, tensor: String, message: String },
}

/// The file formats read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightsFormat {
    Pytorch,
    Safetensors,
}

impl WeightsFormat {
    pub fn of(path: &Path) -> Result<Self, WeightsError> {
        match path.extension().and_then(|e| e.to_str()) {
            Some("pth" | "pt") => Ok(Self::Pytorch),
            Some("safetensors") => Ok(Self::Safetensors),
            _ => Err(WeightsError::UnknownFormat { path: path.to_path_buf() }),
        }
    }
}

/// torchvision's shortcut names -> this crate's (regex, replacement).
const REMAP: [(&str, &str); 2] = [
    (r"^(.*)\.downsample\.0\.(.*)$", "$1.downsample.conv.$2"),
    (r"^(.*)\.downsample\.1\.(.*)$", "$1.downsample.bn.$2"),
];

/// A module path as torchvision's file spells it (for error messages): no enum variant
/// segments (`bn1.Batch.gamma` is `bn1.weight`).
fn torchvision_name(path: &str) -> String {
    let path = path.replace(".Batch.", ".").replace(".Group.", ".");
    path.replace(".downsample.conv.", ".downsample.0.")
        .replace(".downsample.bn.", ".downsample.1.")
        .replace(".gamma", ".weight")
        .replace(".beta", ".bias")
}

/// A `config`-shaped ResNet with the file's weights (BatchNorm as stored, eval mode when run
/// off an autodiff device; GroupNorm in `config.layout`'s HIL-SERL layout).
pub fn load_resnet(
    config: ResNetConfig,
    path: &Path,
    device: &Device,
) -> Result<ResNet, WeightsError> {
    let read_error = |message: String| WeightsError::Read { path: path.to_path_buf(), message };
    if !path.is_file() {
        return Err(read_error("no such file".into()));
    }
    let mut net = config.init(device);
    let result = match WeightsFormat::of(path)? {
        WeightsFormat::Pytorch => {
            let mut store = PytorchStore::from_file(path).validate(false).allow_partial(true);
            for (from, to) in REMAP {
                store = store.with_key_remapping(from, to);
            }
            net.load_from(&mut store).map_err(|e| read_error(e.to_string()))?
        }
        WeightsFormat::Safetensors => {
            let mut store = SafetensorsStore::from_file(path)
                .with_from_adapter(PyTorchToBurnAdapter)
                .skip_enum_variants(true)
                .validate(false)
                .allow_partial(true);
            for (from, to) in REMAP {
                store = store.with_key_remapping(from, to);
            }
            net.load_from(&mut store).map_err(|e| read_error(e.to_string()))?
        }
    };
    check(&result, path, config.layout)?;
    Ok(net)
}

/// Refuses a load that left a tensor unset, met one it could not use, or read a file of the
/// other layout.
fn check(result: &ApplyResult, path: &Path, layout: ResNetLayout) -> Result<(), WeightsError> {
    if layout == ResNetLayout::HilSerl
        && let Some(tensor) = result
            .unused
            .iter()
            .find(|t| t.ends_with(".running_mean") || t.ends_with(".running_var"))
    {
        return Err(WeightsError::BatchNormInGroupNormLayout {
            path: path.to_path_buf(),
            tensor: tensor.clone(),
        });
    }
    if let Some(error) = result.errors.first() {
        return Err(match error {
            ApplyError::ShapeMismatch { path: tensor, expected, found } => WeightsError::Shape {
                path: path.to_path_buf(),
                tensor: torchvision_name(tensor),
                expected: expected.to_vec(),
                found: found.to_vec(),
            },
            other => WeightsError::Tensor {
                path: path.to_path_buf(),
                tensor: error_path(other),
                message: other.to_string(),
            },
        });
    }
    if let Some((tensor, _)) = result.missing.first() {
        let statistics_missing = result
            .missing
            .iter()
            .all(|(t, _)| t.ends_with("running_mean") || t.ends_with("running_var"));
        let hint = if layout == ResNetLayout::Torchvision && statistics_missing {
            "; only BatchNorm's running statistics are missing: a GroupNorm file (HIL-SERL's converted ResNet-10) needs vision.policy_encoder_layout = \"hil_serl\""
        } else {
            ""
        };
        return Err(WeightsError::Missing {
            path: path.to_path_buf(),
            tensor: torchvision_name(tensor),
            more: result.missing.len() - 1,
            hint,
        });
    }
    Ok(())
}

fn error_path(error: &ApplyError) -> String {
    match error {
        ApplyError::ShapeMismatch { path, .. }
        | ApplyError::DTypeMismatch { path, .. }
        | ApplyError::AdapterError { path, .. }
        | ApplyError::LoadError { path, .. } => torchvision_name(path),
        #[allow(unreachable_patterns, reason = "burn may add variants")]
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torchvision_names_round_trip_the_remap() {
        assert_eq!(
            torchvision_name("layer2.0.downsample.conv.weight"),
            "layer2.0.downsample.0.weight"
        );
        assert_eq!(
            torchvision_name("layer2.0.downsample.bn.gamma"),
            "layer2.0.downsample.1.weight"
        );
        assert_eq!(torchvision_name("bn1.beta"), "bn1.bias");
        assert_eq!(torchvision_name("layer1.1.bn2.running_var"), "layer1.1.bn2.running_var");
        assert_eq!(
            torchvision_name("layer2.0.downsample.bn.Group.beta"),
            "layer2.0.downsample.1.bias"
        );
    }

    #[test]
    fn formats_come_from_the_extension() {
        assert_eq!(
            WeightsFormat::of(Path::new("a/resnet18-f37072fd.pth")).unwrap(),
            WeightsFormat::Pytorch
        );
        assert_eq!(WeightsFormat::of(Path::new("r.pt")).unwrap(), WeightsFormat::Pytorch);
        assert_eq!(
            WeightsFormat::of(Path::new("r10.safetensors")).unwrap(),
            WeightsFormat::Safetensors
        );
        assert!(matches!(
            WeightsFormat::of(Path::new("r.onnx")),
            Err(WeightsError::UnknownFormat { .. })
        ));
    }
}
