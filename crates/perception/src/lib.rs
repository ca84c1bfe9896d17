//! Perception per frame: YOLO-pose persons (box, score, 17 COCO keypoints with confidences),
//! a face box from the head keypoints, and 7-class facial emotion (FER mini-Xception, DeepFace's
//! class order), on ONNX Runtime loaded at run time from the `onnxruntime` wheel's library.
//!
//! Pre- and post-processing follow `../shared/models/reference/README.md`, which documents how
//! the reference outputs were made; the parity tests hold Beckon to them.

pub mod face;
pub mod image_ops;
pub mod tiles;
pub mod windows;
pub mod yolo;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use beckon_core::{Observation, EMOTIONS, KEYPOINTS};
use image::RgbImage;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::Tensor;

pub use windows::{Looked, Looking, Regions};
pub use yolo::{Person, YoloShape, YoloSize};

/// Why perception could not run.
#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    /// The ONNX Runtime library could not be loaded.
    #[error("{}: cannot load ONNX Runtime: {detail} (run scripts/setup.sh, or pass --ort-lib)", path.display())]
    Runtime {
        /// The library path tried.
        path: PathBuf,
        /// What failed.
        detail: String,
    },
    /// A model file is missing, unreadable or not the model expected.
    #[error("{}: {detail}", path.display())]
    Model {
        /// The model file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// An image cannot be perceived.
    #[error("{0}")]
    Image(String),
}

/// The models folder layout is the core vocabulary's (one owner for perception and install).
pub use beckon_core::models_dir::{cache_dir, default_ort_library, ModelsDir, YoloInput};

/// One model output: its shape and its values, row-major.
pub type OutputTensor = (Vec<i64>, Vec<f32>);

static ENVIRONMENT: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// Loads ONNX Runtime from `library` once per process (later calls reuse the first).
fn environment(library: &Path) -> Result<&'static ort::environment::Environment, PerceptionError> {
    ENVIRONMENT
        .get_or_init(|| {
            let builder = ort::init_from(library).map_err(|e| e.to_string())?;
            builder.with_name("beckon").build().map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|detail| PerceptionError::Runtime { path: library.to_owned(), detail: detail.clone() })
}

/// Loads ONNX Runtime from `library` (once per process), as the first model would: whether this
/// machine can run the ONNX engine.
pub fn check_ort(library: &Path) -> Result<(), PerceptionError> {
    if !library.is_file() {
        return Err(PerceptionError::Runtime { path: library.to_owned(), detail: "not found".into() });
    }
    environment(library).map(|_| ())
}

/// ONNX Runtime's messages can span lines; ours are one line.
fn one_line(e: impl std::fmt::Display) -> String {
    e.to_string().split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Which engine runs the ONNX models.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Engine {
    /// ONNX Runtime, loaded at run time from this `libonnxruntime.so`.
    Ort {
        /// The library.
        library: PathBuf,
    },
    /// tract, pure Rust: no native library at all (slower on YOLO). Only in a build with the
    /// `tract` feature (it is ~40 % of a cold build); elsewhere loading a model says so.
    Tract,
}

/// Whether this build has the tract engine (the `tract` cargo feature).
pub const HAS_TRACT: bool = cfg!(feature = "tract");

#[cfg(feature = "tract")]
type TractPlan = std::sync::Arc<tract_onnx::prelude::TypedRunnableModel>;

enum Backend {
    Ort(Session),
    #[cfg(feature = "tract")]
    Tract(TractPlan),
}

/// One ONNX model with a single f32 input, on either engine.
pub struct OnnxModel {
    backend: Backend,
    path: PathBuf,
}

impl std::fmt::Debug for OnnxModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxModel").field("path", &self.path).finish_non_exhaustive()
    }
}

