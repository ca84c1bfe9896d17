//! Model weights from the files registry packages ship, turned into ONNX graphs that both of
//! Beckon's engines run — no torch, no tensorflow, no Python.
//!
//! - [`yolo`]: Ultralytics YOLO-pose `.pt` (zip + data-only pickle + fp16 storages).
//! - [`keras`]: Keras 2 `.hdf5` (the HDF5 subset h5py writes).
//! - [`tflite`]: TensorFlow Lite float models (BlazeFace from `mediapipe`).
//! - [`onnx`]: the small protobuf writer both converters emit through.

pub mod keras;
pub mod onnx;
pub mod tf;
pub mod tflite;
pub mod yolo;

pub use keras::keras_to_onnx;
pub use tflite::tflite_to_onnx;
pub use yolo::yolo_pose_to_onnx;

/// A weight tensor read from a file: its shape and its values, row-major.
pub type Weight = (Vec<usize>, Vec<f32>);

/// What can go wrong converting weights.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The PyTorch container or its pickle.
    #[error(transparent)]
    Torch(#[from] beckon_formats::TorchError),
    /// The HDF5 container.
    #[error("hdf5: {0}")]
    Hdf5(#[from] beckon_formats::Hdf5Error),
    /// The model tree is not what the converter knows, with the module path.
    #[error("unexpected model layout at {0}")]
    Layout(String),
}
