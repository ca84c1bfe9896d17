//! Oracle: the models converted here from the original package files equal the reference ONNX
//! exports (made with Ultralytics and tf2onnx) on every image of `../shared/media`, within 1e-3
//! (relative for pixel-scale values), both run by ONNX Runtime.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::path::{Path, PathBuf};

use beckon_perception::image_ops::{emotion_input, letterbox, letterbox_into};
use beckon_perception::{
    default_ort_library, face_box_from_keypoints, Engine, OnnxModel, Perceiver, PerceptionConfig, YoloInput, YoloShape, YoloSize,
};
use beckon_weights::{keras_to_onnx, tflite_to_onnx, yolo_pose_to_onnx};

fn shared() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    if dir.join("models/source").is_dir() && default_ort_library().is_file() {
        Some(dir)
    } else if std::env::var_os("CI").is_some() {
        panic!("CI needs ../shared/models and {} (beckon models install)", default_ort_library().display());
    } else {
        eprintln!("skipping: ../shared/models or ONNX Runtime missing");
        None
    }
}

const IMAGES: [&str; 3] = ["astronaut.png", "basketball1.png", "messi5.jpg"];

fn image(shared: &Path, name: &str) -> image::RgbImage {
    image::open(shared.join("media").join(name)).unwrap().to_rgb8()
}

