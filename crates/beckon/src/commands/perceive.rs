//! `beckon perceive` and `beckon extract`: perception on still images and image folders.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use beckon_dataset::{native, Session, SessionMeta, EMOTION_NAMES};
use beckon_perception::{Engine, Looking, ModelsDir, Perceiver, PerceptionConfig, PerceptionError, YoloShape, YoloSize};
use beckon_runtime::sinks::SessionSink;
use beckon_runtime::{run_frames, Event, LoopConfig, LoopFrame, Pipeline, RunSummary, Sink, SinkError, Step};
use beckon_sources::{Source, SourceOptions};
use clap::{Args, ValueEnum};

use crate::progress;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SizeArg {
    #[value(name = "320")]
    S320,
    #[value(name = "480")]
    S480,
    #[value(name = "640")]
    S640,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ShapeArg {
    /// Pad to the --size square (Ultralytics' ONNX export).
    Square,
    /// Pad only to a multiple of 32: a 640 x 480 frame stays 640 x 480 at --size 640
    /// (Ultralytics' own inference with PyTorch weights; 1.3x the frame rate at 640, and it
    /// finds fewer small, distant people); the square when the models folder has no such file.
    Fitted,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EngineArg {
    /// ONNX Runtime (the library from the onnxruntime wheel).
    Ort,
    /// tract: pure Rust, no native library (slower on YOLO); in a build with `--features tract`.
    Tract,
}

impl SizeArg {
    /// The perception input size.
    pub fn yolo(self) -> YoloSize {
        match self {
            SizeArg::S320 => YoloSize::S320,
            SizeArg::S480 => YoloSize::S480,
            SizeArg::S640 => YoloSize::S640,
        }
    }
}

/// Where the models and ONNX Runtime are.
#[derive(Debug, Clone, Args)]
pub struct PerceptionArgs {
    /// Folder with yolo11n-pose-{320,480,640}.onnx (and the fitted yolo11n-pose-WxH.onnx) and
    /// fer-emotion-mini-xception.onnx, as `beckon models install` fills it (or
    /// ../shared/models/reference, which has no 480 and no fitted inputs)
    /// [default: $BECKON_MODELS, else ~/.cache/beckon/models].
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// libonnxruntime.so [default: $BECKON_ORT_LIB, else the models folder's, else the default
    /// models folder's].
    #[arg(long)]
    pub ort_lib: Option<PathBuf>,
    /// YOLO input size (the frame's long side).
    #[arg(long, value_enum, default_value = "640")]
    pub size: SizeArg,
    /// How the frame is padded for YOLO.
    #[arg(long, value_enum, default_value = "square")]
    pub yolo_input: ShapeArg,
    /// Least person score kept.
    #[arg(long, default_value_t = 0.25, value_parser = super::values::probability)]
    pub score_threshold: f32,
    /// Intra-op threads per model (ONNX Runtime; tract runs single-threaded).
    #[arg(long, default_value_t = 1, value_parser = super::values::threads)]
    pub threads: usize,
    /// The inference engine.
    #[arg(long, value_enum, default_value = "ort")]
    pub engine: EngineArg,
    /// Frames perceived at once, each by its own copy of the models on a thread of its own
    /// (`run` and `bench run`) [default: the cores this process may use].
    /// Tracking and intent stay in frame order: the same events as one worker. On two cores two
    /// workers of one thread nearly double throughput at 640; a frame's latency does not fall.
    /// Each holds its own models (~80 MB at 640): at most two per core.
    #[arg(long, default_value_t = super::values::cores(), value_parser = super::values::workers)]
    pub workers: usize,
    /// Refine each face box with BlazeFace (mp-face-detection-short-range.onnx, which
    /// `beckon models install` converts from mediapipe) before the emotion model.
    #[arg(long)]
    pub refine_faces: bool,
    /// Pose on windows around tracked people: YOLO sees every N-th frame whole, and frames in
    /// between only in windows of the same letterboxed input (any shape the models folder has
    /// a model for, the cheapest that holds them) around the people tracked two frames before
    /// (whole again when nobody was there, when a window lost someone, or when the windows
    /// would cost 3/4 of the frame). A newcomer is found within N frames. Off by
    /// default (every frame whole); costs measured in docs/history.md. On `run`, `bench run`,
    /// `eval trials` and `extract`; stills are always whole.
    #[arg(long, value_name = "N", value_parser = super::values::at_least_one)]
    pub pose_windows: Option<usize>,
    /// Perceive (pose, face and emotion) every K-th frame only: each frame between repeats the
    /// last perceived frame's people, their features held, and the intent model still steps
    /// on its clock. Throughput up to K times; a frame between is up to K - 1 frames stale.
    /// 1 (the default): every frame. At most 5, the tracks' memory. Costs measured in
    /// docs/history.md. On `run`, `bench run`, `eval trials` and `extract`.
    #[arg(long, value_name = "K", default_value_t = 1,
          value_parser = clap::value_parser!(u32).range(1..=i64::from(beckon_runtime::pipeline::MAX_PERCEIVE_EVERY)))]
    pub perceive_every: u32,
    /// Also look at whole frames as COLSxROWS overlapping tiles (e.g. 2x2), each enlarged to
    /// the YOLO input, for people too small for the whole frame (a far-field camera): one more
    /// YOLO run per tile (measured in docs/history.md). Off by default.
    #[arg(long, value_name = "COLSxROWS", value_parser = beckon_perception::tiles::Tiles::parse)]
    pub tiles: Option<beckon_perception::tiles::Tiles>,
}

