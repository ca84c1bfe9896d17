//! Image preparation for the models: YOLO's letterbox and the emotion model's grey face crop.
//! Resampling is bilinear with half-pixel centres, as OpenCV's `INTER_LINEAR` (which the
//! reference pipeline used) does for both up- and down-scaling.

use beckon_core::models_dir::YoloInput;
use image::RgbImage;

/// Where the image sits inside the letterboxed square.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    /// Scale from image to letterbox pixels.
    pub ratio: f32,
    /// Left padding in letterbox pixels.
    pub left: f32,
    /// Top padding in letterbox pixels.
    pub top: f32,
    /// Image width and height.
    pub image_size: (u32, u32),
}

impl Letterbox {
    /// A point in letterbox pixels back in image pixels.
    pub fn image_from_letterbox(&self, x: f32, y: f32) -> (f32, f32) {
        ((x - self.left) / self.ratio, (y - self.top) / self.ratio)
    }

    /// The image's extent in letterbox pixels, `[left, top, right, bottom]`.
    pub fn content(&self) -> [f32; 4] {
        let (w, h) = (self.image_size.0 as f32 * self.ratio, self.image_size.1 as f32 * self.ratio);
        [self.left, self.top, self.left + w, self.top + h]
    }
}

/// Python's `round`: halves go to the even neighbour (the reference pipeline is Python).
fn round_half_even(v: f64) -> f64 {
    v.round_ties_even()
}

/// Source position and weight for output coordinate `d` when resizing `src` -> `dst` samples.
fn tap(d: usize, src: usize, dst: usize) -> (usize, usize, f32) {
    let scale = src as f64 / dst as f64;
    let f = ((d as f64 + 0.5) * scale - 0.5).max(0.0);
    let i0 = (f.floor() as usize).min(src - 1);
    let i1 = (i0 + 1).min(src - 1);
    (i0, i1, (f - i0 as f64).clamp(0.0, 1.0) as f32)
}

/// Ultralytics' letterbox into `s` x `s`; see [`letterbox_into`].
pub fn letterbox(image: &RgbImage, s: u32) -> (Vec<f32>, Letterbox) {
    letterbox_into(image, YoloInput::square(s))
}

/// Ultralytics' letterbox into `input` (W x H): scale by r = min(H/h, W/w) to (round(w r),
/// round(h r)), pad with 114 centred (left = round((W - nw)/2 - 0.1), top alike). Returns
/// `[3, H, W]` RGB / 255.
pub fn letterbox_into(image: &RgbImage, input: YoloInput) -> (Vec<f32>, Letterbox) {
    let lb = letterbox_geometry(image.dimensions(), input);
    (letterbox_window(image, input, [0, 0, input.width, input.height]), lb)
}

/// Where a `(w, h)` image sits in the letterbox of `input` (no pixels computed).
pub fn letterbox_geometry((w, h): (u32, u32), input: YoloInput) -> Letterbox {
    let (r, _, left, top) = scaled((w, h), input);
    Letterbox { ratio: r as f32, left: left as f32, top: top as f32, image_size: (w, h) }
}

/// The scale, the resized size and the padding left and top, in integers where they are.
fn scaled((w, h): (u32, u32), input: YoloInput) -> (f64, (u32, u32), u32, u32) {
    let (sw, sh) = (input.width, input.height);
    let r = (sh as f64 / h.max(1) as f64).min(sw as f64 / w.max(1) as f64);
    let nw = (round_half_even(w as f64 * r) as u32).clamp(1, sw);
    let nh = (round_half_even(h as f64 * r) as u32).clamp(1, sh);
    let left = round_half_even((sw - nw) as f64 / 2.0 - 0.1).max(0.0) as u32;
    let top = round_half_even((sh - nh) as f64 / 2.0 - 0.1).max(0.0) as u32;
    (r, (nw, nh), left, top)
}

