//! Boxes and keypoints in image pixels, and how alike two of them are.

use crate::observation::KEYPOINTS;

/// A box `[x1, y1, x2, y2]` in image pixels.
pub type BoxInImage = [f32; 4];

/// 17 COCO keypoints `[x, y, confidence]`, x and y in image pixels.
pub type KeypointsInImage = [[f32; 3]; KEYPOINTS];

/// Intersection over union of two boxes; 0 when either is empty.
pub fn iou(a: &BoxInImage, b: &BoxInImage) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let area = |r: &BoxInImage| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// COCO's per-keypoint OKS constants (sigmas), nose to ankles.
const OKS_SIGMAS: [f32; KEYPOINTS] =
    [0.026, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072, 0.062, 0.062, 0.107, 0.107, 0.087, 0.087, 0.089, 0.089];
/// Keypoints with at least this confidence count for OKS.
const VISIBLE: f32 = 0.5;

/// Object keypoint similarity of two poses, with `area` (of the reference box, in square
/// pixels) as the scale; `None` when fewer than three keypoints are visible in both.
pub fn oks(a: &KeypointsInImage, b: &KeypointsInImage, area: f32) -> Option<f32> {
    let (mut sum, mut n) = (0.0f32, 0usize);
    for k in 0..KEYPOINTS {
        if a[k][2] >= VISIBLE && b[k][2] >= VISIBLE {
            let d2 = (a[k][0] - b[k][0]).powi(2) + (a[k][1] - b[k][1]).powi(2);
            let var = (2.0 * OKS_SIGMAS[k]).powi(2);
            sum += (-d2 / (2.0 * area.max(1.0) * var)).exp();
            n += 1;
        }
    }
    (n >= 3).then(|| sum / n as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_by_hand() {
        // Two 10x10 squares overlapping in a 5x10 strip: 50 / (100 + 100 - 50) = 1/3.
        assert!((iou(&[0.0, 0.0, 10.0, 10.0], &[5.0, 0.0, 15.0, 10.0]) - 1.0 / 3.0).abs() < 1e-6);
        assert_eq!(iou(&[0.0, 0.0, 10.0, 10.0], &[20.0, 0.0, 30.0, 10.0]), 0.0);
        assert_eq!(iou(&[0.0, 0.0, 0.0, 0.0], &[0.0, 0.0, 0.0, 0.0]), 0.0);
    }

    #[test]
    fn oks_by_hand() {
        let p: KeypointsInImage = std::array::from_fn(|k| [(k % 5) as f32 * 4.0, 20.0 + k as f32 * 10.0, 0.9]);
        assert_eq!(oks(&p, &p, 100.0), Some(1.0));
        // Nose only moved: d^2 = 25, var = (2 x 0.026)^2, area 100 -> exp(-25 / (200 var)) for one of 17.
        let mut q = p;
        q[0][0] += 5.0;
        let want = (16.0 + (-25.0f32 / (200.0 * 0.052f32.powi(2))).exp()) / 17.0;
        assert!((oks(&p, &q, 100.0).unwrap_or(0.0) - want).abs() < 1e-6);
        // Fewer than three keypoints visible in both: no similarity.
        let mut hidden = p;
        for k in hidden.iter_mut().skip(2) {
            k[2] = 0.1;
        }
        assert_eq!(oks(&p, &hidden, 100.0), None);
    }
}
