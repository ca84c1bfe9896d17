//! Parity with the reference outputs of `../shared/models/reference` (onnxruntime 1.32 on the
//! original frameworks' exports): boxes within 2 px and visible keypoints (confidence > 0.5)
//! within 3 px for every person with score > 0.5 (others within 6 px); astronaut.png happy with
//! probability > 0.95.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::path::{Path, PathBuf};

use beckon_perception::{default_ort_library, face_box_from_keypoints, Engine, Perceiver, PerceptionConfig, Regions, YoloShape, YoloSize};
use serde_json::Value;

fn shared() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    let lib = default_ort_library();
    if dir.join("models/reference").is_dir() && lib.is_file() {
        Some(dir)
    } else if std::env::var_os("CI").is_some() {
        panic!("CI needs ../shared and {} (scripts/setup.sh)", lib.display());
    } else {
        eprintln!("skipping: ../shared or {} missing", lib.display());
        None
    }
}

fn perceiver(shared: &Path, size: YoloSize) -> Perceiver {
    perceiver_on(shared, size, Engine::Ort { library: default_ort_library() })
}

fn perceiver_on(shared: &Path, size: YoloSize, engine: Engine) -> Perceiver {
    Perceiver::new(PerceptionConfig {
        models: shared.join("models/reference"),
        engine,
        size,
        shape: YoloShape::Square,
        threads: 1,
        score_threshold: 0.25,
        refine_faces: false,
        looking: beckon_perception::Looking::WholeFrames,
        perceive_every: 1,
        tiles: None,
    })
    .unwrap()
}

fn reference(shared: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(shared.join("models/reference/onnxruntime-reference-outputs.json")).unwrap()).unwrap()
}

fn floats(v: &Value) -> Vec<f32> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
}

#[test]
fn yolo_matches_the_reference_on_every_image_and_size() {
    let Some(shared) = shared() else { return };
    yolo_parity(&shared, || Engine::Ort { library: default_ort_library() });
}

#[cfg(feature = "tract")]
#[test]
fn yolo_matches_the_reference_on_tract_too() {
    let Some(shared) = shared() else { return };
    yolo_parity(&shared, || Engine::Tract);
}

#[cfg(not(feature = "tract"))]
#[test]
fn without_the_tract_feature_the_tract_engine_says_how_to_get_it() {
    let Some(shared) = shared() else { return };
    let path = shared.join("models/reference").join(YoloSize::S320.file_name());
    let e = beckon_perception::OnnxModel::load(&Engine::Tract, &path, 1, &[1, 3, 320, 320]).unwrap_err().to_string();
    assert!(e.contains("--features tract"), "{e}");
}

#[cfg(feature = "tract")]
#[test]
fn astronaut_is_happy_on_tract_too() {
    let Some(shared) = shared() else { return };
    let mut p = perceiver_on(&shared, YoloSize::S640, Engine::Tract);
    let img = image::open(shared.join("media/astronaut.png")).unwrap().to_rgb8();
    let persons = p.perceive(&img).unwrap();
    assert!(persons[0].emotion.unwrap()[3] > 0.95, "{:?}", persons[0].emotion);
}

fn yolo_parity(shared: &Path, engine: impl Fn() -> Engine) {
    let refs = reference(shared);
    for (size, key) in [(YoloSize::S320, "yolo320"), (YoloSize::S640, "yolo640")] {
        let mut p = perceiver_on(shared, size, engine());
        for name in ["astronaut.png", "messi5.jpg", "basketball1.png", "vtest_0300.png"] {
            let img = image::open(shared.join("media").join(name)).unwrap().to_rgb8();
            let ours: Vec<_> = p.detect(&img).unwrap().into_iter().filter(|q| q.score > 0.5).collect();
            let theirs: Vec<&Value> =
                refs[format!("{key}:{name}")].as_array().unwrap().iter().filter(|r| r["score"].as_f64().unwrap() > 0.5).collect();
            assert_eq!(ours.len(), theirs.len(), "{key} {name}: persons with score > 0.5");
            for r in theirs {
                let rb = floats(&r["box"]);
                let best = ours
                    .iter()
                    .min_by(|a, b| {
                        let d = |q: &beckon_perception::Person| {
                            q.box_in_image.iter().zip(&rb).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max)
                        };
                        d(a).total_cmp(&d(b))
                    })
                    .unwrap();
                for (x, y) in best.box_in_image.iter().zip(&rb) {
                    assert!((x - y).abs() <= 2.0, "{key} {name}: box {:?} vs {rb:?}", best.box_in_image);
                }
                for (k, kp) in r["kpts"].as_array().unwrap().iter().enumerate() {
                    let kp = floats(kp);
                    let ok = &best.keypoints_in_image[k];
                    let off = (ok[0] - kp[0]).abs().max((ok[1] - kp[1]).abs());
                    // Low-confidence keypoints move by pixels under sub-LSB resize differences
                    // (the reference's resize is not bit-reproducible here): 3 px for visible
                    // ones (> 0.5), 6 px for the rest.
                    let bound = if kp[2] > 0.5 { 3.0 } else { 6.0 };
                    assert!(off <= bound, "{key} {name}: keypoint {k} (confidence {}) {ok:?} vs {kp:?}", kp[2]);
                }
                assert!((best.score - r["score"].as_f64().unwrap() as f32).abs() < 0.02, "{key} {name}: score");
            }
        }
    }
}

