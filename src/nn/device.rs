//! Which burn backend the learner runs on. In burn 0.22 the backend is a runtime property of
//! the device, so the learner is generic over backends by taking a `Device`.
//!
//! burn-flex is always compiled in; burn-ndarray (deprecated in burn 0.22, slower here) and the
//! GPU backends are cargo features (`ndarray`, `wgpu`, `cuda`), so a default build neither
//! compiles them nor needs the GPUs' drivers. Every backend
//! is a variant here whether compiled or not, so `--backend cuda` on a build without the
//! feature is told which feature to build with, not that the word is unknown.

use std::any::Any;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

/// The learner's backends. The default is the one `cargo bench --bench learner` measured
/// faster on this project's update (burn-flex; burn-ndarray is deprecated in 0.22).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    #[default]
    Flex,
    /// burn-ndarray (cargo feature `ndarray`).
    NdArray,
    /// burn-wgpu: Vulkan on Linux, Metal on macOS, DirectX 12 on Windows (cargo feature `wgpu`).
    Wgpu,
    /// burn-cuda: NVIDIA GPUs through the CUDA driver (cargo feature `cuda`).
    Cuda,
}

/// Why a backend's device cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error(
        "backend {backend} is not compiled into this binary: build it with `cargo build --release --features {feature}`"
    )]
    NotCompiled { backend: Backend, feature: &'static str },
    #[error("backend {backend} has no usable device here: {reason}")]
    Unavailable { backend: Backend, reason: String },
}

impl Backend {
    pub const ALL: [Backend; 4] = [Backend::Flex, Backend::NdArray, Backend::Wgpu, Backend::Cuda];

    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Flex => "flex",
            Backend::NdArray => "ndarray",
            Backend::Wgpu => "wgpu",
            Backend::Cuda => "cuda",
        }
    }

    /// The cargo feature that compiles this backend in (`None`: always compiled).
    pub fn feature(self) -> Option<&'static str> {
        match self {
            Backend::Flex => None,
            Backend::NdArray => Some("ndarray"),
            Backend::Wgpu => Some("wgpu"),
            Backend::Cuda => Some("cuda"),
        }
    }

    pub fn is_compiled(self) -> bool {
        match self {
            Backend::Flex => true,
            Backend::NdArray => cfg!(feature = "ndarray"),
            Backend::Wgpu => cfg!(feature = "wgpu"),
            Backend::Cuda => cfg!(feature = "cuda"),
        }
    }

    /// Runs on the host's cores (no device memory: tensors read back without a transfer).
    pub fn is_cpu(self) -> bool {
        matches!(self, Backend::Flex | Backend::NdArray)
    }

    /// This backend's default device, checked by running one small op on it: a GPU backend
    /// without a driver or an adapter is refused here, with the reason, rather than panicking
    /// inside the learner thread on its first update. The first GPU call initialises the
    /// runtime (seconds on a GPU; Vulkan's software driver compiles shaders on the CPU).
    pub fn open(self) -> Result<Device, BackendError> {
        match self {
            Backend::Flex => Ok(cpu()),
            Backend::NdArray => {
                #[cfg(feature = "ndarray")]
                #[allow(deprecated)]
                return Ok(Device::ndarray());
                #[cfg(not(feature = "ndarray"))]
                return Err(BackendError::NotCompiled { backend: self, feature: "ndarray" });
            }
            Backend::Wgpu => {
                #[cfg(feature = "wgpu")]
                return open_wgpu().and_then(|device| checked(self, device));
                #[cfg(not(feature = "wgpu"))]
                return Err(BackendError::NotCompiled { backend: self, feature: "wgpu" });
            }
            Backend::Cuda => {
                #[cfg(feature = "cuda")]
                return checked(self, Device::cuda(burn::tensor::DeviceIndex::Default));
                #[cfg(not(feature = "cuda"))]
                return Err(BackendError::NotCompiled { backend: self, feature: "cuda" });
            }
        }
    }

    /// The backend `device` belongs to (autodiff or not).
    pub fn of(device: &Device) -> Option<Self> {
        use burn::backend::DispatchDevice;
        match device.clone().without_autodiff().as_dispatch() {
            DispatchDevice::Flex(_) => Some(Backend::Flex),
            #[cfg(feature = "ndarray")]
            DispatchDevice::NdArray(_) => Some(Backend::NdArray),
            #[cfg(any(feature = "wgpu", feature = "cuda"))]
            DispatchDevice::Cube(cube) => match cube.runtime() {
                burn::backend::cubecl::RuntimeId::Wgpu => Some(Backend::Wgpu),
                burn::backend::cubecl::RuntimeId::Cuda => Some(Backend::Cuda),
                _ => None,
            },
            #[allow(unreachable_patterns)]
            _ => None,
        }
    }
}

