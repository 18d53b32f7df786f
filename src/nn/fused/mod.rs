//! One MLP layer, `tanh(LayerNorm(x W + b))`, as a fused op: the learner's hot path.
//!
//! Unfused, each layer is a matmul followed by about a dozen element-wise passes forward
//! (bias, mean, centring, variance, scaling, affine, and tanh, which burn-flex computes with
//! scalar libm) and twice that backward, each a fresh [batch, width] allocation; at the size of
//! this model (batch 256, width 256) those passes, not the matmuls, were most of an update. Fused,
//! the matmul stays burn's own op (its backward gives dx and dW, and only the ones the graph
//! needs), and everything after it is one row kernel forward and one backward
//! ([`kernels`]).
//!
//! It lives inside burn's API as a backend extension ([`FusedLayerOps`]): burn-flex runs the
//! kernels; on an autodiff device the op records its own backward step, which runs the
//! backward kernel. Any other backend (burn-ndarray, the GPU backends) takes the composed path,
//! the same function from burn's ops ([`layer_unfused`]); tests hold the two to each other in
//! values and in gradients.

pub mod kernels;

use std::borrow::Cow;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{
    Autodiff, Backend, Dispatch, DispatchDevice, Flex, TensorMetadata, backend_extension,
};
use burn::nn::{LayerNorm, Linear};
use burn::tensor::{DType, Tensor, TensorData};

/// LayerNorm's epsilon in every MLP layer (burn's and PyTorch's default).
pub const LAYER_NORM_EPSILON: f64 = 1e-5;

/// The fused op at the backend level: `y = tanh(LayerNorm(z + bias) * gamma + beta)` on
/// z = x W [rows, width], with bias, gamma and beta [width].
#[backend_extension(Flex, Autodiff)]
pub trait FusedLayerOps: Backend {
    fn bias_layer_norm_tanh(
        z: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f32,
    ) -> FloatTensor<Self>;
}

/// A Flex tensor's values as f32, row-major: borrowed when it is f32 and contiguous, else a
/// converted copy.
fn host_values(tensor: &FlexTensor) -> Cow<'_, [f32]> {
    match tensor.as_slice::<f32>() {
        Some(values) => Cow::Borrowed(values),
        None => Cow::Owned(f32_copy(tensor.clone())),
    }
}

/// The tensor's values converted to f32, row-major, in a fresh buffer.
fn f32_copy(tensor: FlexTensor) -> Vec<f32> {
    tensor.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 after conversion")
}

/// Runs `f` on the tensor's values (f32, row-major) in place, with its shape. No copy when the
/// tensor is f32, contiguous and unshared (a fresh matmul output, a consumed gradient);
/// otherwise on a converted copy, returned in the tensor's own dtype.
fn map_in_place<R>(
    mut tensor: FlexTensor,
    f: impl FnOnce(&mut [f32], &[usize]) -> R,
) -> (FlexTensor, R) {
    let shape = tensor.shape().to_vec();
    let count: usize = shape.iter().product();
    let contiguous = tensor.layout().contiguous_offsets() == Some((0, count));
    if tensor.dtype() == DType::F32
        && contiguous
        && let Some(values) = tensor.try_storage_mut::<f32>().filter(|v| v.len() == count)
    {
        let out = f(values, &shape);
        return (tensor, out);
    }
    let dtype = tensor.dtype();
    let mut values = f32_copy(tensor);
    let out = f(&mut values, &shape);
    (from_host(values, shape, dtype), out)
}

/// A Flex tensor of `dtype` from f32 values.
fn from_host(values: Vec<f32>, shape: Vec<usize>, dtype: DType) -> FlexTensor {
    let data = TensorData::new(values, shape);
    FlexTensor::from_data(if dtype == DType::F32 { data } else { data.convert_dtype(dtype) })
}

/// (rows, width) of a [rows, width] tensor.
fn rows_and_width(shape: &[usize]) -> (usize, usize) {
    match shape {
        [rows, width] => (*rows, *width),
        other => panic!("fused layer: expected a [rows, width] tensor, got shape {other:?}"),
    }
}

/// What a training forward keeps for the backward pass: xhat [rows * width] and rstd [rows].
type Saved = Option<(Vec<f32>, Vec<f32>)>;

/// The kernels' forward, z -> y in place; with `train`, also xhat and rstd for the backward
/// pass.
fn forward_on_host(
    z: FlexTensor,
    bias: &FlexTensor,
    gamma: &FlexTensor,
    beta: &FlexTensor,
    epsilon: f32,
    train: bool,
) -> (FlexTensor, Saved) {
    let (bias, gamma, beta) = (host_values(bias), host_values(gamma), host_values(beta));
    map_in_place(z, |values, shape| {
        let (rows, width) = rows_and_width(shape);
        let mut saved = train.then(|| (vec![0.0; rows * width], vec![0.0; rows]));
        let affine = kernels::Affine { bias: &bias, gamma: &gamma, beta: &beta, epsilon };
        kernels::forward(
            values,
            affine,
            saved.as_mut().map(|(x, r)| (x.as_mut_slice(), r.as_mut_slice())),
        );
        saved
    })
}

