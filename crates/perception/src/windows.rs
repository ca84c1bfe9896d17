//! Pose on windows of the letterboxed frame around people found in an earlier frame: YOLO runs
//! on square cut-outs of the very input the whole-frame pass would see (same scale, same
//! pixels), so a tracked person is perceived as the whole frame would perceive them, for a
//! fraction of the pixels. Which frames get windows is the frame loop's choice.

use crate::image_ops::Letterbox;
use crate::yolo::Person;
use beckon_core::models_dir::YoloInput;

/// Where YOLO-pose looks in one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Regions {
    /// The whole frame.
    #[default]
    Frame,
    /// Windows around these boxes (image pixels, `[x1, y1, x2, y2]`): people found in an
    /// earlier frame. The whole frame when they do not fit in windows cheaper than it.
    Around(Vec<[f32; 4]>),
}

impl Regions {
    /// How many boxes it looks around.
    pub fn boxes(&self) -> usize {
        match self {
            Regions::Frame => 0,
            Regions::Around(b) => b.len(),
        }
    }
}

/// A window of the letterboxed input, in letterbox pixels, of a shape with a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// Left column.
    pub left: u32,
    /// Top row.
    pub top: u32,
    /// Width and height: a YOLO input the models folder has.
    pub shape: YoloInput,
}

impl Window {
    /// Pixels.
    fn area(&self) -> u32 {
        self.shape.width * self.shape.height
    }
}

/// Margin around a box, as a share of its width / height on each side: room for the motion of
/// the frames between the box and the window and for limbs the box did not cover.
pub const MARGIN_SHARE: f32 = 0.15;
/// Margin added to that, in letterbox pixels (small, distant people move by whole pixels).
pub const MARGIN_PX: f32 = 16.0;
/// Windows are used only while their pixels stay under this share of the whole input's.
pub const MAX_COST_SHARE: f32 = 0.75;
/// Window origins snap to the largest YOLO stride when that still covers the region, so the
/// window's grid is the whole frame's grid.
const STRIDE: u32 = 32;

/// Windows of `shapes` (YOLO inputs with a model) covering every box of `boxes_in_image` with
/// its margin, within the letterboxed image of `input`; `None` when the whole frame is cheaper
/// or a region fits no window. Regions are clipped to the image inside the letterbox (padding
/// holds no one); each takes the cheapest shape that holds it, and regions whose window
/// together costs no more than their windows apart share one.
pub fn plan(boxes_in_image: &[[f32; 4]], lb: &Letterbox, input: YoloInput, shapes: &[YoloInput]) -> Option<Vec<Window>> {
    // Only windows that can pay: within the input and under its cost bound; cheapest first.
    let budget = MAX_COST_SHARE * (input.width * input.height) as f32;
    let mut shapes: Vec<YoloInput> = shapes
        .iter()
        .copied()
        .filter(|s| s.width <= input.width && s.height <= input.height && ((s.width * s.height) as f32) < budget)
        .collect();
    shapes.sort_by_key(|s| (s.width * s.height, s.width));
    let shape_for = |r: &[f32; 4]| shapes.iter().copied().find(|s| s.width as f32 >= r[2] - r[0] && s.height as f32 >= r[3] - r[1]);
    let area = |s: YoloInput| s.width * s.height;
    if boxes_in_image.is_empty() || shapes.is_empty() {
        return None;
    }
    let content = lb.content();
    let mut regions: Vec<[f32; 4]> = boxes_in_image
        .iter()
        .filter(|b| b.iter().all(|v| v.is_finite()))
        .map(|b| {
            let [x1, y1, x2, y2] = b.map(|v| v * lb.ratio);
            let [x1, y1, x2, y2] = widened([x1 + lb.left, y1 + lb.top, x2 + lb.left, y2 + lb.top]);
            [x1.max(content[0]), y1.max(content[1]), x2.min(content[2]), y2.min(content[3])]
        })
        .filter(|r| r[2] > r[0] && r[3] > r[1])
        .collect();
    if regions.is_empty() {
        return None;
    }
    regions.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    // Each region its own window, then, in left-to-right order, the first pair whose one window
    // costs no more than their two is merged, until no pair is.
    let mut groups: Vec<([f32; 4], YoloInput)> = regions.into_iter().map(|r| Some((r, shape_for(&r)?))).collect::<Option<_>>()?;
    'merging: loop {
        for i in 0..groups.len() {
            for j in i + 1..groups.len() {
                let u = union(&groups[i].0, &groups[j].0);
                if let Some(both) = shape_for(&u).filter(|&b| area(b) <= area(groups[i].1) + area(groups[j].1)) {
                    groups[i] = (u, both);
                    groups.remove(j);
                    continue 'merging;
                }
            }
        }
        break;
    }
    // One window around everyone can beat the pairwise groups (three people in a row).
    let all = groups.iter().fold([f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY], |u, (g, _)| union(&u, g));
    if let Some(one) = shape_for(&all).filter(|&o| area(o) < groups.iter().map(|(_, s)| area(*s)).sum::<u32>()) {
        groups = vec![(all, one)];
    }
    let mut windows = Vec::with_capacity(groups.len());
    for (g, shape) in groups {
        let left = place(g[0], g[2], shape.width, input.width);
        let top = place(g[1], g[3], shape.height, input.height);
        windows.push(Window { left, top, shape });
    }
    let cost: f32 = windows.iter().map(|w| w.area() as f32).sum();
    (cost < budget).then_some(windows)
}

