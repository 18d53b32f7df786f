//! Camera frames in recordings: JPEG-compressed, as `foxglove.CompressedImage` messages (JSON
//! encoding, the bytes base64 as Foxglove's JSON schemas have them), one channel per camera
//! (`/pact/camera/<name>`), at the step's log time, so Foxglove shows them beside the steps.

use base64::Engine;
use image::ExtendedColorType;
use image::codecs::jpeg::JpegEncoder;
use serde_json::{Value, json};

use crate::camera::{CameraName, Frame};

/// How camera frames are recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRecording {
    /// Every this many steps (step 0, n, 2n, ... of each episode); 0 records none.
    pub every_steps: u32,
    /// JPEG quality, 1-100.
    pub jpeg_quality: u8,
}

impl Default for FrameRecording {
    fn default() -> Self {
        Self { every_steps: 1, jpeg_quality: 90 }
    }
}

impl FrameRecording {
    pub fn records(&self, step: u32) -> bool {
        self.every_steps > 0 && step.is_multiple_of(self.every_steps)
    }
}

/// Every camera channel's topic starts so: `/pact/camera/<name>`.
pub const CAMERA_TOPIC_PREFIX: &str = "/pact/camera/";

pub fn topic(camera: CameraName) -> String {
    format!("{CAMERA_TOPIC_PREFIX}{}", camera.as_str())
}

/// A recorded `foxglove.CompressedImage` message back to its camera and RGB frame (JPEG is
/// lossy: the frame is close to, not equal to, what the camera saw).
pub fn decode_compressed_image(message: &[u8]) -> Result<(CameraName, Frame), String> {
    #[derive(serde::Deserialize)]
    struct Message {
        frame_id: String,
        data: String,
        format: String,
    }
    let message: Message = serde_json::from_slice(message)
        .map_err(|e| format!("not a CompressedImage message: {e}"))?;
    let camera = CameraName::ALL
        .into_iter()
        .find(|c| c.as_str() == message.frame_id)
        .ok_or_else(|| format!("unknown camera `{}`", message.frame_id))?;
    if message.format != "jpeg" {
        return Err(format!("image format `{}`, expected jpeg", message.format));
    }
    Ok((camera, decode_jpeg_base64(&message.data)?))
}

/// A frame from base64 JPEG bytes, as [`compressed_image`] and the actor link carry them.
pub fn decode_jpeg_base64(data: &str) -> Result<Frame, String> {
    decode_jpeg(&base64_bytes(data)?)
}

/// [`decode_jpeg_base64`] of a frame whose size, read from its header before anything is
/// decoded, `accept` takes: a frame of the wrong size costs nothing to refuse, and no upload
/// decodes more pixels than its checks allow.
pub fn decode_jpeg_base64_if(
    data: &str,
    accept: impl FnOnce(u32, u32) -> Result<(), String>,
) -> Result<Frame, String> {
    let bytes = base64_bytes(data)?;
    let (width, height) =
        image::ImageReader::with_format(std::io::Cursor::new(&bytes), image::ImageFormat::Jpeg)
            .into_dimensions()
            .map_err(|e| format!("not a JPEG image: {e}"))?;
    accept(width, height)?;
    decode_jpeg(&bytes)
}

fn base64_bytes(data: &str) -> Result<Vec<u8>, String> {
    base64::engine::general_purpose::STANDARD
        .decode(data)
        .map_err(|e| format!("image data is not base64: {e}"))
}

fn decode_jpeg(bytes: &[u8]) -> Result<Frame, String> {
    let image = image::load_from_memory_with_format(bytes, image::ImageFormat::Jpeg)
        .map_err(|e| format!("not a JPEG image: {e}"))?
        .into_rgb8();
    let (width, height) = image.dimensions();
    Frame::new(width, height, image.into_raw()).map_err(|e| e.to_string())
}