fn write_temp(name: &str, bytes: &[u8]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("beckon-weights-oracle-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Max over elements of |a - b| / max(1, |b|) (relative for pixel-scale values, absolute below 1).
fn max_rel(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs() / y.abs().max(1.0)).fold(0.0, f32::max)
}

#[test]
fn converted_yolo_equals_the_ultralytics_export_at_320_and_640() {
    let Some(shared) = shared() else { return };
    let lib = Engine::Ort { library: default_ort_library() };
    let pt = std::fs::read(shared.join("models/source/yolo11n-pose.pt")).unwrap();
    for size in [320usize, 640] {
        let ours = write_temp(&format!("yolo-{size}.onnx"), &yolo_pose_to_onnx(&pt, size, size).unwrap());
        let dims = [1, 3, size, size];
        let mut ours = OnnxModel::load(&lib, &ours, 1, &dims).unwrap();
        let mut reference = OnnxModel::load(&lib, &shared.join(format!("models/reference/yolo11n-pose-{size}.onnx")), 1, &dims).unwrap();
        for name in IMAGES {
            let (input, _) = letterbox(&image(&shared, name), size as u32);
            let dims = [1, 3, size, size];
            let (shape_a, a) = ours.run(&dims, input.clone()).unwrap();
            let (shape_b, b) = reference.run(&dims, input).unwrap();
            assert_eq!(shape_a, shape_b);
            let err = max_rel(&a, &b);
            assert!(err <= 1e-3, "{name} at {size}: max relative difference {err}");
        }
    }
}

/// Ultralytics 8.4.190's PyTorch model (torch 2.15.0, CPU, `YOLO(pt).model.float().eval()`) on
/// the 640 x 480 letterbox of basketball1.png (640 x 480 itself: no resize, no padding) — the
/// input Ultralytics' own predict gives a 4:3 frame at imgsz 640. Its two best anchors, all 56
/// outputs (box cx, cy, w, h; score; 17 x (x, y, visibility)).
const PYTORCH_640X480_BASKETBALL: [(usize, [f64; 56]); 2] = [
    (
        6195,
        [
            535.8847, 251.7153, 206.6432, 457.5293, 0.9206, 516.5190, 87.3101, 0.3386, 517.5840, 73.7550, 0.4847, 524.0461, 73.8639,
            0.0096, 534.0491, 82.5103, 0.9747, 569.0626, 78.1120, 0.0896, 542.6427, 182.7779, 0.9960, 601.1102, 163.1588, 0.9371, 517.4114,
            313.4836, 0.9849, 576.9548, 280.2684, 0.4393, 465.0825, 259.7961, 0.9455, 493.7364, 255.0716, 0.4132, 561.5676, 413.2061,
            0.9113, 603.2061, 400.8783, 0.7166, 505.2350, 464.8162, 0.1834, 558.9215, 446.5319, 0.0477, 522.4402, 500.7984, 0.0068,
            566.1219, 483.7759, 0.0028,
        ],
    ),
    (
        6176,
        [
            536.1318, 251.1641, 206.3724, 459.4721, 0.9196, 515.5076, 85.9843, 0.3286, 517.5122, 72.1789, 0.5350, 523.0680, 71.5623,
            0.0096, 534.3697, 82.2847, 0.9876, 570.3629, 76.3794, 0.1262, 540.5322, 180.9288, 0.9972, 597.8215, 160.1989, 0.9477, 521.7411,
            314.3282, 0.9842, 571.4559, 278.7989, 0.3783, 467.2580, 262.7838, 0.9302, 486.3378, 251.8594, 0.3285, 566.5842, 405.0341,
            0.9221, 609.5535, 393.1932, 0.7366, 518.9758, 472.1547, 0.1346, 580.7999, 451.6820, 0.0332, 542.9198, 513.2293, 0.0041,
            600.7132, 489.4973, 0.0017,
        ],
    ),
];

#[test]
fn converted_yolo_at_640x480_equals_ultralytics_pytorch_on_a_4_3_frame() {
    let Some(shared) = shared() else { return };
    let lib = Engine::Ort { library: default_ort_library() };
    let pt = std::fs::read(shared.join("models/source/yolo11n-pose.pt")).unwrap();
    let input = YoloInput { width: 640, height: 480 };
    let ours = write_temp("yolo-640x480.onnx", &yolo_pose_to_onnx(&pt, 640, 480).unwrap());
    let mut m = OnnxModel::load(&lib, &ours, 1, &[1, 3, 480, 640]).unwrap();
    let (x, lb) = letterbox_into(&image(&shared, "basketball1.png"), input);
    assert_eq!((lb.ratio, lb.left, lb.top), (1.0, 0.0, 0.0));
    let (shape, out) = m.run(&[1, 3, 480, 640], x).unwrap();
    // 80 x 60 + 40 x 30 + 20 x 15 anchors.
    assert_eq!(shape, [1, 56, 6300]);
    let n = 6300;
    let mut best: Vec<usize> = (0..n).collect();
    best.sort_by(|&a, &b| out[4 * n + b].total_cmp(&out[4 * n + a]));
    for (k, (anchor, want)) in PYTORCH_640X480_BASKETBALL.iter().enumerate() {
        assert_eq!(best[k], *anchor, "rank {k}");
        let got: Vec<f32> = (0..56).map(|c| out[c * n + anchor]).collect();
        let want: Vec<f32> = want.iter().map(|&v| v as f32).collect();
        let err = max_rel(&got, &want);
        assert!(err <= 1e-3, "anchor {anchor}: max relative difference {err} from PyTorch");
    }
    // A wrong side is a one-line error, not a model.
    assert!(yolo_pose_to_onnx(&pt, 640, 470).unwrap_err().to_string().contains("height 470"));
}

#[test]
fn a_fitted_perceiver_loads_the_frames_input_and_falls_back_to_the_square() {
    let Some(shared) = shared() else { return };
    let pt = std::fs::read(shared.join("models/source/yolo11n-pose.pt")).unwrap();
    let dir = std::env::temp_dir().join(format!("beckon-fitted-models-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("yolo11n-pose-640x480.onnx"), yolo_pose_to_onnx(&pt, 640, 480).unwrap()).unwrap();
    for f in ["yolo11n-pose-640.onnx", "fer-emotion-mini-xception.onnx"] {
        std::fs::copy(shared.join("models/reference").join(f), dir.join(f)).unwrap();
    }
    let config = |shape| PerceptionConfig {
        models: dir.clone(),
        engine: Engine::Ort { library: default_ort_library() },
        size: YoloSize::S640,
        shape,
        threads: 1,
        score_threshold: 0.25,
        refine_faces: false,
        looking: beckon_perception::Looking::WholeFrames,
        perceive_every: 1,
        tiles: None,
    };
    let mut fitted = Perceiver::new(config(YoloShape::Fitted)).unwrap();
    assert_eq!(fitted.yolo_input(), YoloInput::square(640), "the square until a frame says otherwise");
    let best = fitted.detect(&image(&shared, "basketball1.png")).unwrap()[0].box_in_image;
    assert_eq!(fitted.yolo_input(), YoloInput { width: 640, height: 480 });
    // PyTorch's best anchor, as a box (no letterbox offset at 640 x 480).
    let [cx, cy, w, h] = [535.8847f32, 251.7153, 206.6432, 457.5293];
    let want = [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, (cy + h / 2.0).min(480.0)];
    assert!(best.iter().zip(&want).all(|(a, b)| (a - b).abs() < 0.05), "{best:?} vs PyTorch {want:?}");
    // 548 x 342 wants 640 x 416, which this folder lacks: the square.
    fitted.detect(&image(&shared, "messi5.jpg")).unwrap();
    assert_eq!(fitted.yolo_input(), YoloInput::square(640));
    let mut square = Perceiver::new(config(YoloShape::Square)).unwrap();
    square.detect(&image(&shared, "basketball1.png")).unwrap();
    assert_eq!(square.yolo_input(), YoloInput::square(640));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn converted_yolo_at_480_finds_the_people_the_640_export_finds() {
    // There is no 480 reference; the same checkpoint at 480 must find the same people
    // (a wrong anchor grid or stride would move or lose them).
    let Some(shared) = shared() else { return };
    let lib = Engine::Ort { library: default_ort_library() };
    let pt = std::fs::read(shared.join("models/source/yolo11n-pose.pt")).unwrap();
    let ours = write_temp("yolo-480.onnx", &yolo_pose_to_onnx(&pt, 480, 480).unwrap());
    let mut m480 = OnnxModel::load(&lib, &ours, 1, &[1, 3, 480, 480]).unwrap();
    let mut m640 = OnnxModel::load(&lib, &shared.join("models/reference/yolo11n-pose-640.onnx"), 1, &[1, 3, 640, 640]).unwrap();
    let best = |m: &mut OnnxModel, img: &image::RgbImage, s: usize| {
        let (input, lb) = letterbox(img, s as u32);
        let (shape, out) = m.run(&[1, 3, s, s], input).unwrap();
        let persons = beckon_perception::yolo::decode(&out, shape[2] as usize, &lb, 0.5, 0.7);
        persons.into_iter().next().map(|p| p.box_in_image)
    };
    let img = image(&shared, "astronaut.png");
    let (a, b) = (best(&mut m480, &img, 480).unwrap(), best(&mut m640, &img, 640).unwrap());
    let iou = {
        let ix = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
        let iy = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
        let inter = ix * iy;
        inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)
    };
    assert!(iou > 0.85, "480 box {a:?} vs 640 box {b:?}: IoU {iou}");
}

#[test]
fn converted_fer_equals_the_tf2onnx_export_on_real_faces() {
    let Some(shared) = shared() else { return };
    let lib = Engine::Ort { library: default_ort_library() };
    let h5 = std::fs::read(shared.join("models/source/emotion_model.hdf5")).unwrap();
    let ours = write_temp("fer.onnx", &keras_to_onnx(&h5).unwrap());
    let mut ours = OnnxModel::load(&lib, &ours, 1, &[1, 64, 64, 1]).unwrap();
    let mut reference = OnnxModel::load(&lib, &shared.join("models/reference/fer-emotion-mini-xception.onnx"), 1, &[1, 64, 64, 1]).unwrap();
    let mut yolo = OnnxModel::load(&lib, &shared.join("models/reference/yolo11n-pose-640.onnx"), 1, &[1, 3, 640, 640]).unwrap();
    let mut faces = 0;
    for name in IMAGES {
        let img = image(&shared, name);
        let (input, lb) = letterbox(&img, 640);
        let (shape, out) = yolo.run(&[1, 3, 640, 640], input).unwrap();
        for person in beckon_perception::yolo::decode(&out, shape[2] as usize, &lb, 0.25, 0.7) {
            let Some(face) = face_box_from_keypoints(&person.keypoints_in_image) else { continue };
            let crop = emotion_input(&img, &face);
            let (_, a) = ours.run(&[1, 64, 64, 1], crop.clone()).unwrap();
            let (_, b) = reference.run(&[1, 64, 64, 1], crop).unwrap();
            let err = max_rel(&a, &b);
            assert!(err <= 1e-3, "{name}: emotion differs by {err}");
            faces += 1;
        }
    }
    assert!(faces >= 3, "only {faces} faces found on the media images");
}

#[test]
fn converted_blazeface_equals_the_tf2onnx_export() {
    let Some(shared) = shared() else { return };
    let lib = Engine::Ort { library: default_ort_library() };
    let tfl = std::fs::read(shared.join("models/source/face_detection_short_range.tflite")).unwrap();
    let ours = write_temp("blazeface.onnx", &tflite_to_onnx(&tfl).unwrap());
    let mut ours = OnnxModel::load(&lib, &ours, 1, &[1, 128, 128, 3]).unwrap();
    let mut reference =
        OnnxModel::load(&lib, &shared.join("models/reference/mp-face-detection-short-range.onnx"), 1, &[1, 128, 128, 3]).unwrap();
    let mut best_score = f32::MIN;
    for name in IMAGES {
        // The model's input: the frame zero-padded to a square, 128 x 128, x / 127.5 - 1.
        let img = image(&shared, name);
        let side = img.width().max(img.height());
        let mut square = image::RgbImage::new(side, side);
        image::imageops::replace(&mut square, &img, 0, 0);
        let small = image::imageops::resize(&square, 128, 128, image::imageops::FilterType::Triangle);
        let input: Vec<f32> = small.as_raw().iter().map(|&v| f32::from(v) / 127.5 - 1.0).collect();
        let a = ours.run_named(&[1, 128, 128, 3], input.clone(), &["regressors", "classificators"]).unwrap();
        let b = reference.run_named(&[1, 128, 128, 3], input, &["regressors", "classificators"]).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.0, y.0);
            let err = max_rel(&x.1, &y.1);
            assert!(err <= 1e-3, "{name}: BlazeFace output differs by {err}");
        }
        best_score = a[1].1.iter().copied().fold(best_score, f32::max);
    }
    // At least one face is found with a clear logit (sigmoid > 0.5 means logit > 0).
    assert!(best_score > 0.0, "no face logit above 0 on the media images: {best_score}");
}