/// The `[x, y, width, height]` window of the image's letterbox into `input`, as `[3, height,
/// width]`: the same values [`letterbox_into`] puts there, computing only the window's pixels.
pub fn letterbox_window(image: &RgbImage, input: YoloInput, [wx, wy, ww, wh]: [u32; 4]) -> Vec<f32> {
    let (w, h) = image.dimensions();
    let (_, (nw, nh), left, top) = scaled((w, h), input);
    let (left, top) = (left as usize, top as usize);
    let (ww, wh, wx, wy) = (ww as usize, wh as usize, wx as usize, wy as usize);
    let plane = ww * wh;
    let mut out = vec![114.0 / 255.0; 3 * plane];
    if w == 0 || h == 0 {
        return out;
    }
    // Resized columns and rows that fall inside the window.
    let cols = left.max(wx)..(left + nw as usize).min(wx + ww);
    let rows = top.max(wy)..(top + nh as usize).min(wy + wh);
    if cols.is_empty() || rows.is_empty() {
        return out;
    }
    // Every output value is an 8-bit level / 255: one table, the same values as dividing each.
    let level: [f32; 256] = std::array::from_fn(|v| (v as f64 / 255.0) as f32);
    let xs: Vec<(usize, usize, f32)> = cols.clone().map(|x| tap(x - left, w as usize, nw as usize)).collect();
    let raw = image.as_raw();
    let row_len = w as usize * 3;
    let n = xs.len();
    // Separable: each needed source row is interpolated horizontally once (interleaved RGB),
    // then rows are blended vertically in contiguous loops the compiler vectorises. Same
    // arithmetic per value as the direct form, so the same bits.
    let horizontal = |row: usize, into: &mut [f32]| {
        let r = &raw[row * row_len..(row + 1) * row_len];
        for (o, &(x0, x1, fx)) in into.chunks_exact_mut(3).zip(&xs) {
            let (p, q) = (&r[x0 * 3..x0 * 3 + 3], &r[x1 * 3..x1 * 3 + 3]);
            for c in 0..3 {
                o[c] = f32::from(p[c]) * (1.0 - fx) + f32::from(q[c]) * fx;
            }
        }
    };
    let (mut h0, mut h1) = (vec![0f32; n * 3], vec![0f32; n * 3]);
    let (mut have0, mut have1) = (usize::MAX, usize::MAX);
    let mut levels = vec![0u8; n * 3];
    for y in rows {
        let (y0, y1, fy) = tap(y - top, h as usize, nh as usize);
        if have0 != y0 {
            if have1 == y0 {
                std::mem::swap(&mut h0, &mut h1);
                have1 = usize::MAX;
            } else {
                horizontal(y0, &mut h0);
            }
            have0 = y0;
        }
        if have1 != y1 {
            horizontal(y1, &mut h1);
            have1 = y1;
        }
        for ((l, &t), &b) in levels.iter_mut().zip(&h0).zip(&h1) {
            // Resized images are 8-bit in every reference pipeline; the model is sensitive
            // enough to that rounding (half to even, as numpy) to move keypoints by pixels.
            *l = (t * (1.0 - fy) + b * fy).round_ties_even().clamp(0.0, 255.0) as u8;
        }
        let o_row = (y - wy) * ww + (cols.start - wx);
        for c in 0..3 {
            let dst = &mut out[c * plane + o_row..c * plane + o_row + n];
            for (d, px) in dst.iter_mut().zip(levels.chunks_exact(3)) {
                *d = level[usize::from(px[c])];
            }
        }
    }
    out
}