/// The people of `found` whose box centre lies in one of `given` (image pixels) widened by the
/// margin: windows re-find the people they were planned around; anyone else in them (a
/// passer-by at a window's edge, a low-score figure the whole frame did not report) waits for
/// the next whole frame, so no track starts from a window.
pub fn near_given(found: Vec<Person>, given: &[[f32; 4]]) -> Vec<Person> {
    // The margin in image pixels here: the check is coarse on purpose.
    let near: Vec<[f32; 4]> = given.iter().map(|g| widened(*g)).collect();
    found
        .into_iter()
        .filter(|p| {
            let (cx, cy) = ((p.box_in_image[0] + p.box_in_image[2]) / 2.0, (p.box_in_image[1] + p.box_in_image[3]) / 2.0);
            near.iter().any(|g| cx >= g[0] && cx <= g[2] && cy >= g[1] && cy <= g[3])
        })
        .collect()
}

/// `b` with the margin on every side ([`MARGIN_SHARE`] of its size + [`MARGIN_PX`]).
fn widened(b: [f32; 4]) -> [f32; 4] {
    let (mx, my) = (MARGIN_SHARE * (b[2] - b[0]) + MARGIN_PX, MARGIN_SHARE * (b[3] - b[1]) + MARGIN_PX);
    [b[0] - mx, b[1] - my, b[2] + mx, b[3] + my]
}

/// The smallest box holding `a` and `b`.
fn union(a: &[f32; 4], b: &[f32; 4]) -> [f32; 4] {
    [a[0].min(b[0]), a[1].min(b[1]), a[2].max(b[2]), a[3].max(b[3])]
}

/// Origin of a `side` window over `[lo, hi]` within `0..extent`: centred, then snapped to the
/// stride when the snapped window still covers the span.
fn place(lo: f32, hi: f32, side: u32, extent: u32) -> u32 {
    let max_origin = extent - side;
    let centred = (((lo + hi) / 2.0 - side as f32 / 2.0).round().max(0.0) as u32).min(max_origin);
    let covers = |o: u32| o as f32 <= lo.floor() && (o + side) as f32 >= hi.ceil();
    let down = centred / STRIDE * STRIDE;
    let up = (down + STRIDE).min(max_origin);
    [down, up].into_iter().find(|&o| covers(o)).unwrap_or(centred)
}