impl OnnxModel {
    /// Loads `path` for inputs of shape `input_dims` (tract optimises for that shape; ONNX
    /// Runtime takes the shape from each run).
    pub fn load(engine: &Engine, path: &Path, threads: usize, input_dims: &[usize]) -> Result<Self, PerceptionError> {
        let err = |d: String| PerceptionError::Model { path: path.to_owned(), detail: one_line(d) };
        if !path.is_file() {
            return Err(err("model file not found (run `beckon models install`, or pass --models)".into()));
        }
        let backend = match engine {
            Engine::Ort { library } => {
                let env = environment(library)?;
                Backend::Ort(
                    Session::builder(env)
                        .map_err(|e| err(e.to_string()))?
                        .with_optimization_level(GraphOptimizationLevel::Level3)
                        .map_err(|e| err(e.to_string()))?
                        .with_intra_threads(threads.max(1))
                        .map_err(|e| err(e.to_string()))?
                        .with_inter_threads(1)
                        .map_err(|e| err(e.to_string()))?
                        .commit_from_file(path)
                        .map_err(|e| err(e.to_string()))?,
                )
            }
            #[cfg(not(feature = "tract"))]
            Engine::Tract => {
                let _ = input_dims;
                return Err(err(
                    "this build has no tract engine: build with `cargo build --release --features tract`, or use ONNX Runtime (the default)"
                        .into(),
                ));
            }
            #[cfg(feature = "tract")]
            Engine::Tract => {
                use tract_onnx::prelude::*;
                let fact = f32::fact(input_dims);
                let plan = tract_onnx::onnx()
                    .model_for_path(path)
                    .and_then(|m| m.with_input_fact(0, fact.into()))
                    .and_then(|m| m.into_optimized())
                    .and_then(|m| m.into_runnable())
                    .map_err(|e| err(format!("tract: {e}")))?;
                Backend::Tract(plan)
            }
        };
        Ok(Self { backend, path: path.to_owned() })
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Runs the model on one input of shape `dims`: the first output's shape and values.
    pub fn run(&mut self, dims: &[usize], input: Vec<f32>) -> Result<OutputTensor, PerceptionError> {
        let mut out = self.run_outputs(dims, input, None)?;
        Ok(out.swap_remove(0))
    }

    /// Runs the model on one input and returns the named outputs (shape, values), in that order.
    pub fn run_named(&mut self, dims: &[usize], input: Vec<f32>, names: &[&str]) -> Result<Vec<OutputTensor>, PerceptionError> {
        self.run_outputs(dims, input, Some(names))
    }

    fn run_outputs(&mut self, dims: &[usize], input: Vec<f32>, names: Option<&[&str]>) -> Result<Vec<OutputTensor>, PerceptionError> {
        let path = self.path.clone();
        let err = |d: String| PerceptionError::Model { path: path.clone(), detail: one_line(d) };
        match &mut self.backend {
            Backend::Ort(session) => {
                let tensor = Tensor::from_array((dims.to_vec(), input)).map_err(|e| err(e.to_string()))?;
                let outputs = session.run(ort::inputs![tensor]).map_err(|e| err(e.to_string()))?;
                let extract = |v: &ort::value::DynValue| -> Result<OutputTensor, PerceptionError> {
                    let (shape, data) = v.try_extract_tensor::<f32>().map_err(|e| err(e.to_string()))?;
                    Ok((shape.iter().copied().collect(), data.to_vec()))
                };
                match names {
                    None => Ok(vec![extract(&outputs[0])?]),
                    Some(names) => names.iter().map(|n| extract(outputs.get(*n).ok_or_else(|| err(format!("no output `{n}`")))?)).collect(),
                }
            }
            #[cfg(feature = "tract")]
            Backend::Tract(plan) => {
                use tract_onnx::prelude::*;
                let tensor = tract_onnx::prelude::Tensor::from_shape(dims, &input).map_err(|e| err(format!("tract: {e}")))?;
                let outputs = plan.run(tvec!(tensor.into())).map_err(|e| err(format!("tract: {e}")))?;
                let model = plan.model();
                let index = |name: &str| -> Option<usize> {
                    model
                        .output_outlets()
                        .ok()?
                        .iter()
                        .position(|o| model.outlet_label(*o) == Some(name) || model.node(o.node).name == name)
                };
                let picks: Vec<usize> = match names {
                    None => vec![0],
                    Some(names) => {
                        names.iter().map(|n| index(n).ok_or_else(|| err(format!("no output `{n}`")))).collect::<Result<_, _>>()?
                    }
                };
                picks
                    .into_iter()
                    .map(|i| {
                        let v = outputs.get(i).ok_or_else(|| err("missing output".into()))?;
                        let view = v.to_plain_array_view::<f32>().map_err(|e| err(format!("tract: {e}")))?;
                        Ok((view.shape().iter().map(|&d| d as i64).collect(), view.iter().copied().collect()))
                    })
                    .collect()
            }
        }
    }
}

/// Where the models and the runtime are, and how to run them.
#[derive(Debug, Clone)]
pub struct PerceptionConfig {
    /// Folder holding the ONNX files (see [`YoloSize::file_name`], [`ModelsDir`]).
    pub models: PathBuf,
    /// The engine (ONNX Runtime with its library, or tract).
    pub engine: Engine,
    /// YOLO input size (the long side).
    pub size: YoloSize,
    /// Whether the frame is padded to the square or only to the stride.
    pub shape: YoloShape,
    /// Intra-op threads per model.
    pub threads: usize,
    /// Least person score kept (the reference: 0.25).
    pub score_threshold: f32,
    /// Refine each keypoint face box with BlazeFace before the emotion model (one more model
    /// run per person; falls back to the keypoint box when BlazeFace finds no face).
    pub refine_faces: bool,
    /// Which frames YOLO sees whole; between them, windows around earlier people (the frame
    /// loop chooses them, [`windows::regions_for`]).
    pub looking: Looking,
    /// Perceive every this many frames (1: every frame); the frame loop repeats the last
    /// perceived frame's people on the frames between.
    pub perceive_every: u32,
    /// Whole frames also seen as these overlapping tiles, each enlarged to the YOLO input
    /// ([`tiles`]): small, distant people found at the cost of one more YOLO run per tile.
    pub tiles: Option<tiles::Tiles>,
}

/// One person as perception reports it, positions in image pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct PersonPerception {
    /// Box, score and keypoints from YOLO-pose.
    pub person: Person,
    /// Square face box `[x1, y1, x2, y2]` from the head keypoints, when at least two are visible.
    pub face_box: Option<[f32; 4]>,
    /// Emotion probabilities in angry..neutral order, when there is a face box.
    pub emotion: Option<[f32; EMOTIONS]>,
}

