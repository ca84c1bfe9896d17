//! Model weights from the files registry packages ship, turned into ONNX graphs that both of
//! Beckon's engines run — no torch, no tensorflow, no Python.
//!
//! - [`yolo`]: Ultralytics YOLO-pose `.pt` (zip + data-only pickle + fp16 storages).
//! - [`onnx`]: the small protobuf writer both converters emit through.

pub mod onnx;
pub mod yolo;

pub use yolo::yolo_pose_to_onnx;

/// What can go wrong converting weights.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The PyTorch container or its pickle.
    #[error(transparent)]
    Torch(#[from] beckon_formats::TorchError),
    /// The model tree is not what the converter knows, with the module path.
    #[error("unexpected model layout at {0}")]
    Layout(String),
}
