//! Evaluation videos: one camera's frames as an animated GIF (`pact eval --video FILE`), at the
//! control rate, episodes one after another with a short black gap between them.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, RgbaImage};

use super::RecordingError;
use crate::camera::Frame;

/// Black frames between episodes.
const GAP_FRAMES: usize = 3;

pub struct GifWriter {
    path: PathBuf,
    encoder: GifEncoder<BufWriter<File>>,
    delay: Delay,
    size: Option<(u32, u32)>,
    frames: usize,
}

impl GifWriter {
    /// Creates `path` (refusing to replace a file unless `overwrite`); frames last one control
    /// period each.
    pub fn create(path: &Path, control_hz: f64, overwrite: bool) -> Result<Self, RecordingError> {
        let file = super::create_file(path, overwrite)?;
        // Speed 10 of 1-30: the colour quantiser's default trade of quality for time.
        let mut encoder = GifEncoder::new_with_speed(BufWriter::new(file), 10);
        encoder.set_repeat(Repeat::Infinite).map_err(|e| RecordingError::Write {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        let period_ms = (1e3 / control_hz).round().max(10.0) as u32;
        Ok(Self {
            path: path.to_path_buf(),
            encoder,
            delay: Delay::from_numer_denom_ms(period_ms, 1),
            size: None,
            frames: 0,
        })
    }

    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Appends one frame; every frame must have the first one's size.
    pub fn push(&mut self, frame: &Frame) -> Result<(), RecordingError> {
        let size = (frame.width, frame.height);
        if *self.size.get_or_insert(size) != size {
            return Err(RecordingError::Write {
                path: self.path.clone(),
                detail: format!(
                    "frame of {} x {} in a {} x {} video",
                    size.0,
                    size.1,
                    self.size.unwrap().0,
                    self.size.unwrap().1
                ),
            });
        }
        let rgba: Vec<u8> =
            frame.rgb.chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect();
        self.write(
            RgbaImage::from_raw(frame.width, frame.height, rgba).expect("a checked frame's size"),
        )
    }

    /// Marks the end of an episode with a few black frames.
    pub fn end_episode(&mut self) -> Result<(), RecordingError> {
        if let Some((width, height)) = self.size {
            for _ in 0..GAP_FRAMES {
                self.write(RgbaImage::from_pixel(width, height, image::Rgba([0, 0, 0, 255])))?;
            }
        }
        Ok(())
    }

    fn write(&mut self, image: RgbaImage) -> Result<(), RecordingError> {
        self.encoder.encode_frame(image::Frame::from_parts(image, 0, 0, self.delay)).map_err(
            |e| RecordingError::Write { path: self.path.clone(), detail: e.to_string() },
        )?;
        self.frames += 1;
        Ok(())
    }

    /// Finishes the file (the GIF trailer is written when the encoder is dropped).
    pub fn finish(self) -> Result<PathBuf, RecordingError> {
        let path = self.path.clone();
        drop(self.encoder);
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_and_gaps_decode_in_order() {
        use image::AnimationDecoder;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("eval.gif");
        let mut gif = GifWriter::create(&path, 10.0, false).unwrap();
        let red = Frame::new(8, 6, [200u8, 0, 0].repeat(48)).unwrap();
        let blue = Frame::new(8, 6, [0u8, 0, 200].repeat(48)).unwrap();
        gif.push(&red).unwrap();
        gif.push(&blue).unwrap();
        gif.end_episode().unwrap();
        assert!(
            gif.push(&Frame::new(4, 4, vec![0; 48]).unwrap()).is_err(),
            "another size is refused"
        );
        assert_eq!(gif.frames(), 2 + GAP_FRAMES);
        gif.finish().unwrap();

        let decoder = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
            File::open(&path).unwrap(),
        ))
        .unwrap();
        let frames = decoder.into_frames().collect_frames().unwrap();
        assert_eq!(frames.len(), 2 + GAP_FRAMES);
        assert_eq!(frames[0].delay().numer_denom_ms(), (100, 1), "10 Hz: 100 ms a frame");
        let pixel = |i: usize| frames[i].buffer().get_pixel(3, 3).0;
        assert!(pixel(0)[0] > 150 && pixel(0)[2] < 50, "red first: {:?}", pixel(0));
        assert!(pixel(1)[2] > 150 && pixel(1)[0] < 50, "then blue: {:?}", pixel(1));
        assert_eq!(&pixel(2)[..3], &[0, 0, 0], "then the gap");
        assert!(GifWriter::create(&path, 10.0, false).is_err(), "an existing file is kept");
    }
}