impl FusedLayerOps for Flex {
    fn bias_layer_norm_tanh(
        z: FlexTensor,
        bias: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        epsilon: f32,
    ) -> FlexTensor {
        forward_on_host(z, &bias, &gamma, &beta, epsilon, false).0
    }
}

/// What the backward step keeps: y and gamma (shared with the graph), xhat and rstd.
#[derive(Debug, Clone)]
struct LayerState {
    y: FlexTensor,
    gamma: FlexTensor,
    xhat: Vec<f32>,
    rstd: Vec<f32>,
}

#[derive(Debug)]
struct BiasLayerNormTanhBackward;

impl Backward<Flex, 4> for BiasLayerNormTanhBackward {
    type State = LayerState;

    fn backward(
        self,
        ops: Ops<Self::State, 4>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let LayerState { y, gamma, xhat, rstd } = ops.state;
        let gamma = host_values(&gamma);
        let (dz, params) = map_in_place(grads.consume::<Flex>(&ops.node), |dy, _| {
            kernels::backward(dy, &host_values(&y), &xhat, &rstd, &gamma)
        });
        let [z_node, bias_node, gamma_node, beta_node] = ops.parents;
        if let Some(node) = z_node {
            grads.register::<Flex>(node.id, dz);
        }
        for (node, values) in
            [(bias_node, params.bias), (gamma_node, params.gamma), (beta_node, params.beta)]
        {
            if let Some(node) = node {
                grads.register::<Flex>(node.id, from_host(values, vec![gamma.len()], y.dtype()));
            }
        }
    }
}

impl<C: CheckpointStrategy> FusedLayerOps for Autodiff<Flex, C> {
    fn bias_layer_norm_tanh(
        z: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f32,
    ) -> FloatTensor<Self> {
        let (z, z_node) = z.into_parts();
        let (bias, bias_node) = bias.into_parts();
        let (gamma, gamma_node) = gamma.into_parts();
        let (beta, beta_node) = beta.into_parts();
        match BiasLayerNormTanhBackward
            .prepare::<C>([z_node, bias_node, gamma_node, beta_node])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (y, saved) = forward_on_host(z, &bias, &gamma, &beta, epsilon, true);
                let (xhat, rstd) = saved.expect("training forward saves xhat and rstd");
                prep.finish(LayerState { y: y.clone(), gamma, xhat, rstd }, y)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(forward_on_host(z, &bias, &gamma, &beta, epsilon, false).0)
            }
        }
    }
}

/// Whether tensors on `device` run the fused kernels (burn-flex, with or without autodiff).
pub fn is_fused(device: &burn::tensor::Device) -> bool {
    matches!(device.clone().without_autodiff().as_dispatch(), DispatchDevice::Flex(_))
}

/// `tanh(LayerNorm(x W + b))`: one MLP layer, fused where the backend has the kernels. `norm`
/// is built with [`LAYER_NORM_EPSILON`] (burn keeps a LayerNorm's epsilon private, so the fused
/// path takes it from here; `networks::Mlp` builds every layer that way).
pub fn layer(x: Tensor<2>, linear: &Linear, norm: &LayerNorm) -> Tensor<2> {
    let (Some(bias), Some(beta), true) = (&linear.bias, &norm.beta, is_fused(&x.device())) else {
        return layer_unfused(x, linear, norm);
    };
    let z = x.matmul(linear.weight.val());
    let y = <Dispatch as FusedLayerOps>::bias_layer_norm_tanh(
        z.into_dispatch(),
        bias.val().into_dispatch(),
        norm.gamma.val().into_dispatch(),
        beta.val().into_dispatch(),
        LAYER_NORM_EPSILON as f32,
    );
    Tensor::from_dispatch(y)
}