#[test]
fn astronaut_is_happy() {
    let Some(shared) = shared() else { return };
    let refs = reference(&shared);
    let mut p = perceiver(&shared, YoloSize::S640);
    let img = image::open(shared.join("media/astronaut.png")).unwrap().to_rgb8();
    let persons = p.perceive(&img).unwrap();
    assert_eq!(persons.len(), 1);
    let face = persons[0].face_box.unwrap();
    let r = &refs["emotion:astronaut.png:yolo-kpts"];
    for (x, y) in face.iter().zip(floats(&r["box"])) {
        assert!((x - y).abs() <= 2.0, "face box {face:?}");
    }
    let e = persons[0].emotion.unwrap();
    let argmax = (0..7).max_by(|&a, &b| e[a].total_cmp(&e[b])).unwrap();
    assert_eq!(beckon_core::EMOTION_NAMES[argmax], "happy");
    assert!(e[3] > 0.95, "happy {}", e[3]);
    // The reference's crop and resize details are not all documented: agree to 0.05.
    for (x, y) in e.iter().zip(floats(&r["fer"])) {
        assert!((x - y).abs() < 0.05, "emotion {e:?}");
    }
    assert_eq!(face_box_from_keypoints(&persons[0].person.keypoints_in_image), Some(face));
}

