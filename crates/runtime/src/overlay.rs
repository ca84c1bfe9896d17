//! The annotated frame: per person the box, the skeleton and an intent bar, coloured like the
//! paper's deployment figure — grey for low intent, yellow for transitional, green for intent —
//! and, for a recorded session, its label as a band under the box.

use beckon_core::Observation;
use image::{Rgb, RgbImage};

use crate::TrackState;

/// Grey: probability below half of tau (or no probability yet).
pub const LOW: Rgb<u8> = Rgb([160, 160, 160]);
/// Yellow: between tau / 2 and tau, or above tau while the rule has not fired yet.
pub const TRANSITIONAL: Rgb<u8> = Rgb([240, 200, 0]);
/// Green: the track is engaged.
pub const INTENT: Rgb<u8> = Rgb([0, 200, 70]);

/// Blue band under a box: the recording labels this person as intending to interact (replay).
pub const LABEL_INTENT: Rgb<u8> = Rgb([60, 140, 255]);
/// Dark band under a box: labelled without intent.
pub const LABEL_NONE: Rgb<u8> = Rgb([70, 70, 70]);

/// COCO skeleton: pairs of keypoint indices.
const LIMBS: [(usize, usize); 16] = [
    (5, 7),
    (7, 9),
    (6, 8),
    (8, 10),
    (5, 6),
    (5, 11),
    (6, 12),
    (11, 12),
    (11, 13),
    (13, 15),
    (12, 14),
    (14, 16),
    (0, 1),
    (0, 2),
    (1, 3),
    (2, 4),
];

/// The colour of a track's state.
pub fn state_colour(state: &TrackState, tau: f32) -> Rgb<u8> {
    match state.probability {
        _ if state.engaged => INTENT,
        Some(p) if p >= 0.5 * tau => TRANSITIONAL,
        _ => LOW,
    }
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn fill(img: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb<u8>) {
    // Clipped first, so a huge box costs no more than the image.
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    for y in y0.min(y1).max(0)..=y0.max(y1).min(h - 1) {
        for x in x0.min(x1).max(0)..=x0.max(x1).min(w - 1) {
            put(img, x, y, c);
        }
    }
}

/// A line `width` pixels thick (Bresenham, with a square brush).
fn line(img: &mut RgbImage, (x0, y0): (f32, f32), (x1, y1): (f32, f32), width: i64, c: Rgb<u8>) {
    if !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
        return;
    }
    // Endpoints far outside are pulled in (keeps the walk short; such lines leave the image anyway).
    let m = (img.width() + img.height()) as f32;
    let clamp = |v: f32| v.clamp(-m, 2.0 * m).round() as i64;
    let (mut x, mut y) = (clamp(x0), clamp(y0));
    let (xe, ye) = (clamp(x1), clamp(y1));
    let (dx, dy) = ((xe - x).abs(), -(ye - y).abs());
    let (sx, sy) = (if x < xe { 1 } else { -1 }, if y < ye { 1 } else { -1 });
    let mut err = dx + dy;
    let r = width / 2;
    // Bounded: at most dx + dy + 1 steps.
    for _ in 0..=(dx - dy) {
        fill(img, x - r, y - r, x + r, y + r, c);
        if x == xe && y == ye {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// 3 x 5 bitmaps of the digits, one row per 3 bits.
const DIGITS: [[u8; 5]; 10] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 7, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
];

/// A number in the small digit font, `scale` pixels per dot, top-left at (x, y).
fn number(img: &mut RgbImage, x: i64, y: i64, n: u32, scale: i64, c: Rgb<u8>) {
    for (k, ch) in n.to_string().bytes().enumerate() {
        let d = &DIGITS[usize::from(ch - b'0')];
        for (row, bits) in d.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    let (px, py) = (x + (k as i64 * 4 + col) * scale, y + row as i64 * scale);
                    fill(img, px, py, px + scale - 1, py + scale - 1, c);
                }
            }
        }
    }
}

/// Draws every tracked person of this frame onto `img`.
pub fn draw_overlay(img: &mut RgbImage, observations: &[Observation], states: &[TrackState], tau: f32) {
    for s in states {
        let colour = state_colour(s, tau);
        let [x0, y0, x1, y1] = s.box_in_image;
        for (a, b) in [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))] {
            line(img, a, b, 3, colour);
        }
        if let Some(o) = observations.iter().find(|o| o.track == Some(s.track)) {
            for (a, b) in LIMBS {
                let (p, q) = (o.keypoints_in_image[a], o.keypoints_in_image[b]);
                if p[2] > 0.5 && q[2] > 0.5 {
                    line(img, (p[0], p[1]), (q[0], q[1]), 2, colour);
                }
            }
            // A recorded session's label, as a band under the box (live frames have none).
            if let Some(label) = o.label {
                let by = y1.round() as i64 + 3;
                fill(img, x0.round() as i64, by, x1.round() as i64, by + 5, if label { LABEL_INTENT } else { LABEL_NONE });
            }
        }
        // The intent bar above the box: dark background, filled to p, a tick at tau.
        let (bx0, bx1) = (x0.round() as i64, x1.round() as i64);
        let by = (y0.round() as i64 - 12).max(0);
        fill(img, bx0, by, bx1, by + 7, Rgb([30, 30, 30]));
        if let Some(p) = s.probability {
            let w = ((bx1 - bx0) as f32 * p.clamp(0.0, 1.0)).round() as i64;
            if w > 0 {
                fill(img, bx0, by + 1, bx0 + w, by + 6, colour);
            }
        }
        let tick = bx0 + ((bx1 - bx0) as f32 * tau.clamp(0.0, 1.0)).round() as i64;
        fill(img, tick, by, tick, by + 7, Rgb([255, 255, 255]));
        number(img, bx0 + 3, (y0.round() as i64) + 4, s.track, 2, colour);
    }
}

