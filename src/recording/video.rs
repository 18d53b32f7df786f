//! Evaluation videos: one camera's frames as an animated GIF (`pact eval --video FILE`), at the
//! camera's own resolution and the control rate, each frame captioned with its step (`12/100`),
//! episodes one after another with a short black gap that says how each ended (`3: success`).
//! Colours are quantised per frame (NeuQuant, 256 colours) without dithering, so flat surfaces
//! stay flat.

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

    /// Appends one frame with `caption` written on it; every frame must have the first one's
    /// size.
    pub fn push(&mut self, frame: &Frame, caption: &str) -> Result<(), RecordingError> {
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
        let mut rgb = frame.rgb.clone();
        self.caption(&mut rgb, frame.width, frame.height, caption)?;
        self.write_rgb(&rgb, frame.width, frame.height)
    }

    /// Marks the end of an episode with a few black frames saying `outcome`.
    pub fn end_episode(&mut self, outcome: &str) -> Result<(), RecordingError> {
        if let Some((width, height)) = self.size {
            let mut rgb = vec![0u8; width as usize * height as usize * 3];
            self.caption(&mut rgb, width, height, outcome)?;
            for _ in 0..GAP_FRAMES {
                self.write_rgb(&rgb, width, height)?;
            }
        }
        Ok(())
    }

    fn caption(
        &self,
        rgb: &mut [u8],
        width: u32,
        height: u32,
        text: &str,
    ) -> Result<(), RecordingError> {
        crate::plot::caption_rgb(rgb, width, height, text)
            .map_err(|detail| RecordingError::Write { path: self.path.clone(), detail })
    }

    fn write_rgb(&mut self, rgb: &[u8], width: u32, height: u32) -> Result<(), RecordingError> {
        let rgba: Vec<u8> = rgb.chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect();
        self.write(RgbaImage::from_raw(width, height, rgba).expect("a checked frame's size"))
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
        gif.push(&red, "").unwrap();
        gif.push(&blue, "").unwrap();
        gif.end_episode("").unwrap();
        assert!(
            gif.push(&Frame::new(4, 4, vec![0; 48]).unwrap(), "").is_err(),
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
        // Not dithered: a flat frame decodes flat, every pixel its colour.
        assert!(frames[1].buffer().pixels().all(|p| p.0 == frames[1].buffer().get_pixel(0, 0).0));
        assert!(GifWriter::create(&path, 10.0, false).is_err(), "an existing file is kept");
    }

    #[test]
    fn captions_are_written_into_the_top_left_of_frames_and_gaps() {
        use image::AnimationDecoder;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("captioned.gif");
        let mut gif = GifWriter::create(&path, 10.0, false).unwrap();
        let grey = Frame::new(96, 96, [90u8, 90, 90].repeat(96 * 96)).unwrap();
        gif.push(&grey, "step 7").unwrap();
        gif.end_episode("success").unwrap();
        gif.finish().unwrap();
        let decoder = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
            File::open(&path).unwrap(),
        ))
        .unwrap();
        let frames = decoder.into_frames().collect_frames().unwrap();
        let bright = |i: usize, rows: std::ops::Range<u32>| {
            let buffer = frames[i].buffer();
            rows.flat_map(|y| (0..buffer.width()).map(move |x| (x, y)))
                .filter(|&(x, y)| buffer.get_pixel(x, y).0[0] > 150)
                .count()
        };
        assert!(bright(0, 0..16) > 10, "white text in the top rows");
        assert_eq!(bright(0, 40..96), 0, "the rest of the frame untouched");
        assert!(bright(1, 0..16) > 10, "the gap says the outcome");
    }
}
