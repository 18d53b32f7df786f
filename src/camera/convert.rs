//! Frame conversions, pure: what a device delivers (YUYV from a UVC camera, any size) to what
//! the encoders take (an RGB square of `vision.image_size`).

use super::{CameraError, Frame};

/// YUYV 4:2:2 (two pixels in four bytes, Y0 U Y1 V; full-range BT.601, as UVC cameras send it)
/// to RGB.
pub fn yuyv_to_rgb(yuyv: &[u8], width: u32, height: u32) -> Result<Frame, CameraError> {
    let pixels = width as usize * height as usize;
    if !width.is_multiple_of(2) || yuyv.len() != 2 * pixels {
        return Err(CameraError::Size { width, height, bytes: yuyv.len(), expected: 2 * pixels });
    }
    let mut rgb = Vec::with_capacity(3 * pixels);
    for quad in yuyv.chunks_exact(4) {
        let (u, v) = (quad[1] as f32 - 128.0, quad[3] as f32 - 128.0);
        for y in [quad[0], quad[2]] {
            let y = y as f32;
            let clamp = |c: f32| c.round().clamp(0.0, 255.0) as u8;
            rgb.extend([
                clamp(y + 1.402 * v),
                clamp(y - 0.344_136 * u - 0.714_136 * v),
                clamp(y + 1.772 * u),
            ]);
        }
    }
    Frame::new(width, height, rgb)
}

/// The largest centred square of `frame` (the encoders take square images; the D435i's colour
/// stream is 16:9 or 4:3).
pub fn center_crop_square(frame: &Frame) -> Frame {
    let side = frame.width.min(frame.height);
    let (x0, y0) = ((frame.width - side) / 2, (frame.height - side) / 2);
    let mut rgb = Vec::with_capacity(3 * (side * side) as usize);
    for y in y0..y0 + side {
        let start = 3 * (y * frame.width + x0) as usize;
        rgb.extend_from_slice(&frame.rgb[start..start + 3 * side as usize]);
    }
    Frame { width: side, height: side, rgb }
}

/// `frame` resized to `width` x `height` (bilinear: a triangle filter).
pub fn resize(frame: &Frame, width: u32, height: u32) -> Frame {
    if frame.width == width && frame.height == height {
        return frame.clone();
    }
    let image = image::RgbImage::from_raw(frame.width, frame.height, frame.rgb.clone())
        .expect("Frame sizes are checked");
    let resized =
        image::imageops::resize(&image, width, height, image::imageops::FilterType::Triangle);
    Frame { width, height, rgb: resized.into_raw() }
}

/// A device frame to the encoders' input: centre square, then `size` x `size`.
pub fn prepare(frame: &Frame, size: u32) -> Frame {
    resize(&center_crop_square(frame), size, size)
}

/// `frame` moved `dx` pixels right and `dy` down, the edge rows and columns repeated into the
/// uncovered side (a small camera shift: the augmentation a success classifier trains with).
pub fn shift(frame: &Frame, dx: i32, dy: i32) -> Frame {
    let (w, h) = (frame.width as i32, frame.height as i32);
    let mut rgb = Vec::with_capacity(frame.rgb.len());
    for y in 0..h {
        let from_y = (y - dy).clamp(0, h - 1) as u32;
        for x in 0..w {
            let from_x = (x - dx).clamp(0, w - 1) as u32;
            rgb.extend(frame.pixel(from_x, from_y));
        }
    }
    Frame { width: frame.width, height: frame.height, rgb }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shift_moves_pixels_and_repeats_the_edge() {
        // 3 x 2, pixel value = 10 * row + column.
        let frame =
            Frame::new(3, 2, (0..6u8).flat_map(|i| [10 * (i / 3) + i % 3; 3]).collect()).unwrap();
        let at = |f: &Frame| -> Vec<u8> { (0..6).map(|i| f.pixel(i % 3, i / 3)[0]).collect() };
        assert_eq!(at(&frame), [0, 1, 2, 10, 11, 12]);
        assert_eq!(at(&shift(&frame, 1, 0)), [0, 0, 1, 10, 10, 11]);
        assert_eq!(at(&shift(&frame, -1, 1)), [1, 2, 2, 1, 2, 2]);
        assert_eq!(shift(&frame, 0, 0), frame);
    }

    #[test]
    fn yuyv_by_hand() {
        // Grey (Y 128, U = V = 128) is grey; Y 0 with V 255 is red-ish: R = 1.402 * 127 = 178.
        let frame = yuyv_to_rgb(&[128, 128, 128, 128, 0, 128, 0, 255], 4, 1).unwrap();
        assert_eq!(frame.pixel(0, 0), [128, 128, 128]);
        assert_eq!(frame.pixel(1, 0), [128, 128, 128]);
        // Y 0, U 128, V 255: R = 178, G = -0.714 * 127 -> 0, B = 0.
        assert_eq!(frame.pixel(2, 0), [178, 0, 0]);
        assert!(yuyv_to_rgb(&[0; 6], 2, 2).is_err(), "too few bytes");
        assert!(yuyv_to_rgb(&[0; 6], 3, 1).is_err(), "odd width");
    }

    #[test]
    fn crop_keeps_the_centre_and_resize_keeps_a_uniform_colour() {
        // 4 x 2: columns 0..4 carry their index in red.
        let rgb: Vec<u8> = (0..2).flat_map(|_| (0..4u8).flat_map(|x| [x, 0, 0])).collect();
        let frame = Frame::new(4, 2, rgb).unwrap();
        let square = center_crop_square(&frame);
        assert_eq!((square.width, square.height), (2, 2));
        assert_eq!((square.pixel(0, 0), square.pixel(1, 1)), ([1, 0, 0], [2, 0, 0]));
        let uniform = Frame::new(6, 4, [10, 20, 30].repeat(24)).unwrap();
        let small = prepare(&uniform, 2);
        assert_eq!((small.width, small.height), (2, 2));
        assert!((0..2).all(|y| (0..2).all(|x| small.pixel(x, y) == [10, 20, 30])));
        assert!(Frame::new(2, 2, vec![0; 11]).is_err());
    }
}