/// Where a person's face is for blurring: the face box from the head keypoints (as the
/// emotion stage finds it) widened by a quarter, else — head unseen — the top fifth of the
/// person's box, which holds the head of a standing person. Image pixels, clipped to `size`.
pub fn face_region(obs: &Observation, size: (u32, u32)) -> Option<[u32; 4]> {
    let [x1, y1, x2, y2] = obs.box_in_image;
    let region = match beckon_perception::face_box_from_keypoints(&obs.keypoints_in_image) {
        Some([a, b, c, d]) => {
            let (mx, my) = (0.125 * (c - a), 0.125 * (d - b));
            [a - mx, b - my, c + mx, d + my]
        }
        None => [x1, y1, x2, y1 + 0.2 * (y2 - y1)],
    };
    let clip = |v: f32, hi: u32| v.max(0.0).min(hi as f32) as u32;
    let [a, b, c, d] = [clip(region[0], size.0), clip(region[1], size.1), clip(region[2].ceil(), size.0), clip(region[3].ceil(), size.1)];
    (c > a && d > b).then_some([a, b, c, d])
}

/// `image` as every output that shows people's frames shows it: faces blurred first when asked,
/// then the overlay drawn.
pub fn annotate(image: &mut RgbImage, observations: &[Observation], states: &[TrackState], tau: f32, blur: bool) {
    if blur {
        blur_faces(image, observations);
    }
    draw_overlay(image, observations, states, tau);
}

/// [`annotate`]d, then encoded as a JPEG of `quality` (1-100); `None` if encoding failed.
pub fn annotated_jpeg(
    image: &mut RgbImage,
    observations: &[Observation],
    states: &[TrackState],
    tau: f32,
    blur: bool,
    quality: u8,
) -> Option<Vec<u8>> {
    annotate(image, observations, states, tau, blur);
    let mut jpeg = Vec::with_capacity(64 * 1024);
    let encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, quality);
    image.write_with_encoder(encoder).ok().map(|()| jpeg)
}

/// Copies `image` into `canvas`, reusing its buffer when the size is the same (a clone would
/// allocate for every frame).
pub fn copy_into(canvas: &mut RgbImage, image: &RgbImage) {
    if canvas.dimensions() == image.dimensions() {
        canvas.copy_from_slice(image.as_raw());
    } else {
        *canvas = image.clone();
    }
}