/// The frame as JPEG of `quality`, base64 (standard alphabet, padded).
pub fn jpeg_base64(frame: &Frame, quality: u8) -> String {
    base64::engine::general_purpose::STANDARD.encode(jpeg(frame, quality))
}

/// The frame as a JPEG file's bytes.
pub fn jpeg(frame: &Frame, quality: u8) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(frame.rgb.len() / 8);
    JpegEncoder::new_with_quality(&mut bytes, quality.clamp(1, 100))
        .encode(&frame.rgb, frame.width, frame.height, ExtendedColorType::Rgb8)
        .expect("a checked RGB frame encodes into memory");
    bytes
}

/// One `foxglove.CompressedImage` message.
pub fn compressed_image(camera: CameraName, jpeg: &[u8], time_ns: u64) -> Value {
    json!({
        "timestamp": super::foxglove::time(time_ns),
        "frame_id": camera.as_str(),
        "data": base64::engine::general_purpose::STANDARD.encode(jpeg),
        "format": "jpeg",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(width: u32, height: u32) -> Frame {
        let rgb = (0..width * height)
            .flat_map(|i| [(i % width * 255 / width) as u8, (i / width * 255 / height) as u8, 128])
            .collect();
        Frame::new(width, height, rgb).unwrap()
    }

    #[test]
    fn jpeg_decodes_back_to_the_frame() {
        let frame = gradient(32, 24);
        let bytes = jpeg(&frame, 95);
        assert_eq!(&bytes[..2], &[0xFF, 0xD8], "JPEG start-of-image marker");
        let decoded = image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg)
            .unwrap()
            .to_rgb8();
        assert_eq!((decoded.width(), decoded.height()), (32, 24));
        let max_error =
            decoded.as_raw().iter().zip(&frame.rgb).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
        assert!(
            max_error <= 12,
            "quality 95 keeps a smooth gradient within a few levels, got {max_error}"
        );
    }

    #[test]
    fn message_carries_time_and_base64_bytes() {
        let message = compressed_image(CameraName::Side, &[1, 2, 3, 255], 2_500_000_000);
        assert_eq!(message["timestamp"]["sec"], 2);
        assert_eq!(message["timestamp"]["nsec"], 500_000_000);
        assert_eq!(message["frame_id"], "side");
        assert_eq!(message["format"], "jpeg");
        assert_eq!(message["data"], "AQID/w==");
        assert_eq!(topic(CameraName::Wrist), "/pact/camera/wrist");
    }

    #[test]
    fn a_recorded_message_decodes_back_to_its_camera_and_frame() {
        let frame = gradient(32, 24);
        let message =
            serde_json::to_vec(&compressed_image(CameraName::Wrist, &jpeg(&frame, 95), 0)).unwrap();
        let (camera, decoded) = decode_compressed_image(&message).unwrap();
        assert_eq!((camera, decoded.width, decoded.height), (CameraName::Wrist, 32, 24));
        let max_error =
            decoded.rgb.iter().zip(&frame.rgb).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
        assert!(max_error <= 12, "{max_error}");
        // A bad camera, format or payload is named.
        let bad = |edit: &dyn Fn(&mut Value)| {
            let mut m = compressed_image(CameraName::Side, &jpeg(&frame, 95), 0);
            edit(&mut m);
            decode_compressed_image(&serde_json::to_vec(&m).unwrap()).unwrap_err()
        };
        assert!(bad(&|m| m["frame_id"] = "top".into()).contains("`top`"));
        assert!(bad(&|m| m["format"] = "png".into()).contains("png"));
        assert!(bad(&|m| m["data"] = "AQID/w==".into()).contains("JPEG"));
    }

    #[test]
    fn rate_picks_every_nth_step() {
        let every_third = FrameRecording { every_steps: 3, jpeg_quality: 90 };
        assert_eq!((0..10).filter(|&s| every_third.records(s)).collect::<Vec<_>>(), [0, 3, 6, 9]);
        assert!(!(0..10).any(|s| FrameRecording { every_steps: 0, jpeg_quality: 90 }.records(s)));
    }
}
