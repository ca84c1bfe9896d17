//! YOLO-pose output decoding: per anchor `cx, cy, w, h` (letterbox pixels), a person score
//! (already a sigmoid), then 17 x (x, y, visibility); score threshold, greedy NMS, and the map
//! back to image pixels, boxes clipped to the image as Ultralytics does.

use beckon_core::iou;
use beckon_core::KEYPOINTS;

use crate::image_ops::Letterbox;

/// YOLO input sizes with a model file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum YoloSize {
    /// 320 x 320.
    S320,
    /// 480 x 480.
    S480,
    /// 640 x 640.
    S640,
}

impl YoloSize {
    /// Side in pixels.
    pub fn pixels(self) -> u32 {
        match self {
            YoloSize::S320 => 320,
            YoloSize::S480 => 480,
            YoloSize::S640 => 640,
        }
    }

    /// The model's file name in a models folder.
    pub fn file_name(self) -> String {
        beckon_core::models_dir::yolo_file(self.pixels())
    }
}

/// How a frame is letterboxed for YOLO.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum YoloShape {
    /// Padded to the `size` x `size` square, as Ultralytics' ONNX export expects.
    #[default]
    Square,
    /// Padded only up to a multiple of the stride (640 x 480 stays 640 x 480): Ultralytics' own
    /// inference with PyTorch weights, a quarter fewer pixels than the square for 4:3 frames.
    /// Faster, and it finds fewer small people (docs/history.md).
    Fitted,
}

impl YoloShape {
    /// As `--yolo-input` spells it.
    pub fn name(self) -> &'static str {
        match self {
            YoloShape::Fitted => "fitted",
            YoloShape::Square => "square",
        }
    }
}

/// One detected person, in image pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Person {
    /// `[x1, y1, x2, y2]`.
    pub box_in_image: [f32; 4],
    /// Person score.
    pub score: f32,
    /// 17 COCO keypoints `[x, y, visibility]`.
    pub keypoints_in_image: [[f32; 3]; KEYPOINTS],
}

/// Decodes `[56, n]` row-major outputs.
pub fn decode(data: &[f32], n: usize, lb: &Letterbox, score_threshold: f32, nms_iou: f32) -> Vec<Person> {
    decode_windows(&[WindowOutput { data, n, offset: (0.0, 0.0), inner_edges: [None; 4] }], lb, score_threshold, nms_iou)
}

/// One YOLO run's `[56, n]` outputs on a window of the letterboxed input.
#[derive(Debug, Clone, Copy)]
pub struct WindowOutput<'a> {
    /// The outputs, row-major.
    pub data: &'a [f32],
    /// Anchors.
    pub n: usize,
    /// The window's left and top in letterbox pixels.
    pub offset: (f32, f32),
    /// The window's left, top, right and bottom edges (window pixels) that cut through the
    /// image: a box reaching one is a person the window cut, dropped (the whole frame finds them).
    pub inner_edges: [Option<f32>; 4],
}

/// A box this close to a cutting edge (pixels) counts as cut.
const CUT_PX: f32 = 2.0;