/// Blurs every person's face in `img` beyond recognition, in place, before anything is drawn
/// or encoded: each face region (see [`face_region`]) becomes a mosaic of blocks of a sixth of
/// its shorter side (at least 6 px), each the mean colour of its pixels. Pixels outside the
/// regions are untouched.
pub fn blur_faces(img: &mut RgbImage, observations: &[Observation]) {
    let size = img.dimensions();
    for obs in observations {
        let Some([x0, y0, x1, y1]) = face_region(obs, size) else { continue };
        let block = ((x1 - x0).min(y1 - y0) / 6).max(6);
        let mut by = y0;
        while by < y1 {
            let mut bx = x0;
            let ey = (by + block).min(y1);
            while bx < x1 {
                let ex = (bx + block).min(x1);
                let mut sum = [0u64; 3];
                for y in by..ey {
                    for x in bx..ex {
                        let p = img.get_pixel(x, y).0;
                        (0..3).for_each(|c| sum[c] += u64::from(p[c]));
                    }
                }
                let n = u64::from((ex - bx) * (ey - by)).max(1);
                let mean = Rgb(sum.map(|s| (s / n) as u8));
                for y in by..ey {
                    for x in bx..ex {
                        img.put_pixel(x, y, mean);
                    }
                }
                bx = ex;
            }
            by = ey;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::EngagementPhase;

    fn state(p: Option<f32>, engaged: bool) -> TrackState {
        TrackState { track: 7, probability: p, engaged, phase: EngagementPhase::Unknown, box_in_image: [10.0, 20.0, 50.0, 90.0] }
    }

    /// High-frequency energy: the sum of squared differences between horizontal neighbours.
    fn detail(img: &RgbImage, [x0, y0, x1, y1]: [u32; 4]) -> f64 {
        let mut e = 0.0;
        for y in y0..y1 {
            for x in x0..x1.saturating_sub(1) {
                let (a, b) = (img.get_pixel(x, y).0, img.get_pixel(x + 1, y).0);
                e += (0..3).map(|c| (f64::from(a[c]) - f64::from(b[c])).powi(2)).sum::<f64>();
            }
        }
        e
    }

    #[test]
    fn faces_are_blurred_and_nothing_else() {
        // A fine pattern everywhere (a "sharp face" and a sharp background alike).
        let mut img = RgbImage::from_fn(320, 240, |x, y| {
            let v = if (x / 2 + y / 3) % 2 == 0 { 230 } else { 20 };
            Rgb([v, (x * 7 % 256) as u8, (y * 5 % 256) as u8])
        });
        let original = img.clone();
        // A person whose nose, eyes and ears are seen.
        let mut kps = [[0f32; 3]; beckon_core::KEYPOINTS];
        for (k, x, y) in [(0, 160.0, 60.0), (1, 155.0, 57.0), (2, 165.0, 57.0), (3, 147.5, 60.0), (4, 172.5, 60.0)] {
            kps[k] = [x, y, 0.9];
        }
        let person = Observation {
            track: Some(1),
            box_in_image: [130.0, 40.0, 190.0, 220.0],
            score: None,
            keypoints_in_image: kps,
            emotion: None,
            label: None,
        };
        let region = face_region(&person, img.dimensions()).unwrap();
        // Side 1.6 x 25 = 40 around (160, 58.5 + 0.05 x 40): [140, 40.5, 180, 80.5], widened by 5 px.
        assert_eq!(region, [135, 35, 185, 86], "the face box widened by a quarter");
        blur_faces(&mut img, std::slice::from_ref(&person));
        // Outside the region: every pixel as it was.
        for (x, y, p) in img.enumerate_pixels() {
            let inside = (region[0]..region[2]).contains(&x) && (region[1]..region[3]).contains(&y);
            if !inside {
                assert_eq!(*p, *original.get_pixel(x, y), "({x}, {y}) changed outside the face");
            }
        }
        // Inside: most of its detail is gone (the mosaic keeps only block edges).
        let (before, after) = (detail(&original, region), detail(&img, region));
        assert!(after < before / 10.0, "detail in the face {after} vs {before} before: not blurred enough");
        // No head keypoints: the top fifth of the box.
        let headless = Observation { keypoints_in_image: [[0.0; 3]; beckon_core::KEYPOINTS], ..person };
        assert_eq!(face_region(&headless, (320, 240)), Some([130, 40, 190, 76]));
    }

    #[test]
    fn colours_follow_the_state() {
        assert_eq!(state_colour(&state(None, false), 0.5), LOW);
        assert_eq!(state_colour(&state(Some(0.1), false), 0.5), LOW);
        assert_eq!(state_colour(&state(Some(0.3), false), 0.5), TRANSITIONAL);
        assert_eq!(state_colour(&state(Some(0.9), false), 0.5), TRANSITIONAL);
        assert_eq!(state_colour(&state(Some(0.2), true), 0.5), INTENT);
    }

    #[test]
    fn the_box_outline_and_bar_are_drawn_and_nothing_outside_the_image_panics() {
        let mut img = RgbImage::new(100, 100);
        draw_overlay(&mut img, &[], &[state(Some(1.0), true)], 0.5);
        assert_eq!(*img.get_pixel(30, 20), INTENT, "top edge");
        assert_eq!(*img.get_pixel(10, 60), INTENT, "left edge");
        assert_eq!(*img.get_pixel(20, 12), INTENT, "bar filled at p = 1");
        assert_eq!(*img.get_pixel(30, 12), Rgb([255, 255, 255]), "the tick at tau");
        assert_eq!(*img.get_pixel(30, 60), Rgb([0, 0, 0]), "inside is untouched");
        // A labelled observation gets its band under the box.
        let mut obs = beckon_core::Observation {
            track: Some(7),
            box_in_image: [10.0, 20.0, 50.0, 90.0],
            score: None,
            keypoints_in_image: [[0.0; 3]; beckon_core::KEYPOINTS],
            emotion: None,
            label: Some(true),
        };
        draw_overlay(&mut img, std::slice::from_ref(&obs), &[state(Some(1.0), true)], 0.5);
        assert_eq!(*img.get_pixel(30, 95), LABEL_INTENT);
        obs.label = Some(false);
        draw_overlay(&mut img, &[obs], &[state(Some(1.0), true)], 0.5);
        assert_eq!(*img.get_pixel(30, 95), LABEL_NONE);
        // Boxes partly or wholly outside, and non-finite keypoints, are clipped, not panics.
        let mut far = state(Some(0.7), false);
        far.box_in_image = [-50.0, -40.0, 500.0, 1e12];
        draw_overlay(&mut img, &[], &[far], 0.5);
    }
}
