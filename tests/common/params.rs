//! A module's parameters as one flat `f32` vector, in burn's visiting order: what the learner
//! tests compare across steps, backends and checkpoints. Shared by `tests/backends.rs`,
//! `tests/sac.rs` and `tests/training.rs` (included by path; not a test target itself).

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::Tensor;

/// Every float parameter of `module`, flattened and concatenated (converted to `f32` from
/// whatever float type the backend holds).
pub fn flatten<M: Module>(module: &M) -> Vec<f32> {
    let mut flat = Flatten::default();
    module.visit(&mut flat);
    flat.0
}

#[derive(Default)]
struct Flatten(Vec<f32>);

impl ModuleVisitor for Flatten {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.extend(
            param.val().into_data().convert::<f32>().try_to_vec::<f32>().expect("float parameter"),
        );
    }
}