impl PersonPerception {
    /// As a dataset observation (no track yet, no label).
    pub fn observation(&self) -> Observation {
        Observation {
            track: None,
            box_in_image: self.person.box_in_image,
            score: Some(self.person.score.clamp(0.0, 1.0)),
            keypoints_in_image: self.person.keypoints_in_image,
            emotion: self.emotion,
            label: None,
        }
    }
}

/// The YOLO input `config` gives a `width` x `height` frame (see [`Perceiver::yolo_input_for`]).
pub fn yolo_input(config: &PerceptionConfig, width: u32, height: u32) -> YoloInput {
    let square = YoloInput::square(config.size.pixels());
    match config.shape {
        YoloShape::Square => square,
        YoloShape::Fitted => {
            let fitted = YoloInput::fitted(config.size.pixels(), width, height);
            if ModelsDir::at(&config.models).yolo_for(fitted).is_file() {
                fitted
            } else {
                square
            }
        }
    }
}

/// The per-frame perception pipeline.
pub struct Perceiver {
    yolo: OnnxModel,
    /// The input `yolo` was converted for, and the frame size that chose it.
    yolo_input: YoloInput,
    chosen_for: Option<(u32, u32)>,
    /// Models for windows ([`Regions::Around`]) by input shape, loaded at first use: every
    /// shape the models folder has a file for.
    window_models: Option<Vec<(YoloInput, Option<OnnxModel>)>>,
    emotion: OnnxModel,
    blazeface: Option<OnnxModel>,
    config: PerceptionConfig,
}

impl std::fmt::Debug for Perceiver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Perceiver").field("config", &self.config).finish()
    }
}