/// The device for a log line: its backend, and on a GPU backend the adapter's own name
/// ("wgpu on NVIDIA H100 PCIe", "wgpu on llvmpipe (LLVM 15.0.6, 256 bits)").
pub fn describe(device: &Device) -> String {
    let backend = Backend::of(device).map_or("other", Backend::as_str);
    #[cfg(any(feature = "wgpu", feature = "cuda"))]
    if let Some(identity) = device.clone().without_autodiff().as_dispatch().identity() {
        return format!("{backend} on {}", identity.name);
    }
    backend.to_string()
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The CPU device of what no `--backend` chooses (progress models read back for a report,
/// tests): burn-flex.
pub fn cpu() -> Device {
    Device::flex()
}

/// The wgpu runtime on the default adapter, initialised once per process (burn refuses a
/// second initialisation; later calls get the same device or the same error). On Linux it is
/// pinned to Vulkan: left to choose, wgpu falls back to OpenGL where Vulkan has no driver, and
/// burn 0.22's matmul autotuning deadlocked there (measured: Mesa's software OpenGL, the first
/// progress-model step). Elsewhere (Metal, DirectX 12) wgpu picks.
#[cfg(feature = "wgpu")]
fn open_wgpu() -> Result<Device, BackendError> {
    use burn::tensor::wgpu::WgpuBackend;
    static WGPU: std::sync::OnceLock<Result<Device, String>> = std::sync::OnceLock::new();
    let api = if cfg!(target_os = "linux") { WgpuBackend::Vulkan } else { WgpuBackend::Auto };
    WGPU.get_or_init(|| Device::wgpu_options().graphics_api(api).init().map_err(|e| format!("{e} (graphics API {api:?}; on Linux a Vulkan driver: a GPU's, or Mesa's lavapipe, package mesa-vulkan-drivers)")))
        .clone()
        .map_err(|reason| BackendError::Unavailable { backend: Backend::Wgpu, reason })
}

/// `device` once a probe has run on it.
#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn checked(backend: Backend, device: Device) -> Result<Device, BackendError> {
    probe(&device).map_err(|reason| BackendError::Unavailable { backend, reason })?;
    Ok(device)
}

/// Sums [1, 2] on `device` and reads the result back; a panic inside the backend (no
/// driver, no adapter) becomes its message. The panic hook is silenced for the call (it is
/// process-wide: meant for start-up, before other threads run).
#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn probe(device: &Device) -> Result<(), String> {
    use burn::tensor::Tensor;
    use std::panic::{self, AssertUnwindSafe};
    let hook = panic::take_hook();
    panic::set_hook(Box::new(|_| {}));
    let result = panic::catch_unwind(AssertUnwindSafe(|| {
        Tensor::<1>::from_floats([1.0, 2.0], device).sum().into_scalar::<f32>()
    }));
    panic::set_hook(hook);
    match result {
        Ok(3.0) => Ok(()),
        Ok(sum) => Err(format!("a test sum of 1 and 2 gave {sum}")),
        Err(payload) => Err(panic_message(payload.as_ref())),
    }
}

#[cfg_attr(not(any(feature = "wgpu", feature = "cuda")), allow(dead_code))]
fn panic_message(payload: &(dyn Any + Send)) -> String {
    payload
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "the backend panicked while starting".into())
}

/// Sizes the process-wide rayon pool the CPU backends run their kernels on. At this model's
/// size (batch 256, width 256) two threads measured within 2% of one on the 2-core machine
/// (`cargo bench --bench learner`; earlier, before the fused layer, one was faster): the
/// per-op split gains little, and the second core is the actor's. Must run before the first
/// tensor op; later calls change nothing and return false.
pub fn set_compute_threads(threads: usize) -> bool {
    rayon::ThreadPoolBuilder::new().num_threads(threads.max(1)).build_global().is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_backends_open_and_are_recognised() {
        for backend in Backend::ALL.into_iter().filter(|b| b.is_cpu() && b.is_compiled()) {
            let device = backend.open().unwrap();
            assert_eq!(Backend::of(&device), Some(backend));
            assert_eq!(
                Backend::of(&device.clone().autodiff()),
                Some(backend),
                "autodiff wraps {backend}"
            );
            assert_eq!(describe(&device), backend.as_str());
        }
    }

    #[test]
    fn a_backend_not_compiled_in_names_its_feature() {
        for backend in Backend::ALL.into_iter().filter(|b| !b.is_compiled()) {
            let err = backend.open().unwrap_err().to_string();
            let feature = backend.feature().unwrap();
            assert!(err.contains(&format!("--features {feature}")), "{err}");
        }
    }

    #[test]
    fn a_panic_inside_a_backend_becomes_its_message() {
        assert_eq!(panic_message(&String::from("no adapter")), "no adapter");
        assert_eq!(panic_message(&"no driver"), "no driver");
        assert_eq!(panic_message(&7u8), "the backend panicked while starting");
    }
}
