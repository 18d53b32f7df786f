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

pub fn topic(camera: CameraName) -> String {
    format!("/pact/camera/{}", camera.as_str())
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
        "timestamp": { "sec": time_ns / 1_000_000_000, "nsec": time_ns % 1_000_000_000 },
        "frame_id": camera.as_str(),
        "data": base64::engine::general_purpose::STANDARD.encode(jpeg),
        "format": "jpeg",
    })
}

/// Foxglove's `foxglove.CompressedImage` JSON schema.
pub fn compressed_image_schema() -> Value {
    json!({
        "title": "foxglove.CompressedImage",
        "description": "A compressed image",
        "type": "object",
        "properties": {
            "timestamp": {
                "type": "object",
                "title": "time",
                "properties": {
                    "sec": { "type": "integer", "minimum": 0 },
                    "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 }
                }
            },
            "frame_id": { "type": "string" },
            "data": { "type": "string", "contentEncoding": "base64" },
            "format": { "type": "string" }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(width: u32, height: u32) -> Frame {
        let rgb = (0..width * height).flat_map(|i| [(i % width * 255 / width) as u8, (i / width * 255 / height) as u8, 128]).collect();
        Frame::new(width, height, rgb).unwrap()
    }

    #[test]
    fn jpeg_decodes_back_to_the_frame() {
        let frame = gradient(32, 24);
        let bytes = jpeg(&frame, 95);
        assert_eq!(&bytes[..2], &[0xFF, 0xD8], "JPEG start-of-image marker");
        let decoded = image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg).unwrap().to_rgb8();
        assert_eq!((decoded.width(), decoded.height()), (32, 24));
        let max_error = decoded.as_raw().iter().zip(&frame.rgb).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
        assert!(max_error <= 12, "quality 95 keeps a smooth gradient within a few levels, got {max_error}");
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
    fn rate_picks_every_nth_step() {
        let every_third = FrameRecording { every_steps: 3, jpeg_quality: 90 };
        assert_eq!((0..10).filter(|&s| every_third.records(s)).collect::<Vec<_>>(), [0, 3, 6, 9]);
        assert!(!(0..10).any(|s| FrameRecording { every_steps: 0, jpeg_quality: 90 }.records(s)));
    }
}
