#![no_main]
//! Any bytes into the three weight converters (and so the tflite and torch readers): an error,
//! never a panic. Seeds: the files of ../shared/models/source.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = beckon_weights::tflite_to_onnx(data);
    let _ = beckon_weights::keras_to_onnx(data);
    let _ = beckon_weights::yolo_pose_to_onnx(data, 64, 64);
});
