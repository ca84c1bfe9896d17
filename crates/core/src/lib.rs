//! The vocabulary every Beckon crate shares, and nothing else: what a person observation, a
//! frame and a session are; boxes and keypoints with their spaces in the names; the keypoint and
//! emotion orders; box overlap (IoU) and keypoint similarity (OKS); the models folder layout;
//! the rates taken when none is stated and the frame <-> seconds conversions (`time`); the one
//! seeded random generator (`rng`); and the one atomic writer every output goes through.
//!
//! It depends on nothing but `serde`, so the live stages (perception, tracking, features,
//! models, runtime) get their types without linking the offline readers (zip, pickle, HDF5).

pub mod atomic;
pub mod geometry;
pub mod machine;
pub mod models_dir;
pub mod observation;
pub mod rng;
pub mod time;

pub use geometry::{iou, oks, BoxInImage, KeypointsInImage};
pub use machine::Machine;
pub use models_dir::ModelsDir;
pub use observation::{
    median_of, FieldProblem, Frame, Observation, Session, SessionMeta, Track, EMOTIONS, EMOTION_NAMES, KEYPOINTS, KEYPOINT_NAMES,
};

/// Characters of an id that a message shows; the rest is cut (`…`).
pub const SHOWN_ID_CHARS: usize = 80;

/// An id as an error message shows it: on one line (control characters escaped, as Rust
/// escapes them), quoted, and cut after [`SHOWN_ID_CHARS`] characters.
pub fn escaped_id(id: &str) -> String {
    let mut out = String::from("`");
    for (i, c) in id.chars().enumerate() {
        if i == SHOWN_ID_CHARS {
            out.push('…');
            break;
        }
        if c.is_control() {
            out.extend(c.escape_debug());
        } else {
            out.push(c);
        }
    }
    out.push('`');
    out
}

#[cfg(test)]
mod id_tests {
    #[test]
    fn ids_are_shown_on_one_line_and_cut() {
        assert_eq!(super::escaped_id("20250507_120000"), "`20250507_120000`");
        assert_eq!(super::escaped_id("a\nb\u{7}"), "`a\\nb\\u{7}`");
        let long = super::escaped_id(&"x".repeat(5000));
        assert_eq!(long.chars().count(), 80 + 3);
    }
}