/// Face box from keypoints 0-4 (nose, eyes, ears) with visibility > 0.5, at least two: their
/// bounding box's centre, side 1.6 x its width, shifted down by 0.05 x side.
pub fn face_box_from_keypoints(kps: &[[f32; 3]; KEYPOINTS]) -> Option<[f32; 4]> {
    let head: Vec<&[f32; 3]> = kps[..5].iter().filter(|k| k[2] > 0.5).collect();
    if head.len() < 2 {
        return None;
    }
    let (x0, x1) = head.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), k| (a.min(k[0]), b.max(k[0])));
    let (y0, y1) = head.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), k| (a.min(k[1]), b.max(k[1])));
    let side = 1.6 * (x1 - x0);
    if side <= 1.0 {
        return None;
    }
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0 + 0.05 * side);
    Some([cx - side / 2.0, cy - side / 2.0, cx + side / 2.0, cy + side / 2.0])
}

impl Perceiver {
    /// Loads the runtime and the models of `config`.
    pub fn new(config: PerceptionConfig) -> Result<Self, PerceptionError> {
        let (e, t) = (&config.engine, config.threads);
        // The square always exists; a fitted input is loaded at the first frame of its shape.
        let yolo_input = YoloInput::square(config.size.pixels());
        let yolo = Self::load_yolo(&config, yolo_input)?;
        let emotion = OnnxModel::load(e, &ModelsDir::at(&config.models).emotion(), t, &[1, 64, 64, 1])?;
        let blazeface = match config.refine_faces {
            true => Some(OnnxModel::load(e, &ModelsDir::at(&config.models).blazeface(), t, &[1, face::INPUT, face::INPUT, 3])?),
            false => None,
        };
        Ok(Self { yolo, yolo_input, chosen_for: None, window_models: None, emotion, blazeface, config })
    }

    fn load_yolo(config: &PerceptionConfig, input: YoloInput) -> Result<OnnxModel, PerceptionError> {
        let dims = [1, 3, input.height as usize, input.width as usize];
        OnnxModel::load(&config.engine, &ModelsDir::at(&config.models).yolo_for(input), config.threads, &dims)
    }

    /// The YOLO input of the last frame (the square until the first frame).
    pub fn yolo_input(&self) -> YoloInput {
        self.yolo_input
    }

    /// The input for a `width` x `height` frame: with [`YoloShape::Fitted`] the fitted one when
    /// the models folder has its file (an install converts 4:3 and 16:9 landscape), else the
    /// square (portrait and other aspects; a folder such as ../shared/models/reference).
    pub fn yolo_input_for(&self, width: u32, height: u32) -> YoloInput {
        yolo_input(&self.config, width, height)
    }

    /// The configuration.
    pub fn config(&self) -> &PerceptionConfig {
        &self.config
    }

    /// YOLO-pose on one image: persons with score above the threshold, after NMS, in image pixels.
    pub fn detect(&mut self, image: &RgbImage) -> Result<Vec<Person>, PerceptionError> {
        Ok(self.detect_in(image, &Regions::Frame)?.0)
    }

