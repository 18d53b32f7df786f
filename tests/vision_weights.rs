//! Encoder weights: the fixtures made by tests/fixtures/vision/make_fixtures.py (PyTorch and
//! torchvision, run once by hand) load and reproduce PyTorch's feature maps; broken files are
//! refused with the tensor named; the full-size ResNet-18 matches torchvision's layout.

use std::collections::BTreeMap;
use std::path::PathBuf;

use burn::tensor::{Device, Tensor, TensorData, Tolerance};
use pact::vision::inference::CpuResNet;
use pact::vision::resnet::{ResNet, ResNetConfig, ResNetLayout};
use pact::vision::weights::{WeightsError, load_resnet};
use serde::Deserialize;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/vision").join(name)
}

#[derive(Deserialize)]
struct Output {
    shape: Vec<usize>,
    values: Vec<f32>,
}

#[derive(Deserialize)]
struct Reference {
    input: Input,
    widths: [usize; 4],
    outputs: BTreeMap<String, Output>,
}

#[derive(Deserialize)]
struct Input {
    shape: [usize; 4],
}

fn reference() -> Reference {
    serde_json::from_str(&std::fs::read_to_string(fixture("reference.json")).unwrap()).unwrap()
}

/// The script's input: x[i] = sin(0.37 i) + 0.5 cos(0.011 i), row-major.
fn reference_input(shape: [usize; 4], device: &Device) -> Tensor<4> {
    let n: usize = shape.iter().product();
    let values: Vec<f32> =
        (0..n).map(|i| ((0.37 * i as f64).sin() + 0.5 * (0.011 * i as f64).cos()) as f32).collect();
    Tensor::from_data(TensorData::new(values, shape), device)
}

fn check_against_pytorch(
    name: &str,
    file: &str,
    blocks_per_stage: [usize; 4],
    layout: ResNetLayout,
) {
    let device = Device::flex();
    let reference = reference();
    let config = ResNetConfig::new(blocks_per_stage, reference.widths).with_layout(layout);
    let net = load_resnet(config, &fixture(file), &device).unwrap_or_else(|e| panic!("{e}"));
    let expected = &reference.outputs[name];
    let expected = TensorData::new(expected.values.clone(), expected.shape.clone());
    let input = reference_input(reference.input.shape, &device);
    let with_batch_norm = net.forward(input.clone()).into_data();
    with_batch_norm.assert_approx_eq::<f32>(&expected, Tolerance::absolute(1e-4));
    let folded = net.to_frozen();
    folded
        .forward(input.clone())
        .into_data()
        .assert_approx_eq::<f32>(&expected, Tolerance::absolute(1e-4));
    // The actor's channels-last path, one image at a time.
    let fast = CpuResNet::new(&folded);
    let [batch, _, height, width] = reference.input.shape;
    let pixels = 3 * height * width;
    let input = input.into_data().try_into_vec::<f32>().unwrap();
    let mut values = Vec::new();
    for image in 0..batch {
        values.extend(
            fast.forward_chw(&input[image * pixels..(image + 1) * pixels], height, width).0,
        );
    }
    TensorData::new(values, expected.shape().to_vec())
        .assert_approx_eq::<f32>(&expected, Tolerance::absolute(1e-4));
}

#[test]
fn torchvision_state_dict_reproduces_pytorch() {
    check_against_pytorch(
        "resnet18_narrow",
        "resnet18_narrow.pth",
        [2, 2, 2, 2],
        ResNetLayout::Torchvision,
    );
}

#[test]
fn resnet10_safetensors_reproduces_pytorch() {
    check_against_pytorch(
        "resnet10_narrow",
        "resnet10_narrow.safetensors",
        [1, 1, 1, 1],
        ResNetLayout::Torchvision,
    );
}

/// HIL-SERL's Flax ResNet-10 (GroupNorm, "SAME" padding), converted by
/// assets/weights/convert_hil_serl_resnet10.py, computes the Flax network's function.
#[test]
fn hil_serl_resnet10_converted_from_flax_reproduces_its_function() {
    check_against_pytorch(
        "resnet10_hil_serl_narrow",
        "resnet10_hil_serl_narrow.safetensors",
        [1, 1, 1, 1],
        ResNetLayout::HilSerl,
    );
}

