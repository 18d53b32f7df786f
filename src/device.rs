//! Which burn backend the learner runs on. In burn 0.22 the backend is a runtime property of
//! the device, so the learner is generic over backends by taking a `Device`.

use serde::{Deserialize, Serialize};

/// The CPU backends compiled in. The default is the one `cargo bench --bench learner`
/// measured faster on this project's update (burn-flex; burn-ndarray is deprecated in 0.22).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    #[default]
    Flex,
    NdArray,
}

impl Backend {
    pub fn device(self) -> burn::tensor::Device {
        match self {
            Backend::Flex => burn::tensor::Device::flex(),
            #[allow(deprecated)]
            Backend::NdArray => burn::tensor::Device::ndarray(),
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Flex => "flex",
            Backend::NdArray => "ndarray",
        }
    }

    /// The compiled-in backend `device` belongs to.
    pub fn of(device: &burn::tensor::Device) -> Option<Self> {
        [Backend::Flex, Backend::NdArray].into_iter().find(|b| &b.device() == device)
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Sizes the process-wide rayon pool the CPU backends run their kernels on. At this model's
/// size (batch 256, width 256) two threads measured within 2% of one on the 2-core machine
/// (`cargo bench --bench learner`; earlier, before the fused layer, one was faster): the
/// per-op split gains little, and the second core is the actor's. Must run before the first
/// tensor op; later calls change nothing and return false.
pub fn set_compute_threads(threads: usize) -> bool {
    rayon::ThreadPoolBuilder::new().num_threads(threads.max(1)).build_global().is_ok()
}