    /// YOLO-pose where `regions` says: the whole frame, or windows of its letterboxed input
    /// around earlier people ([`windows::plan`]; the whole frame when they do not pay). Also
    /// returns how many windows ran (0: the whole frame).
    pub fn detect_in(&mut self, image: &RgbImage, regions: &Regions) -> Result<(Vec<Person>, usize), PerceptionError> {
        if image.width() == 0 || image.height() == 0 {
            return Err(PerceptionError::Image(format!("image is {} x {} pixels", image.width(), image.height())));
        }
        // The input is chosen again only when the frame size changes (no file check per frame).
        if self.chosen_for != Some(image.dimensions()) {
            let wanted = self.yolo_input_for(image.width(), image.height());
            if wanted != self.yolo_input {
                self.yolo = Self::load_yolo(&self.config, wanted)?;
                self.yolo_input = wanted;
            }
            self.chosen_for = Some(image.dimensions());
        }
        let shape = self.yolo_input;
        let letterbox = image_ops::letterbox_geometry(image.dimensions(), shape);
        let plan = match regions {
            Regions::Around(boxes) => windows::plan(boxes, &letterbox, shape, &self.window_shapes()).map(|plan| (plan, boxes)),
            Regions::Frame => None,
        };
        let threshold = self.config.score_threshold;
        let Some((plan, given)) = plan else {
            let input = image_ops::letterbox_window(image, shape, [0, 0, shape.width, shape.height]);
            let (dims, data) = self.yolo.run(&[1, 3, shape.height as usize, shape.width as usize], input)?;
            let n = anchors(&self.yolo, &dims, data.len())?;
            let whole = yolo::decode(&data, n, &letterbox, threshold, 0.7);
            return match self.config.tiles {
                Some(t) => Ok((self.with_tiles(image, t, whole)?, 0)),
                None => Ok((whole, 0)),
            };
        };
        let mut outputs = Vec::with_capacity(plan.len());
        for w in &plan {
            // Only the window's pixels of the letterbox: the values the whole frame has there.
            let cut = image_ops::letterbox_window(image, shape, [w.left, w.top, w.shape.width, w.shape.height]);
            let model = self.window_model(w.shape)?;
            let (dims, data) = model.run(&[1, 3, w.shape.height as usize, w.shape.width as usize], cut)?;
            let n = anchors(model, &dims, data.len())?;
            outputs.push((data, n, *w));
        }
        // Edges inside the image cut people; edges on the padding or the image border do not.
        let [left, top, right, bottom] = letterbox.content();
        let views: Vec<yolo::WindowOutput<'_>> = outputs
            .iter()
            .map(|(data, n, w)| {
                let (l, t) = (w.left as f32, w.top as f32);
                let (ww, wh) = (w.shape.width as f32, w.shape.height as f32);
                let inner = |cuts: bool, at: f32| cuts.then_some(at);
                yolo::WindowOutput {
                    data,
                    n: *n,
                    offset: (l, t),
                    inner_edges: [
                        inner(l > left + 1.0, 0.0),
                        inner(t > top + 1.0, 0.0),
                        inner(l + ww < right - 1.0, ww),
                        inner(t + wh < bottom - 1.0, wh),
                    ],
                }
            })
            .collect();
        let found = yolo::decode_windows(&views, &letterbox, threshold, 0.7);
        Ok((windows::near_given(found, given), plan.len()))
    }

    /// `whole`, the whole frame's people, with those the tiles `t` of `image` find.
    fn with_tiles(&mut self, image: &RgbImage, t: tiles::Tiles, whole: Vec<Person>) -> Result<Vec<Person>, PerceptionError> {
        let shape = self.yolo_input;
        let (width, height) = image.dimensions();
        let mut tiled = Vec::new();
        for [x, y, w, h] in t.rects(width, height) {
            let tile = image::imageops::crop_imm(image, x, y, w, h).to_image();
            let lb = image_ops::letterbox_geometry(tile.dimensions(), shape);
            let input = image_ops::letterbox_window(&tile, shape, [0, 0, shape.width, shape.height]);
            let (dims, data) = self.yolo.run(&[1, 3, shape.height as usize, shape.width as usize], input)?;
            let n = anchors(&self.yolo, &dims, data.len())?;
            // A tile's edge inside the image cuts people: in letterbox pixels, where its content ends.
            let [left, top, right, bottom] = lb.content();
            let inner_edges =
                [(x > 0).then_some(left), (y > 0).then_some(top), (x + w < width).then_some(right), (y + h < height).then_some(bottom)];
            let view = yolo::WindowOutput { data: &data, n, offset: (0.0, 0.0), inner_edges };
            tiled.extend(
                yolo::decode_windows(&[view], &lb, self.config.score_threshold, 0.7).into_iter().map(|p| tiles::shifted(p, (x, y))),
            );
        }
        Ok(tiles::merge(whole, tiled))
    }

    /// Window shapes with a model in the models folder.
    fn window_shapes(&mut self) -> Vec<YoloInput> {
        let models = ModelsDir::at(&self.config.models);
        let loaded = self.window_models.get_or_insert_with(|| {
            beckon_core::models_dir::installed_yolo_inputs()
                .into_iter()
                .filter(|&s| models.yolo_for(s).is_file())
                .map(|s| (s, None))
                .collect()
        });
        loaded.iter().map(|(s, _)| *s).collect()
    }

    fn window_model(&mut self, shape: YoloInput) -> Result<&mut OnnxModel, PerceptionError> {
        let config = &self.config;
        let missing = || PerceptionError::Image(format!("no {shape} window model"));
        let entry = self.window_models.as_mut().and_then(|m| m.iter_mut().find(|(s, _)| *s == shape)).ok_or_else(missing)?;
        if entry.1.is_none() {
            entry.1 = Some(Self::load_yolo(config, shape)?);
        }
        entry.1.as_mut().ok_or_else(missing)
    }