impl PerceptionArgs {
    /// The perception settings these flags give.
    pub fn config(&self) -> PerceptionConfig {
        let models = self.models.clone().map_or_else(ModelsDir::default_location, ModelsDir::at);
        PerceptionConfig {
            engine: match self.engine {
                EngineArg::Ort => Engine::Ort { library: self.ort_lib.clone().unwrap_or_else(|| models.ort_library()) },
                EngineArg::Tract => Engine::Tract,
            },
            models: models.root().to_owned(),
            size: self.size.yolo(),
            shape: self.shape(),
            threads: self.threads,
            score_threshold: self.score_threshold,
            refine_faces: self.refine_faces,
            looking: match self.pose_windows {
                Some(n) => Looking::Windows { whole_every: u32::try_from(n).unwrap_or(u32::MAX) },
                None => Looking::WholeFrames,
            },
            perceive_every: self.perceive_every,
            tiles: self.tiles,
        }
    }

    /// How frames are padded for YOLO.
    pub fn shape(&self) -> YoloShape {
        match self.yolo_input {
            ShapeArg::Fitted => YoloShape::Fitted,
            ShapeArg::Square => YoloShape::Square,
        }
    }

    /// A perceiver with these settings (models loaded).
    pub fn perceiver(&self) -> Result<Perceiver, PerceptionError> {
        Perceiver::new(self.config())
    }

    /// One perceiver per `--workers`.
    pub fn perceivers(&self) -> Result<Vec<Perceiver>, PerceptionError> {
        (0..self.workers).map(|_| self.perceiver()).collect()
    }
}

#[derive(Debug, Args)]
pub struct PerceiveArgs {
    /// A PNG or JPEG image.
    pub image: PathBuf,
    /// Print JSON: {"image", "width", "height", "persons": [{"box", "score", "keypoints",
    /// "face_box", "emotion"}]}, all in image pixels.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub perception: PerceptionArgs,
}

fn read_image(path: &Path) -> Result<image::RgbImage> {
    let img = image::open(path).with_context(|| format!("{}: not a readable PNG or JPEG image", path.display()))?;
    anyhow::ensure!(img.width() > 0 && img.height() > 0, "{}: image is {} x {} pixels", path.display(), img.width(), img.height());
    Ok(img.to_rgb8())
}

/// `perceive --json` (fields in alphabetical order, as the output has always had them).
#[derive(Debug, serde::Serialize)]
struct PerceiveJson {
    height: u32,
    image: String,
    persons: Vec<PersonJson>,
    width: u32,
}

/// One person of `perceive --json`, in image pixels.
#[derive(Debug, serde::Serialize)]
struct PersonJson {
    #[serde(rename = "box")]
    box_in_image: [f32; 4],
    emotion: Option<std::collections::BTreeMap<&'static str, f32>>,
    face_box: Option<[f32; 4]>,
    keypoints: [[f32; 3]; beckon_core::KEYPOINTS],
    score: f32,
}