#[test]
fn a_wrong_model_file_is_a_one_line_error() {
    let Some(shared) = shared() else { return };
    let dir = std::env::temp_dir().join(format!("beckon-badmodels-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // The emotion model where YOLO should be: it loads, but its output is not YOLO-pose's.
    std::fs::copy(shared.join("models/reference/fer-emotion-mini-xception.onnx"), dir.join("yolo11n-pose-320.onnx")).unwrap();
    std::fs::copy(shared.join("models/reference/fer-emotion-mini-xception.onnx"), dir.join("fer-emotion-mini-xception.onnx")).unwrap();
    let mut p = Perceiver::new(PerceptionConfig {
        models: dir.clone(),
        engine: Engine::Ort { library: default_ort_library() },
        size: YoloSize::S320,
        shape: YoloShape::Square,
        threads: 1,
        score_threshold: 0.25,
        refine_faces: false,
        looking: beckon_perception::Looking::WholeFrames,
        perceive_every: 1,
        tiles: None,
    })
    .unwrap();
    let img = image::RgbImage::new(64, 48);
    let e = p.detect(&img).unwrap_err().to_string();
    assert!(e.contains("yolo11n-pose-320.onnx") && !e.contains('\n'), "{e}");
    assert!(p.detect(&image::RgbImage::new(0, 0)).unwrap_err().to_string().contains("0 x 0"));
    std::fs::write(dir.join("fer-emotion-mini-xception.onnx"), b"not onnx").unwrap();
    let e = Perceiver::new(PerceptionConfig {
        models: dir.clone(),
        engine: Engine::Ort { library: default_ort_library() },
        size: YoloSize::S320,
        shape: YoloShape::Square,
        threads: 1,
        score_threshold: 0.25,
        refine_faces: false,
        looking: beckon_perception::Looking::WholeFrames,
        perceive_every: 1,
        tiles: None,
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("fer-emotion-mini-xception.onnx"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn blazeface_refinement_finds_the_reference_face_and_sharpens_the_emotion() {
    // The reference ran BlazeFace on astronaut.png and the emotion model on its box: happy 0.998.
    let Some(shared) = shared() else { return };
    let mut p = Perceiver::new(PerceptionConfig {
        models: shared.join("models/reference"),
        engine: Engine::Ort { library: default_ort_library() },
        size: YoloSize::S640,
        shape: YoloShape::Square,
        threads: 1,
        score_threshold: 0.25,
        refine_faces: true,
        looking: beckon_perception::Looking::WholeFrames,
        perceive_every: 1,
        tiles: None,
    })
    .unwrap();
    let img = image::open(shared.join("media/astronaut.png")).unwrap().to_rgb8();
    let persons = p.perceive(&img).unwrap();
    let face = persons[0].face_box.unwrap();
    let r = &reference(&shared)["blazeface:astronaut.png"][0];
    let want = floats(&r["box"]);
    let inter = (face[2].min(want[2]) - face[0].max(want[0])).max(0.0) * (face[3].min(want[3]) - face[1].max(want[1])).max(0.0);
    let union = (face[2] - face[0]) * (face[3] - face[1]) + (want[2] - want[0]) * (want[3] - want[1]) - inter;
    // Ours runs on a crop around the keypoint face box, the reference on the whole frame.
    assert!(inter / union > 0.7, "face {face:?} vs reference {want:?}");
    let happy = persons[0].emotion.unwrap()[3];
    assert!(happy > 0.99, "happy {happy} (keypoint box alone: 0.96)");
}

#[test]
fn windows_around_people_find_them_as_the_whole_frame_does() {
    // Windows are cut from the whole frame's letterboxed input, so each person found by the
    // whole frame is found again, at the same scale; what changes is the context the network
    // sees beyond the window: 4 px for visible keypoints (one was 3.0 px off here), 8 for others.
    let Some(shared) = shared() else { return };
    let mut p = perceiver(&shared, YoloSize::S640);
    let mut windowed = 0;
    // Besides the images themselves, the people of two of them small on a larger canvas.
    let open = |name: &str| image::open(shared.join("media").join(name)).unwrap().to_rgb8();
    let mut small = image::RgbImage::from_pixel(640, 480, image::Rgb([120, 120, 120]));
    for (name, side, x, y) in [("basketball1.png", 200, 40, 200), ("astronaut.png", 160, 420, 60)] {
        let person = image::imageops::resize(&open(name), side, side, image::imageops::FilterType::Triangle);
        image::imageops::replace(&mut small, &person, x, y);
    }
    let images = ["astronaut.png", "messi5.jpg", "basketball1.png", "small people"]
        .map(|n| (n, if n == "small people" { small.clone() } else { open(n) }));
    for (name, img) in images {
        let all = p.detect(&img).unwrap();
        let boxes: Vec<[f32; 4]> = all.iter().map(|q| q.box_in_image).collect();
        let whole: Vec<_> = all.into_iter().filter(|q| q.score > 0.4).collect();
        let (found, windows) = p.detect_in(&img, &Regions::Around(boxes)).unwrap();
        windowed += usize::from(windows > 0);
        for q in &whole {
            let best = found
                .iter()
                .min_by(|a, b| {
                    beckon_core::iou(&b.box_in_image, &q.box_in_image).total_cmp(&beckon_core::iou(&a.box_in_image, &q.box_in_image))
                })
                .unwrap_or_else(|| panic!("{name}: no one found in {windows} windows"));
            for (x, y) in best.box_in_image.iter().zip(&q.box_in_image) {
                assert!((x - y).abs() <= 3.0, "{name} ({windows} windows): box {:?} vs {:?}", best.box_in_image, q.box_in_image);
            }
            for (k, (a, b)) in best.keypoints_in_image.iter().zip(&q.keypoints_in_image).enumerate() {
                let off = (a[0] - b[0]).abs().max((a[1] - b[1]).abs());
                let bound = if b[2] > 0.5 { 4.0 } else { 8.0 };
                assert!(off <= bound, "{name} ({windows} windows): keypoint {k} {a:?} vs {b:?}");
            }
        }
        eprintln!("{name}: {} whole-frame people, {} in {windows} windows", whole.len(), found.iter().filter(|q| q.score > 0.4).count());
    }
    assert!(windowed >= 1, "no image was perceived in windows");
    // Nobody to look around: the whole frame.
    assert_eq!(p.detect_in(&small, &Regions::Around(Vec::new())).unwrap().1, 0);
}

#[test]
fn tiles_find_small_people_the_whole_frame_misses_and_keep_everyone_it_finds() {
    // vtest's frame 300: walkers 60-110 px tall in a 768 x 576 frame, too small for the whole
    // frame at 640. Tiles enlarge them; in every image the whole frame's people stay, once each
    // (basketball1: people large enough for tiles to cut them).
    let Some(shared) = shared() else { return };
    let mut whole = perceiver(&shared, YoloSize::S640);
    let tiles = beckon_perception::tiles::Tiles { columns: 2, rows: 2 };
    let mut tiled = Perceiver::new(PerceptionConfig { tiles: Some(tiles), ..whole.config().clone() }).unwrap();
    let confident = |v: Vec<beckon_perception::yolo::Person>| v.into_iter().filter(|p| p.score > 0.3).collect::<Vec<_>>();
    for name in ["vtest_0300.png", "basketball1.png", "messi5.jpg"] {
        let img = image::open(shared.join("media").join(name)).unwrap().to_rgb8();
        let (a, b) = (confident(whole.detect(&img).unwrap()), confident(tiled.detect(&img).unwrap()));
        eprintln!("{name}: {} people whole, {} with 2 x 2 tiles", a.len(), b.len());
        if name == "vtest_0300.png" {
            assert!(b.len() >= a.len() + 3, "{name}: tiles found {} people, the whole frame {}", b.len(), a.len());
        }
        for p in &a {
            let best = b.iter().map(|q| beckon_core::iou(&p.box_in_image, &q.box_in_image)).fold(0.0, f32::max);
            assert!(best > 0.5, "{name}: the whole frame's person at {:?} is not among the tiled ones (best IoU {best})", p.box_in_image);
        }
        for (i, p) in b.iter().enumerate() {
            for q in &b[i + 1..] {
                assert!(
                    beckon_core::iou(&p.box_in_image, &q.box_in_image) <= beckon_perception::tiles::MERGE_IOU,
                    "{name}: one person twice"
                );
            }
        }
    }
}