    /// Emotion probabilities of the face in `face_box` (image pixels).
    pub fn emotion(&mut self, image: &RgbImage, face_box: &[f32; 4]) -> Result<[f32; EMOTIONS], PerceptionError> {
        let input = image_ops::emotion_input(image, face_box);
        let (_, data) = self.emotion.run(&[1, 64, 64, 1], input)?;
        if data.len() != EMOTIONS {
            let path = self.emotion.path().to_owned();
            return Err(PerceptionError::Model { path, detail: format!("output has {} values, expected {EMOTIONS}", data.len()) });
        }
        let mut p = [0f32; EMOTIONS];
        p.copy_from_slice(&data);
        Ok(p)
    }

    /// BlazeFace's box for the face near `face_box` (image pixels), when refinement is on and a
    /// face is found.
    pub fn refine_face(&mut self, image: &RgbImage, face_box: &[f32; 4]) -> Result<Option<[f32; 4]>, PerceptionError> {
        let Some(model) = self.blazeface.as_mut() else { return Ok(None) };
        let (crop, input) = face::crop_input(image, face_box);
        let out = model.run_named(&[1, face::INPUT, face::INPUT, 3], input, &["regressors", "classificators"])?;
        Ok(face::best_face(&out[0].1, &out[1].1, crop).map(|(b, _)| b))
    }

    /// The whole step: persons, their face boxes and emotions.
    pub fn perceive(&mut self, image: &RgbImage) -> Result<Vec<PersonPerception>, PerceptionError> {
        Ok(self.perceive_timed(image)?.0)
    }

    /// As [`Perceiver::perceive`], with the time the pose stage (letterbox, YOLO, decode) and
    /// the face + emotion stage took, in milliseconds.
    pub fn perceive_timed(&mut self, image: &RgbImage) -> Result<(Vec<PersonPerception>, StageMs), PerceptionError> {
        self.perceive_in(image, &Regions::Frame)
    }

    /// As [`Perceiver::perceive_timed`], pose where `regions` says ([`Perceiver::detect_in`]).
    pub fn perceive_in(&mut self, image: &RgbImage, regions: &Regions) -> Result<(Vec<PersonPerception>, StageMs), PerceptionError> {
        let t0 = std::time::Instant::now();
        let (persons, pose_windows) = self.detect_in(image, regions)?;
        let pose_ms = t0.elapsed().as_secs_f64() * 1e3;
        let t1 = std::time::Instant::now();
        let out = persons
            .into_iter()
            .map(|person| {
                let face_box = match face_box_from_keypoints(&person.keypoints_in_image) {
                    Some(b) => Some(self.refine_face(image, &b)?.unwrap_or(b)),
                    None => None,
                };
                let emotion = match &face_box {
                    Some(b) => Some(self.emotion(image, b)?),
                    None => None,
                };
                Ok(PersonPerception { person, face_box, emotion })
            })
            .collect::<Result<Vec<_>, PerceptionError>>()?;
        Ok((out, StageMs { pose_ms, face_emotion_ms: t1.elapsed().as_secs_f64() * 1e3, pose_windows }))
    }
}

/// Time spent in perception's two stages for one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageMs {
    /// Letterbox, YOLO-pose and its decode.
    pub pose_ms: f64,
    /// Face boxes and emotion for every person.
    pub face_emotion_ms: f64,
    /// Windows YOLO ran on (0: the whole frame).
    pub pose_windows: usize,
}

/// Anchors of a YOLO-pose output of shape `dims` with `len` values: `[1, 56, N]` or an error.
fn anchors(model: &OnnxModel, dims: &[i64], len: usize) -> Result<usize, PerceptionError> {
    if dims.len() != 3 || dims[0] != 1 || dims[1] != 56 || len != 56 * dims[2].max(0) as usize {
        let path = model.path().to_owned();
        return Err(PerceptionError::Model { path, detail: format!("output shape {dims:?} is not YOLO-pose's [1, 56, N]") });
    }
    Ok(dims[2] as usize)
}