/// Decodes the outputs of several windows together: candidates of every window (boxes that
/// reach a cutting edge dropped), then one score threshold, greedy NMS and map back, as for
/// the whole frame.
pub fn decode_windows(windows: &[WindowOutput<'_>], lb: &Letterbox, score_threshold: f32, nms_iou: f32) -> Vec<Person> {
    let at = |w: &WindowOutput<'_>, c: usize, i: usize| w.data.get(c * w.n + i).copied().unwrap_or(0.0);
    let mut candidates: Vec<(f32, (usize, usize), [f32; 4])> = Vec::new();
    for (k, w) in windows.iter().enumerate() {
        for i in (0..w.n).filter(|&i| at(w, 4, i) > score_threshold) {
            let (cx, cy, bw, bh) = (at(w, 0, i), at(w, 1, i), at(w, 2, i), at(w, 3, i));
            let b = [cx - bw / 2.0, cy - bh / 2.0, cx + bw / 2.0, cy + bh / 2.0];
            let cut = w
                .inner_edges
                .iter()
                .enumerate()
                .any(|(e, edge)| edge.is_some_and(|edge| if e < 2 { b[e] <= edge + CUT_PX } else { b[e] >= edge - CUT_PX }));
            if !cut {
                let (ox, oy) = w.offset;
                candidates.push((at(w, 4, i), (k, i), [b[0] + ox, b[1] + oy, b[2] + ox, b[3] + oy]));
            }
        }
    }
    candidates.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let mut kept: Vec<(f32, (usize, usize), [f32; 4])> = Vec::new();
    for c in candidates {
        if kept.iter().all(|k| iou(&k.2, &c.2) <= nms_iou) {
            kept.push(c);
        }
        if kept.len() == 300 {
            break;
        }
    }
    let (w, h) = (lb.image_size.0 as f32, lb.image_size.1 as f32);
    let clip = |x: f32, y: f32| {
        let (x, y) = lb.image_from_letterbox(x, y);
        (x.clamp(0.0, w), y.clamp(0.0, h))
    };
    kept.into_iter()
        .map(|(score, (k, i), b)| {
            let win = &windows[k];
            let (x1, y1) = clip(b[0], b[1]);
            let (x2, y2) = clip(b[2], b[3]);
            // Keypoints are not clipped (Ultralytics leaves them; a wrist may lie below the frame).
            let mut kps = [[0f32; 3]; KEYPOINTS];
            for (j, kp) in kps.iter_mut().enumerate() {
                let (x, y) = (at(win, 5 + 3 * j, i) + win.offset.0, at(win, 6 + 3 * j, i) + win.offset.1);
                let (x, y) = lb.image_from_letterbox(x, y);
                *kp = [x, y, at(win, 7 + 3 * j, i)];
            }
            Person { box_in_image: [x1, y1, x2, y2], score, keypoints_in_image: kps }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decode_thresholds_suppresses_and_maps_back() {
        // Three anchors: two overlapping persons (scores 0.9, 0.8), one below threshold.
        let n = 3;
        let mut d = vec![0f32; 56 * n];
        let mut set = |c: usize, i: usize, v: f32| d[c * n + i] = v;
        for (i, (cx, score)) in [(100.0, 0.9), (102.0, 0.8), (200.0, 0.1)].into_iter().enumerate() {
            set(0, i, cx);
            set(1, i, 100.0);
            set(2, i, 40.0);
            set(3, i, 80.0);
            set(4, i, score);
            set(5, i, cx); // nose x
            set(6, i, 70.0);
            set(7, i, 0.95);
        }
        let lb = Letterbox { ratio: 0.5, left: 0.0, top: 40.0, image_size: (640, 480) };
        let p = decode(&d, n, &lb, 0.25, 0.7);
        assert_eq!(p.len(), 1, "the 0.8 box overlaps the 0.9 one by IoU 0.9");
        assert_eq!(p[0].score, 0.9);
        // Box (80, 60)-(120, 140) in letterbox pixels -> ((x - 0) / 0.5, (y - 40) / 0.5).
        assert_eq!(p[0].box_in_image, [160.0, 40.0, 240.0, 200.0]);
        assert_eq!(p[0].keypoints_in_image[0], [200.0, 60.0, 0.95]);
    }

    #[test]
    fn windows_shift_back_drop_cut_people_and_share_one_nms() {
        let n = 2;
        // Window A at (100, 50): a person at (40, 60) in window pixels, and one cut by its
        // right edge (x2 = 120 + 10 >= 128 - 2).
        let mut a = vec![0f32; 56 * n];
        let mut b = vec![0f32; 56];
        let set = |d: &mut Vec<f32>, n: usize, c: usize, i: usize, v: f32| d[c * n + i] = v;
        for (i, cx, score) in [(0, 40.0, 0.9), (1, 120.0, 0.95)] {
            set(&mut a, n, 0, i, cx);
            set(&mut a, n, 1, i, 60.0);
            set(&mut a, n, 2, i, 20.0);
            set(&mut a, n, 3, i, 40.0);
            set(&mut a, n, 4, i, score);
            set(&mut a, n, 5, i, cx);
            set(&mut a, n, 6, i, 50.0);
            set(&mut a, n, 7, i, 0.9);
        }
        // Window B at (120, 50) sees the first person again, a little lower in score.
        for (c, v) in [(0, 20.0), (1, 60.0), (2, 20.0), (3, 40.0), (4, 0.8), (5, 20.0), (6, 50.0), (7, 0.9)] {
            set(&mut b, 1, c, 0, v);
        }
        let lb = Letterbox { ratio: 1.0, left: 0.0, top: 0.0, image_size: (640, 480) };
        let wa = WindowOutput { data: &a, n, offset: (100.0, 50.0), inner_edges: [None, None, Some(128.0), None] };
        let wb = WindowOutput { data: &b, n: 1, offset: (120.0, 50.0), inner_edges: [None; 4] };
        let p = decode_windows(&[wa, wb], &lb, 0.25, 0.7);
        assert_eq!(p.len(), 1, "{p:?}");
        assert_eq!(p[0].score, 0.9);
        assert_eq!(p[0].box_in_image, [130.0, 90.0, 150.0, 130.0]);
        assert_eq!(p[0].keypoints_in_image[0], [140.0, 100.0, 0.9]);
        // Without the cutting edge the cut person (score 0.95) comes first.
        let wa = WindowOutput { inner_edges: [None; 4], ..wa };
        assert_eq!(decode_windows(&[wa, wb], &lb, 0.25, 0.7)[0].score, 0.95);
    }
}