/// Which frames YOLO sees whole (`--pose-windows`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Looking {
    /// Every frame whole (the paper's pipeline).
    #[default]
    WholeFrames,
    /// Frame `k` whole when `k % whole_every == 0`, else windows around the people of frame
    /// `k - LAG_FRAMES` ([`regions_for`]).
    Windows {
        /// Whole frames are this many frames apart (at least 1; 1 is every frame).
        whole_every: u32,
    },
}

impl Looking {
    /// `N` of `--pose-windows N`; `None` when every frame is whole.
    pub fn whole_every(self) -> Option<u32> {
        match self {
            Looking::Windows { whole_every } => Some(whole_every),
            Looking::WholeFrames => None,
        }
    }
}

/// Windows come from the people of this many frames before: with two frames perceived at once
/// the frame before is still in flight, and a lag fixed here (not the worker count's) keeps
/// the results of one and of two workers the same.
pub const LAG_FRAMES: u64 = 2;

/// What a frame's pose gave, for the frames after it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Looked {
    /// The people's boxes (image pixels).
    pub boxes: Vec<[f32; 4]>,
    /// Windows it ran on (0: the whole frame).
    pub windows: usize,
    /// Boxes it was given to look around.
    pub given: usize,
}

/// Where frame `k` looks, from what frame `k - LAG_FRAMES` gave (`None`: not perceived, e.g.
/// the first frames). The whole frame on schedule, when nobody was there (a newcomer is found
/// at once), and when windows lost someone they were given (the tracker is unsure).
pub fn regions_for(looking: Looking, k: u64, before: Option<&Looked>) -> Regions {
    let Looking::Windows { whole_every } = looking else { return Regions::Frame };
    match before {
        _ if k.is_multiple_of(u64::from(whole_every.max(1))) => Regions::Frame,
        Some(b) if !b.boxes.is_empty() && (b.windows == 0 || b.boxes.len() >= b.given) => Regions::Around(b.boxes.clone()),
        _ => Regions::Frame,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 640 x 480 into the 640 square: scale 1, 80 rows of padding above.
    fn lb() -> Letterbox {
        Letterbox { ratio: 1.0, left: 0.0, top: 80.0, image_size: (640, 480) }
    }

    const SIDES: [YoloInput; 3] =
        [YoloInput { width: 320, height: 320 }, YoloInput { width: 480, height: 480 }, YoloInput { width: 640, height: 640 }];

    #[test]
    fn a_small_person_gets_one_small_window_on_the_stride_grid() {
        let w = plan(&[[300.0, 200.0, 360.0, 350.0]], &lb(), YoloInput::square(640), &SIDES).unwrap();
        assert_eq!(w.len(), 1);
        let w = w[0];
        assert_eq!(w.shape, YoloInput::square(320));
        assert_eq!((w.left % 32, w.top % 32), (0, 0), "{w:?}");
        // The box with its margin (in letterbox rows: +80) lies inside the window.
        let (mx, my) = (0.15 * 60.0 + 16.0, 0.15 * 150.0 + 16.0);
        assert!(w.left as f32 <= 300.0 - mx && (w.left + 320) as f32 >= 360.0 + mx, "{w:?}");
        assert!(w.top as f32 <= 280.0 - my && (w.top + 320) as f32 >= 430.0 + my, "{w:?}");
    }

    #[test]
    fn a_person_as_tall_as_the_frame_fits_the_image_rows_of_a_larger_window() {
        // 470 px tall: with margins it would not fit 480, but the margin stops at the image.
        let w = plan(&[[100.0, 10.0, 400.0, 480.0]], &lb(), YoloInput::square(640), &SIDES).unwrap();
        assert_eq!(w.len(), 1);
        assert_eq!(w[0].shape, YoloInput::square(480));
        assert_eq!(w[0].top, 80, "covers image rows 0..480 exactly: {w:?}");
    }

    #[test]
    fn near_people_share_a_window_far_ones_do_not_and_too_many_pixels_mean_the_frame() {
        let near = [[100.0, 200.0, 140.0, 300.0], [170.0, 210.0, 210.0, 310.0]];
        assert_eq!(plan(&near, &lb(), YoloInput::square(640), &SIDES).unwrap().len(), 1);
        let far = [[20.0, 200.0, 60.0, 300.0], [560.0, 200.0, 600.0, 300.0]];
        let w = plan(&far, &lb(), YoloInput::square(640), &SIDES).unwrap();
        assert_eq!(w.iter().map(|w| w.shape.width).collect::<Vec<_>>(), [320, 320]);
        // Three far apart: 3 x 320^2 = 0.75 of 640^2, not cheaper than the frame.
        let three = [[20.0, 200.0, 60.0, 300.0], [300.0, 200.0, 340.0, 300.0], [560.0, 200.0, 600.0, 300.0]];
        assert_eq!(plan(&three, &lb(), YoloInput::square(640), &SIDES), None);
        // Two far apart in height but near in x: one 480 window costs more than two 320s.
        let stacked = [[100.0, 0.0, 140.0, 100.0], [100.0, 380.0, 140.0, 480.0]];
        assert_eq!(plan(&stacked, &lb(), YoloInput::square(640), &SIDES).unwrap().len(), 2);
        // Wider than the largest window that pays (480; 640 is the frame itself): the frame.
        assert_eq!(plan(&[[0.0, 100.0, 600.0, 300.0]], &lb(), YoloInput::square(640), &SIDES), None);
        assert_eq!(plan(&[], &lb(), YoloInput::square(640), &SIDES), None);
        // With a wide window installed, three people in a row share a 640 x 384 strip.
        let wide = [SIDES[0], SIDES[1], YoloInput { width: 640, height: 384 }];
        let w = plan(&three, &lb(), YoloInput::square(640), &wide).unwrap();
        assert_eq!(w.len(), 1);
        assert_eq!(w[0].shape, YoloInput { width: 640, height: 384 });
        assert_eq!(plan(&[[f32::NAN, 0.0, 1.0, 1.0]], &lb(), YoloInput::square(640), &SIDES), None);
    }

    #[test]
    fn windows_keep_only_people_near_the_boxes_they_were_given() {
        let person = |b: [f32; 4]| Person { box_in_image: b, score: 0.9, keypoints_in_image: [[0.0; 3]; beckon_core::KEYPOINTS] };
        let given = [[100.0, 100.0, 140.0, 200.0]];
        // Moved right by 30 px: the centre (150) is within 140 + 0.15 * 40 + 16 = 162.
        let moved = person([130.0, 100.0, 170.0, 200.0]);
        let stranger = person([300.0, 100.0, 340.0, 200.0]);
        assert_eq!(near_given(vec![moved.clone(), stranger], &given), vec![moved]);
    }

    #[test]
    fn whole_frames_on_schedule_when_nobody_was_there_and_when_windows_lost_someone() {
        let looking = Looking::Windows { whole_every: 4 };
        let b = [[1.0, 2.0, 3.0, 4.0]];
        let whole = |boxes: &[[f32; 4]], windows, given| Looked { boxes: boxes.to_vec(), windows, given };
        assert_eq!(regions_for(looking, 5, Some(&whole(&b, 0, 0))), Regions::Around(b.to_vec()));
        assert_eq!(regions_for(looking, 5, Some(&whole(&b, 1, 1))), Regions::Around(b.to_vec()));
        assert_eq!(regions_for(looking, 8, Some(&whole(&b, 0, 0))), Regions::Frame, "on schedule");
        assert_eq!(regions_for(looking, 5, None), Regions::Frame);
        assert_eq!(regions_for(looking, 5, Some(&whole(&[], 0, 0))), Regions::Frame, "nobody");
        assert_eq!(regions_for(looking, 5, Some(&whole(&b, 1, 2))), Regions::Frame, "lost one");
        assert_eq!(regions_for(Looking::WholeFrames, 5, Some(&whole(&b, 0, 0))), Regions::Frame);
        assert_eq!(regions_for(Looking::Windows { whole_every: 1 }, 5, Some(&whole(&b, 0, 0))), Regions::Frame);
    }
}
