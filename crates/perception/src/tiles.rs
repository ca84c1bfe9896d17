//! Tiled detection for far-field cameras (SAHI-style): besides the whole frame, YOLO sees
//! overlapping tiles of it, each letterboxed to the same input and so enlarged, which finds
//! people too small for the whole frame's scale. People a tile's inner edge cuts are left to
//! the tile beside it or the whole frame; the whole frame's people all stay, and a tile's is added
//! only when it is nobody already kept, nor part of one.

use beckon_core::iou;

use crate::yolo::Person;

/// A grid of tiles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tiles {
    /// Tiles across.
    pub columns: u32,
    /// Tiles down.
    pub rows: u32,
}

/// How much neighbouring tiles overlap, as a share of a tile's side: a person up to this share
/// of a tile wide lies whole in one of them.
pub const OVERLAP_SHARE: f32 = 0.2;

/// IoU above which a tile's person and another's (or the whole frame's) are one person: lower
/// than YOLO's own 0.7, since the same person at two scales gives boxes that differ more.
pub const MERGE_IOU: f32 = 0.55;

impl Tiles {
    /// Parses `COLSxROWS` (e.g. `2x2`), each 1 to 4.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (c, r) = s.split_once(['x', 'X']).ok_or_else(|| format!("`{s}`: expected COLSxROWS, e.g. 2x2"))?;
        let n = |v: &str| v.trim().parse::<u32>().ok().filter(|n| (1..=4).contains(n));
        match (n(c), n(r)) {
            (Some(columns), Some(rows)) if columns * rows > 1 => Ok(Self { columns, rows }),
            _ => Err(format!("`{s}`: tiles across and down are 1 to 4 each, more than one tile in all")),
        }
    }

    /// The tiles of a `width` x `height` image, `[x, y, w, h]` in image pixels, row by row.
    pub fn rects(&self, width: u32, height: u32) -> Vec<[u32; 4]> {
        let side = |extent: u32, n: u32| -> u32 {
            // n tiles of side t overlapping by OVERLAP_SHARE x t cover n t - (n - 1) o t = extent.
            let t = extent as f32 / (n as f32 - (n as f32 - 1.0) * OVERLAP_SHARE);
            (t.ceil() as u32).clamp(1, extent)
        };
        let (tw, th) = (side(width, self.columns), side(height, self.rows));
        let origin =
            |i: u32, n: u32, t: u32, extent: u32| if n == 1 { 0 } else { ((extent - t) as f32 * i as f32 / (n - 1) as f32).round() as u32 };
        let mut out = Vec::new();
        for r in 0..self.rows {
            for c in 0..self.columns {
                out.push([origin(c, self.columns, tw, width), origin(r, self.rows, th, height), tw, th]);
            }
        }
        out
    }
}

/// `person` found in a tile at `(x, y)` of the image, moved to image pixels.
pub fn shifted(mut person: Person, (x, y): (u32, u32)) -> Person {
    let (dx, dy) = (x as f32, y as f32);
    person.box_in_image =
        [person.box_in_image[0] + dx, person.box_in_image[1] + dy, person.box_in_image[2] + dx, person.box_in_image[3] + dy];
    for k in &mut person.keypoints_in_image {
        k[0] += dx;
        k[1] += dy;
    }
    person
}

/// Share of the smaller of two boxes inside the other above which a tile's person is part of
/// one already kept (the tile saw a person's legs or torso the whole frame saw whole).
pub const MERGE_INSIDE: f32 = 0.6;

/// The whole frame's people, all of them, then the tiles' in score order, each kept only when
/// it overlaps no kept person by more than [`MERGE_IOU`] and lies no more than [`MERGE_INSIDE`]
/// inside one (or one inside it).
pub fn merge(whole: Vec<Person>, mut tiled: Vec<Person>) -> Vec<Person> {
    tiled.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept = whole;
    for p in tiled {
        if kept
            .iter()
            .all(|k| iou(&k.box_in_image, &p.box_in_image) <= MERGE_IOU && inside(&k.box_in_image, &p.box_in_image) <= MERGE_INSIDE)
        {
            kept.push(p);
        }
    }
    kept
}

/// The intersection of `a` and `b` over the smaller one's area.
fn inside(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let (w, h) = ((a[2].min(b[2]) - a[0].max(b[0])).max(0.0), (a[3].min(b[3]) - a[1].max(b[1])).max(0.0));
    let area = |r: &[f32; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let smaller = area(a).min(area(b));
    if smaller > 0.0 {
        w * h / smaller
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_cover_the_image_with_their_overlap() {
        let t = Tiles::parse("2x2").unwrap();
        let r = t.rects(768, 576);
        assert_eq!(r.len(), 4);
        // Side 768 / 1.8 = 426.7 -> 427; the second starts at 768 - 427 = 341 (an 86 px overlap).
        assert_eq!(r[0], [0, 0, 427, 320]);
        assert_eq!(r[3], [341, 256, 427, 320]);
        assert!(r.iter().all(|&[x, y, w, h]| x + w <= 768 && y + h <= 576));
        assert_eq!(Tiles::parse("3x1").unwrap().rects(900, 300).iter().map(|r| r[0]).collect::<Vec<_>>(), [0, 277, 553]);
        assert!(Tiles::parse("1x1").is_err() && Tiles::parse("5x2").is_err() && Tiles::parse("2").is_err());
    }

    #[test]
    fn a_person_found_twice_or_in_part_is_kept_once() {
        let p = |b: [f32; 4], score: f32| Person { box_in_image: b, score, keypoints_in_image: [[0.0; 3]; beckon_core::KEYPOINTS] };
        let whole = p([100.0, 100.0, 140.0, 200.0], 0.4);
        let again = shifted(p([48.0, 98.0, 90.0, 202.0], 0.8), (50, 0));
        assert_eq!(again.box_in_image, [98.0, 98.0, 140.0, 202.0]);
        // The same person's legs, found by a tile: inside the whole frame's box.
        let legs = p([102.0, 150.0, 138.0, 200.0], 0.6);
        let small = p([300.0, 100.0, 320.0, 140.0], 0.5);
        let kept = merge(vec![whole.clone()], vec![again, legs, small.clone()]);
        assert_eq!(kept, vec![whole, small]);
    }
}
