//! BlazeFace (MediaPipe's short-range face detector) to refine the keypoint face box: run on a
//! square crop 2.5 x the keypoint box (on a whole frame it misses faces smaller than ~1/8 of
//! it), keep the best face with score > 0.5, map it back to image pixels.

use image::RgbImage;

/// The crop side as a multiple of the keypoint face box.
pub const CROP_SCALE: f32 = 2.5;
/// Least face score kept.
pub const SCORE_THRESHOLD: f32 = 0.5;
/// Model input side.
pub const INPUT: usize = 128;

/// The 896 anchor centres, in [0, 1] of the input: stride 8 on 16 x 16 with 2 per cell, then
/// stride 16 on 8 x 8 with 6 per cell; rows outer, columns inner.
pub fn anchors() -> &'static [(f32, f32)] {
    // Fixed by the model; computed once, not per face.
    static ANCHORS: std::sync::OnceLock<Vec<(f32, f32)>> = std::sync::OnceLock::new();
    ANCHORS.get_or_init(make_anchors)
}

fn make_anchors() -> Vec<(f32, f32)> {
    let mut out = Vec::with_capacity(896);
    for (grid, per_cell) in [(16usize, 2usize), (8, 6)] {
        for y in 0..grid {
            for x in 0..grid {
                for _ in 0..per_cell {
                    out.push(((x as f32 + 0.5) / grid as f32, (y as f32 + 0.5) / grid as f32));
                }
            }
        }
    }
    out
}

/// The square crop around `face_box`: its origin and side in image pixels, and the model input
/// `[128, 128, 3]` RGB, x / 127.5 - 1, with black (0) outside the image as the reference pads.
pub fn crop_input(image: &RgbImage, face_box: &[f32; 4]) -> ((f32, f32, f32), Vec<f32>) {
    let side = CROP_SCALE * (face_box[2] - face_box[0]).max(face_box[3] - face_box[1]);
    let (cx, cy) = ((face_box[0] + face_box[2]) / 2.0, (face_box[1] + face_box[3]) / 2.0);
    let (x0, y0) = (cx - side / 2.0, cy - side / 2.0);
    let (w, h) = (image.width() as i64, image.height() as i64);
    let raw = image.as_raw();
    let px = |x: i64, y: i64, c: usize| -> f32 {
        if x < 0 || y < 0 || x >= w || y >= h {
            0.0
        } else {
            f32::from(raw[((y * w + x) * 3) as usize + c])
        }
    };
    let step = side / INPUT as f32;
    let mut out = Vec::with_capacity(INPUT * INPUT * 3);
    for v in 0..INPUT {
        let fy = y0 + (v as f32 + 0.5) * step - 0.5;
        let (yi, ty) = (fy.floor() as i64, fy - fy.floor());
        for u in 0..INPUT {
            let fx = x0 + (u as f32 + 0.5) * step - 0.5;
            let (xi, tx) = (fx.floor() as i64, fx - fx.floor());
            for c in 0..3 {
                let top = px(xi, yi, c) * (1.0 - tx) + px(xi + 1, yi, c) * tx;
                let bottom = px(xi, yi + 1, c) * (1.0 - tx) + px(xi + 1, yi + 1, c) * tx;
                out.push((top * (1.0 - ty) + bottom * ty) / 127.5 - 1.0);
            }
        }
    }
    ((x0, y0, side), out)
}

/// The best face in the model's outputs (`regressors` [896 x 16], `classificators` [896]),
/// as a box in image pixels given the crop, or `None` when no score passes the threshold.
pub fn best_face(regressors: &[f32], logits: &[f32], crop: (f32, f32, f32)) -> Option<([f32; 4], f32)> {
    let anchors = anchors();
    if regressors.len() != anchors.len() * 16 || logits.len() != anchors.len() {
        return None;
    }
    let (i, logit) = logits.iter().copied().enumerate().filter(|(_, l)| l.is_finite()).max_by(|a, b| a.1.total_cmp(&b.1))?;
    let score = 1.0 / (1.0 + (-logit.clamp(-100.0, 100.0)).exp());
    if score <= SCORE_THRESHOLD {
        return None;
    }
    let r = &regressors[i * 16..i * 16 + 4];
    let (ax, ay) = anchors[i];
    let n = INPUT as f32;
    let (cx, cy, bw, bh) = (r[0] / n + ax, r[1] / n + ay, r[2] / n, r[3] / n);
    let (x0, y0, side) = crop;
    let to_image = |u: f32, v: f32| (x0 + u * side, y0 + v * side);
    let (a, b) = (to_image(cx - bw / 2.0, cy - bh / 2.0), to_image(cx + bw / 2.0, cy + bh / 2.0));
    Some(([a.0, a.1, b.0, b.1], score))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchors_follow_the_two_layer_layout() {
        let a = anchors();
        assert_eq!(a.len(), 896);
        assert_eq!(a[0], (0.5 / 16.0, 0.5 / 16.0));
        assert_eq!(a[1], a[0]);
        assert_eq!(a[2], (1.5 / 16.0, 0.5 / 16.0));
        assert_eq!(a[512], (0.5 / 8.0, 0.5 / 8.0));
        assert_eq!(a[895], (7.5 / 8.0, 7.5 / 8.0));
    }

    #[test]
    fn the_best_face_maps_back_through_the_crop() {
        // One confident anchor (index 512 + 6 * 9: the 8x8 grid's cell (1, 1)) with an offset of
        // 16 px and a 32 x 32 px box in the 128 input; the crop is 256 px at (100, 50).
        let mut reg = vec![0.0; 896 * 16];
        let mut logits = vec![-10.0; 896];
        let i = 512 + 6 * 9;
        logits[i] = 3.0;
        reg[i * 16..i * 16 + 4].copy_from_slice(&[16.0, 0.0, 32.0, 32.0]);
        let (b, score) = best_face(&reg, &logits, (100.0, 50.0, 256.0)).unwrap();
        // Centre (1.5/8 + 16/128, 1.5/8) = (0.3125, 0.1875); half size 16/128 of 256 = 32 px.
        let close = |a: f32, b: f32| (a - b).abs() < 1e-3;
        assert!(close(b[0], 100.0 + 0.3125 * 256.0 - 32.0) && close(b[1], 50.0 + 0.1875 * 256.0 - 32.0), "{b:?}");
        assert!(close(b[2] - b[0], 64.0) && close(b[3] - b[1], 64.0));
        assert!(score > 0.95);
        // Nothing above 0.5: no face.
        logits[i] = -1.0;
        assert!(best_face(&reg, &logits, (0.0, 0.0, 1.0)).is_none());
    }
}