/// The same layer from burn's ops: any backend, and the reference the fused op is tested against.
pub fn layer_unfused(x: Tensor<2>, linear: &Linear, norm: &LayerNorm) -> Tensor<2> {
    crate::nn::tanh(norm.forward(linear.forward(x)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::{Module, Param};
    use burn::nn::{LayerNormConfig, LinearConfig};
    use burn::tensor::Device;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    fn random(shape: [usize; 2], rng: &mut StdRng, device: &Device) -> Tensor<2> {
        let values: Vec<f32> =
            (0..shape[0] * shape[1]).map(|_| rng.random_range(-1.5..1.5)).collect();
        Tensor::from_data(TensorData::new(values, shape), device)
    }

    /// A layer with random (not identity) LayerNorm parameters, so gamma and beta matter.
    fn layer_parts(
        d_in: usize,
        width: usize,
        rng: &mut StdRng,
        device: &Device,
    ) -> (Linear, LayerNorm) {
        let mut linear = LinearConfig::new(d_in, width).init(device);
        linear.weight = Param::from_tensor(random([d_in, width], rng, device));
        linear.bias = Some(Param::from_tensor(random([1, width], rng, device).reshape([width])));
        let mut norm = LayerNormConfig::new(width).with_epsilon(LAYER_NORM_EPSILON).init(device);
        norm.gamma = Param::from_tensor(random([1, width], rng, device).reshape([width]));
        norm.beta = Some(Param::from_tensor(random([1, width], rng, device).reshape([width])));
        (linear, norm)
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
    }

    fn assert_close(a: &[f32], b: &[f32], tol: f32, what: &str) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(worst < tol, "{what}: max difference {worst}");
    }

    /// In place only when nobody else sees the buffer: a shared tensor keeps its values.
    #[test]
    fn map_in_place_never_writes_through_a_shared_buffer() {
        let data = || TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0], [2, 2]);
        let add_one = |v: &mut [f32], shape: &[usize]| {
            assert_eq!(shape, [2, 2]);
            v.iter_mut().for_each(|x| *x += 1.0);
        };
        let shared = FlexTensor::from_data(data());
        let (mapped, ()) = map_in_place(shared.clone(), add_one);
        assert_eq!(shared.into_data().try_to_vec::<f32>().unwrap(), [1.0, 2.0, 3.0, 4.0]);
        assert_eq!(mapped.into_data().try_to_vec::<f32>().unwrap(), [2.0, 3.0, 4.0, 5.0]);
        // A transposed view is not row-major: mapped on a contiguous copy, in its own order.
        let transposed = FlexTensor::from_data(data()).transpose(0, 1);
        let (mapped, ()) = map_in_place(transposed, add_one);
        assert_eq!(mapped.into_data().try_to_vec::<f32>().unwrap(), [2.0, 4.0, 3.0, 5.0]);
    }

    #[test]
    fn fused_runs_on_flex_only() {
        assert!(is_fused(&Device::flex()));
        assert!(is_fused(&Device::flex().autodiff()));
        // The other CPU backend, where compiled in (the GPU ones: tests/backends.rs).
        #[cfg(feature = "ndarray")]
        #[allow(deprecated)]
        {
            assert!(!is_fused(&Device::ndarray()));
        }
    }

    /// Values and every gradient (x, W, b, gamma, beta) of sum(c * layer(x)) agree between the
    /// fused op and burn's composed ops. Width 37 exercises the kernels' lane tails.
    #[test]
    fn fused_layer_matches_the_composed_ops_in_values_and_gradients() {
        let device = Device::flex().autodiff();
        let mut rng = StdRng::seed_from_u64(7);
        let (linear, norm) = layer_parts(11, 37, &mut rng, &device);
        let x = random([9, 11], &mut rng, &device.clone().without_autodiff());
        let c = random([9, 37], &mut rng, &device.clone().without_autodiff());
        let run = |f: fn(Tensor<2>, &Linear, &LayerNorm) -> Tensor<2>| {
            let x = Tensor::from_inner(x.clone()).require_grad();
            let y = f(x.clone(), &linear, &norm);
            let mut grads = (y.clone() * c.clone()).sum().backward();
            let mut out = vec![values(y.inner())];
            out.push(values(x.grad_remove(&mut grads).unwrap()));
            out.push(values(linear.weight.val().grad_remove(&mut grads).unwrap()));
            out.push(values(linear.bias.as_ref().unwrap().val().grad_remove(&mut grads).unwrap()));
            out.push(values(norm.gamma.val().grad_remove(&mut grads).unwrap()));
            out.push(values(norm.beta.as_ref().unwrap().val().grad_remove(&mut grads).unwrap()));
            out
        };
        let fused = run(layer);
        let composed = run(layer_unfused);
        for (what, (a, b)) in
            ["y", "dx", "dW", "db", "dgamma", "dbeta"].iter().zip(fused.iter().zip(&composed))
        {
            assert_close(a, b, 2e-5 * (1.0 + b.iter().fold(0.0f32, |m, v| m.max(v.abs()))), what);
        }
    }

    /// The actor's loss runs through frozen critics: parameters untracked, only the input
    /// tracked. The op must then give dx alone, equal to the composed ops'.
    #[test]
    fn frozen_parameters_pass_the_gradient_to_the_input_only() {
        let device = Device::flex().autodiff();
        let mut rng = StdRng::seed_from_u64(3);
        let (linear, norm) = layer_parts(5, 16, &mut rng, &device);
        let (linear, norm) = (linear.valid(), norm.valid());
        let x = random([4, 5], &mut rng, &device.clone().without_autodiff());
        let run = |f: fn(Tensor<2>, &Linear, &LayerNorm) -> Tensor<2>| {
            let x = Tensor::from_inner(x.clone()).require_grad();
            let y = f(x.clone(), &linear, &norm);
            let mut grads = y.powf_scalar(2.0).sum().backward();
            values(x.grad_remove(&mut grads).unwrap())
        };
        assert_close(&run(layer), &run(layer_unfused), 1e-5, "dx");
    }

    #[test]
    fn inference_on_the_plain_device_matches_the_composed_ops() {
        let device = Device::flex();
        let mut rng = StdRng::seed_from_u64(5);
        let (linear, norm) = layer_parts(8, 256, &mut rng, &device);
        let x = random([32, 8], &mut rng, &device);
        assert_close(
            &values(layer(x.clone(), &linear, &norm)),
            &values(layer_unfused(x, &linear, &norm)),
            2e-6,
            "y",
        );
    }
}
