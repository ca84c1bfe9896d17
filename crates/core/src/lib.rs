//! The vocabulary every Beckon crate shares, and nothing else: what a person observation, a
//! frame and a session are; boxes and keypoints with their spaces in the names; the keypoint and
//! emotion orders; box overlap (IoU) and keypoint similarity (OKS); the models folder layout;
//! and the one atomic writer every output goes through.
//!
//! It depends on nothing but `serde`, so the live stages (perception, tracking, features,
//! models, runtime) get their types without linking the offline readers (zip, pickle, HDF5).

pub mod atomic;
pub mod geometry;
pub mod machine;
pub mod models_dir;
pub mod observation;

pub use geometry::{iou, oks, BoxInImage, KeypointsInImage};
pub use machine::Machine;
pub use models_dir::ModelsDir;
pub use observation::{FieldProblem, Frame, Observation, Session, SessionMeta, Track, EMOTIONS, EMOTION_NAMES, KEYPOINTS, KEYPOINT_NAMES};