pub fn perceive(args: PerceiveArgs) -> Result<()> {
    let img = read_image(&args.image)?;
    let mut p = args.perception.perceiver()?;
    let persons = p.perceive(&img).with_context(|| args.image.display().to_string())?;
    if args.json {
        let persons = persons
            .iter()
            .map(|q| PersonJson {
                box_in_image: q.person.box_in_image,
                emotion: q.emotion.map(|e| EMOTION_NAMES.into_iter().zip(e).collect()),
                face_box: q.face_box,
                keypoints: q.person.keypoints_in_image,
                score: q.person.score,
            })
            .collect();
        let report = PerceiveJson { height: img.height(), image: args.image.display().to_string(), persons, width: img.width() };
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!("{}: {} x {}, {} person(s)", args.image.display(), img.width(), img.height(), persons.len());
    for (i, q) in persons.iter().enumerate() {
        let b = q.person.box_in_image;
        let top = q.emotion.map(|e| {
            let k = (0..e.len()).max_by(|&a, &c| e[a].total_cmp(&e[c])).unwrap_or(0);
            format!("{} {:.2}", EMOTION_NAMES[k], e[k])
        });
        println!(
            "  person {i}: score {:.2}, box [{:.0}, {:.0}, {:.0}, {:.0}], {} visible keypoints, emotion {}",
            q.person.score,
            b[0],
            b[1],
            b[2],
            b[3],
            q.person.keypoints_in_image.iter().filter(|k| k[2] > 0.5).count(),
            top.unwrap_or_else(|| "none (no face)".into())
        );
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct ExtractArgs {
    /// A video file (anything FFmpeg decodes), a folder of PNG/JPEG frames (sorted by name), or
    /// a ROS 2 bag (a rosbag2 folder or an .mcap file; frame times from the images' stamps).
    #[arg(long)]
    pub source: PathBuf,
    /// A bag's image topic (sensor_msgs/Image or CompressedImage) [default: its only one].
    #[arg(long)]
    pub topic: Option<String>,
    /// Folder to write the Beckon dataset into (one session; no raw frames are stored).
    #[arg(long)]
    pub out: PathBuf,
    /// Session id [default: the source's file or folder name].
    #[arg(long)]
    pub session: Option<String>,
    /// Frames per second of an image folder, for frame times (a video's own rate is used).
    #[arg(long, value_parser = super::values::frame_rate)]
    pub fps: Option<f64>,
    /// Stop after this many frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    #[command(flatten)]
    pub perception: PerceptionArgs,
}

/// Moves the progress bar as frames are processed.
struct ProgressSink(indicatif::ProgressBar);

impl Sink for ProgressSink {
    fn frame(&mut self, _: &LoopFrame<'_>, _: &Step) -> Result<(), SinkError> {
        self.0.inc(1);
        Ok(())
    }

    fn finish(&mut self, _: &[Event], _: &RunSummary) -> Result<(), SinkError> {
        self.0.finish_and_clear();
        Ok(())
    }
}

pub fn extract(args: ExtractArgs) -> Result<()> {
    let options = SourceOptions { fps: args.fps, topic: args.topic.clone() };
    let source = Source::open_with(&args.source, &options)?;
    let total = args.max_frames.or(source.len_hint()).unwrap_or(0);
    let mut pipeline = Pipeline::perception_only(args.perception.perceiver()?);
    let mut collect = SessionSink::default();
    let mut progress = ProgressSink(progress::bar(total, "frames"));
    let config = LoopConfig { max_frames: args.max_frames, ..LoopConfig::default() };
    let name = args.source.display().to_string();
    let reopen = &mut || Source::open_with(&args.source, &options);
    let (summary, outcome) = run_frames(&name, source, reopen, &mut pipeline, &config, &mut [&mut collect, &mut progress]);
    outcome?;
    let frames = collect.frames;
    anyhow::ensure!(!frames.is_empty(), "{}: no frames", args.source.display());
    let stem = if args.source.is_dir() { args.source.file_name() } else { args.source.file_stem() };
    let id = args.session.clone().unwrap_or_else(|| stem.map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "session".into()));
    let session = Session {
        meta: SessionMeta {
            id,
            scene: None,
            recorded: None,
            source: name,
            image_size: collect.image_size,
            fps: args.fps.or(summary.source_fps),
        },
        frames,
    };
    native::write_dataset(&args.out, std::slice::from_ref(&session)).with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!(
        "wrote {} frames, {} detections, {} tracks to {} ({:.1} fps)",
        session.frames.len(),
        session.detections(),
        session.tracks().len(),
        args.out.display(),
        summary.achieved_fps
    );
    Ok(())
}