/// The emotion model's input `[64, 64, 1]`: a square crop around the face box centre with side
/// 1.2 x max(w, h), zero outside the image, grey = 0.299 R + 0.587 G + 0.114 B, resized to 64 x 64,
/// scaled x / 255 then (x - 0.5) x 2.
pub fn emotion_input(image: &RgbImage, face_box: &[f32; 4]) -> Vec<f32> {
    let (w, h) = (image.width() as i64, image.height() as i64);
    let side_f = 1.2 * (face_box[2] - face_box[0]).max(face_box[3] - face_box[1]);
    let side = (side_f.round() as i64).max(1);
    let cx = (face_box[0] + face_box[2]) / 2.0;
    let cy = (face_box[1] + face_box[3]) / 2.0;
    let x0 = (cx - side_f / 2.0).round() as i64;
    let y0 = (cy - side_f / 2.0).round() as i64;
    let raw = image.as_raw();
    let grey = |x: i64, y: i64| -> f32 {
        let (ix, iy) = (x0 + x, y0 + y);
        if ix < 0 || iy < 0 || ix >= w || iy >= h {
            return 0.0;
        }
        let i = ((iy * w + ix) * 3) as usize;
        0.299 * f32::from(raw[i]) + 0.587 * f32::from(raw[i + 1]) + 0.114 * f32::from(raw[i + 2])
    };
    let n = 64usize;
    let mut out = Vec::with_capacity(n * n);
    for v in 0..n {
        let (r0, r1, fy) = tap(v, side as usize, n);
        for u in 0..n {
            let (c0, c1, fx) = tap(u, side as usize, n);
            let t = grey(c0 as i64, r0 as i64) * (1.0 - fx) + grey(c1 as i64, r0 as i64) * fx;
            let b = grey(c0 as i64, r1 as i64) * (1.0 - fx) + grey(c1 as i64, r1 as i64) * fx;
            out.push(((t * (1.0 - fy) + b * fy) / 255.0 - 0.5) * 2.0);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn letterbox_geometry_by_hand() {
        // 640 x 480 into 320: r = 0.5, 320 x 240, top = round(40 - 0.1) = 40, left 0.
        let img = RgbImage::from_pixel(640, 480, image::Rgb([255, 0, 0]));
        let (data, lb) = letterbox(&img, 320);
        assert_eq!((lb.ratio, lb.left, lb.top), (0.5, 0.0, 40.0));
        let plane = 320 * 320;
        assert_eq!(data[0], 114.0 / 255.0, "padding above");
        assert_eq!(data[40 * 320], 1.0, "red channel inside");
        assert_eq!(data[plane + 40 * 320], 0.0, "green channel inside");
        assert_eq!(lb.image_from_letterbox(160.0, 160.0), (320.0, 240.0));
        assert_eq!(round_half_even(2.5), 2.0);
        assert_eq!(round_half_even(3.5), 4.0);
    }

    #[test]
    fn a_window_of_the_letterbox_is_the_letterbox_cut() {
        let image = RgbImage::from_fn(97, 61, |x, y| image::Rgb([(x * 7 % 256) as u8, (y * 13 % 256) as u8, ((x + y) % 256) as u8]));
        let input = YoloInput::square(64);
        let (whole, _) = letterbox_into(&image, input);
        // Windows in the padding, across the edge of the image, and inside it.
        for [x, y, w, h] in [[0, 0, 16, 8], [10, 5, 32, 20], [30, 20, 34, 44], [63, 63, 1, 1]] {
            let window = letterbox_window(&image, input, [x, y, w, h]);
            let (plane, wp) = ((w * h) as usize, 64 * 64);
            for c in 0..3 {
                for row in 0..h as usize {
                    for col in 0..w as usize {
                        let want = whole[c * wp + (y as usize + row) * 64 + x as usize + col];
                        assert_eq!(
                            window[c * plane + row * w as usize + col].to_bits(),
                            want.to_bits(),
                            "window {x},{y} at {c},{row},{col}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn fitted_letterbox_pads_only_to_the_stride() {
        // 1280 x 720 into 640 x 384: r = 0.5, 640 x 360, top = round(12 - 0.1) = 12, 12 below.
        let img = RgbImage::from_pixel(1280, 720, image::Rgb([0, 0, 255]));
        let (data, lb) = letterbox_into(&img, YoloInput { width: 640, height: 384 });
        assert_eq!(data.len(), 3 * 640 * 384);
        assert_eq!((lb.ratio, lb.left, lb.top), (0.5, 0.0, 12.0));
        let (plane, blue) = (640 * 384, 2 * 640 * 384);
        assert_eq!(data[blue + 11 * 640], 114.0 / 255.0, "padding above");
        assert_eq!(data[blue + 12 * 640], 1.0, "first image row");
        assert_eq!(data[blue + 371 * 640 + 639], 1.0, "last image row, last column");
        assert_eq!(data[blue + 372 * 640], 114.0 / 255.0, "padding below");
        assert_eq!(data[plane + 200 * 640], 0.0, "green inside");
        // A 640 x 480 frame fills 640 x 480 exactly, as the square's middle rows.
        let img = RgbImage::from_fn(640, 480, |x, y| image::Rgb([(x % 256) as u8, (y % 256) as u8, 7]));
        let (fitted, lb) = letterbox_into(&img, YoloInput { width: 640, height: 480 });
        assert_eq!((lb.ratio, lb.left, lb.top), (1.0, 0.0, 0.0));
        let (square, _) = letterbox(&img, 640);
        for c in 0..3 {
            assert_eq!(fitted[c * 640 * 480..(c + 1) * 640 * 480], square[c * 640 * 640 + 80 * 640..c * 640 * 640 + 560 * 640]);
        }
    }

    #[test]
    fn emotion_crop_is_grey_and_zero_padded() {
        let img = RgbImage::from_pixel(100, 100, image::Rgb([100, 100, 100]));
        // A face box in the corner: the crop runs off the image, where it is black (0 -> -1).
        let x = emotion_input(&img, &[0.0, 0.0, 50.0, 50.0]);
        assert_eq!(x.len(), 64 * 64);
        assert!((x[0] + 1.0).abs() < 1e-6);
        let centre = x[32 * 64 + 32];
        assert!((centre - ((100.0 / 255.0 - 0.5) * 2.0)).abs() < 1e-5);
    }
}
