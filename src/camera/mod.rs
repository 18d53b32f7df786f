//! Cameras: the wrist and side views the paper's policy sees (two RealSense D435i on the real
//! platform), as RGB frames.
//!
//! - [`Frame`]: one RGB image, row-major, top row first, 3 bytes per pixel;
//! - [`convert`]: the pure conversions between what a device delivers and what the encoders
//!   take (YUYV to RGB, centre crop, resize), tested on constructed frames;
//! - `sim` (feature `render`): MuJoCo's offscreen renderer on the env's thread (its OpenGL
//!   context is neither `Send` nor `Sync`), one renderer switching between the model's
//!   cameras.
//!
//! - `v4l2` (Linux): a V4L2 capture device (the D435i's colour stream is UVC),
//!   YUYV through memory-mapped buffers, the newest frame per capture.
//!
//! The [`Camera`] trait is what a real camera offers; the real arm's env captures from one per
//! view ([`CameraDevices`] names them) at every observation. Nothing here has been run against
//! hardware.

pub mod convert;
#[cfg(feature = "render")]
pub mod sim;
#[cfg(target_os = "linux")]
pub mod v4l2;

use serde::{Deserialize, Serialize};

/// The two views, as named in the MJCF (`assets/a1x.xml`) and in recordings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraName {
    /// On the gripper, looking along the tool between the fingers.
    Wrist,
    /// Beside the table, looking at the workspace.
    Side,
}

impl CameraName {
    pub const ALL: [CameraName; 2] = [CameraName::Wrist, CameraName::Side];

    pub fn as_str(self) -> &'static str {
        match self {
            CameraName::Wrist => "wrist",
            CameraName::Side => "side",
        }
    }
}

/// One RGB image: `rgb.len() == 3 * width * height`, rows top to bottom.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Frame {
    /// A frame from its bytes, checking the size.
    pub fn new(width: u32, height: u32, rgb: Vec<u8>) -> Result<Self, CameraError> {
        let expected = 3 * width as usize * height as usize;
        if rgb.len() != expected || width == 0 || height == 0 {
            return Err(CameraError::Size { width, height, bytes: rgb.len(), expected });
        }
        Ok(Self { width, height, rgb })
    }

    /// The pixel at column `x`, row `y`.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Writes the frame as a PNG file.
    pub fn save_png(&self, path: &std::path::Path) -> Result<(), CameraError> {
        image::save_buffer(path, &self.rgb, self.width, self.height, image::ExtendedColorType::Rgb8)
            .map_err(|e| CameraError::Write { path: path.to_path_buf(), detail: e.to_string() })
    }
}

/// A source of frames: a real camera. (The simulation's cameras render from the env's data
/// instead: see `sim`.)
pub trait Camera {
    fn name(&self) -> CameraName;
    /// The latest frame, converted to RGB.
    fn capture(&mut self) -> Result<Frame, CameraError>;
}

/// The real arm's capture devices (`[vision.devices]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraDevices {
    /// The wrist camera's V4L2 device (`/dev/videoN`).
    #[serde(default)]
    pub wrist: Option<std::path::PathBuf>,
    /// The side camera's V4L2 device.
    #[serde(default)]
    pub side: Option<std::path::PathBuf>,
    /// The size the devices are asked to stream (the driver may round it); frames are then
    /// centre-cropped to a square and resized to `vision.image_size_px`.
    pub capture_width_px: u32,
    pub capture_height_px: u32,
}

impl Default for CameraDevices {
    /// `[vision.devices]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "vision.devices")
    }
}

impl CameraDevices {
    pub fn path(&self, camera: CameraName) -> Option<&std::path::Path> {
        match camera {
            CameraName::Wrist => self.wrist.as_deref(),
            CameraName::Side => self.side.as_deref(),
        }
    }

    /// Opens `camera`'s device.
    #[cfg(target_os = "linux")]
    pub fn open(&self, camera: CameraName) -> Result<Box<dyn Camera + Send>, CameraError> {
        let path = self.path(camera).ok_or(CameraError::NoDevice { camera: camera.as_str() })?;
        Ok(Box::new(v4l2::V4l2Camera::open(
            camera,
            path,
            self.capture_width_px,
            self.capture_height_px,
        )?))
    }

    #[cfg(not(target_os = "linux"))]
    pub fn open(&self, camera: CameraName) -> Result<Box<dyn Camera + Send>, CameraError> {
        Err(CameraError::NoV4l2 { camera: camera.as_str() })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    #[error("camera {camera} ({path}): {detail}")]
    Device { camera: &'static str, path: std::path::PathBuf, detail: String },
    #[error("camera {camera}: no device named (set vision.devices.{camera} to its /dev/videoN)")]
    NoDevice { camera: &'static str },
    #[error("camera {camera}: real cameras are V4L2 devices, which only Linux has")]
    NoV4l2 { camera: &'static str },
    #[error("a {width} x {height} RGB frame needs {expected} bytes, got {bytes}")]
    Size { width: u32, height: u32, bytes: usize, expected: usize },
    #[error("camera {camera}: not in the model (the MJCF names its cameras `wrist` and `side`)")]
    NotInModel { camera: &'static str },
    #[error(
        "camera {camera}: {size} x {size} is larger than the model's offscreen buffer ({limit} x {limit}, <visual><global offwidth offheight>)"
    )]
    TooLarge { camera: &'static str, size: u32, limit: u32 },
    #[error(
        "offscreen rendering: {0} (it needs EGL: Mesa's libEGL and its software driver are enough)"
    )]
    Render(String),
    #[error("{path}: cannot write the frame: {detail}")]
    Write { path: std::path::PathBuf, detail: String },
}