#[test]
fn a_file_read_in_the_wrong_layout_is_refused_with_the_fix() {
    let device = Device::flex();
    // A BatchNorm file read as GroupNorm would load (the scales fit) and compute another function.
    let err = load_resnet(
        narrow_resnet10().with_layout(ResNetLayout::HilSerl),
        &fixture("resnet10_narrow.safetensors"),
        &device,
    )
    .unwrap_err();
    assert!(
        matches!(&err, WeightsError::BatchNormInGroupNormLayout { tensor, .. } if tensor.ends_with("running_mean") || tensor.ends_with("running_var")),
        "{err}"
    );
    assert!(err.to_string().contains("torchvision"), "{err}");
    // A GroupNorm file read as BatchNorm lacks only the running statistics, and says so.
    let err =
        load_resnet(narrow_resnet10(), &fixture("resnet10_hil_serl_narrow.safetensors"), &device)
            .unwrap_err();
    assert!(
        matches!(&err, WeightsError::Missing { tensor, .. } if tensor.ends_with("running_mean") || tensor.ends_with("running_var")),
        "{err}"
    );
    assert!(err.to_string().contains("policy_encoder_layout = \"hil_serl\""), "{err}");
}

fn narrow_resnet10() -> ResNetConfig {
    ResNetConfig::new([1, 1, 1, 1], reference().widths)
}

#[test]
fn a_missing_tensor_is_named() {
    let err =
        load_resnet(narrow_resnet10(), &fixture("resnet10_missing.safetensors"), &Device::flex())
            .unwrap_err();
    assert!(
        matches!(&err, WeightsError::Missing { tensor, .. } if tensor == "layer3.0.conv2.weight"),
        "{err}"
    );
    assert!(err.to_string().contains("resnet10_missing.safetensors"), "{err}");
}

#[test]
fn a_misshaped_tensor_is_named_with_both_shapes() {
    let err =
        load_resnet(narrow_resnet10(), &fixture("resnet10_misshaped.safetensors"), &Device::flex())
            .unwrap_err();
    match &err {
        WeightsError::Shape { tensor, expected, found, .. } => {
            assert_eq!(tensor, "layer2.0.bn1.running_var");
            assert_eq!((expected.as_slice(), found.as_slice()), (&[8][..], &[9][..]));
        }
        other => panic!("expected a shape error, got {other}"),
    }
}

#[test]
fn a_file_for_another_network_is_refused() {
    // The ResNet-18 file has two blocks per stage: a ResNet-10 reads layer1.0 fine but a
    // wider network does not fit.
    let wider = ResNetConfig::new([2, 2, 2, 2], [8, 16, 32, 64]);
    let err = load_resnet(wider, &fixture("resnet18_narrow.pth"), &Device::flex()).unwrap_err();
    assert!(
        matches!(err, WeightsError::Shape { ref tensor, .. } if tensor == "conv1.weight" || tensor.starts_with("layer") || tensor.starts_with("bn1")),
        "{err}"
    );
}

#[test]
fn unreadable_and_unknown_files_are_refused() {
    let device = Device::flex();
    let err = load_resnet(narrow_resnet10(), &fixture("no-such.safetensors"), &device).unwrap_err();
    assert!(matches!(err, WeightsError::Read { .. }), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let garbage = dir.path().join("garbage.safetensors");
    std::fs::write(&garbage, b"not a safetensors file").unwrap();
    let err = load_resnet(narrow_resnet10(), &garbage, &device).unwrap_err();
    assert!(matches!(err, WeightsError::Read { .. }), "{err}");
    let garbage = dir.path().join("garbage.pth");
    std::fs::write(&garbage, b"PK not a zip").unwrap();
    assert!(load_resnet(narrow_resnet10(), &garbage, &device).is_err());
    let err =
        load_resnet(narrow_resnet10(), &dir.path().join("weights.onnx"), &device).unwrap_err();
    assert!(matches!(err, WeightsError::Read { .. } | WeightsError::UnknownFormat { .. }), "{err}");
}

/// The full-size ResNet-18 has exactly torchvision's tensors (names after the remap, shapes),
/// less the classifier and the BatchNorm counters the backbone does not use.
#[test]
fn full_resnet18_matches_torchvision_layout() {
    let keys: BTreeMap<String, Vec<usize>> =
        serde_json::from_str(&std::fs::read_to_string(fixture("resnet18_keys.json")).unwrap())
            .unwrap();
    let expected: BTreeMap<String, Vec<usize>> = keys
        .into_iter()
        .filter(|(k, _)| !k.starts_with("fc.") && !k.ends_with("num_batches_tracked"))
        .collect();
    let net: ResNet = ResNetConfig::RESNET18.init(&Device::flex());
    let mut ours = BTreeMap::new();
    collect_shapes(&net, &mut ours);
    assert_eq!(ours, expected);
}

fn collect_shapes(net: &ResNet, out: &mut BTreeMap<String, Vec<usize>>) {
    use burn::store::ModuleSnapshot;
    for snapshot in net.collect(None, None, true) {
        let name = snapshot
            .name
            .replace(".downsample.conv.", ".downsample.0.")
            .replace(".downsample.bn.", ".downsample.1.")
            .replace(".gamma", ".weight")
            .replace(".beta", ".bias");
        out.insert(name, snapshot.shape.to_vec());
    }
}
