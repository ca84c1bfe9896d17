//! `beckon perceive` and `beckon extract`: perception on still images and image folders.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use beckon_dataset::{native, Frame, Session, SessionMeta, TrackerConfig, EMOTION_NAMES};
use beckon_perception::{default_models_dir, ort_library_for, Engine, PerceptionConfig, Perceiver, YoloSize};
use beckon_sources::{ImageFolder, Source};
use beckon_tracking::Tracker;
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
pub enum EngineArg {
    /// ONNX Runtime (the library from the onnxruntime wheel).
    Ort,
    /// tract: pure Rust, no native library (slower on YOLO).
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
    /// Folder with yolo11n-pose-{320,480,640}.onnx and fer-emotion-mini-xception.onnx, as
    /// `beckon models install` fills it (or ../shared/models/reference, which has no 480)
    /// [default: $BECKON_MODELS, else ~/.cache/beckon/models].
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// libonnxruntime.so [default: $BECKON_ORT_LIB, else the models folder's, else the default
    /// models folder's].
    #[arg(long)]
    pub ort_lib: Option<PathBuf>,
    /// YOLO input size.
    #[arg(long, value_enum, default_value = "640")]
    pub size: SizeArg,
    /// Least person score kept.
    #[arg(long, default_value_t = 0.25)]
    pub score_threshold: f32,
    /// Intra-op threads per model (ONNX Runtime; tract runs single-threaded).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// The inference engine.
    #[arg(long, value_enum, default_value = "ort")]
    pub engine: EngineArg,
    /// Refine each face box with BlazeFace (mp-face-detection-short-range.onnx, which
    /// `beckon models install` converts from mediapipe) before the emotion model.
    #[arg(long)]
    pub refine_faces: bool,
}

impl PerceptionArgs {
    pub fn perceiver(&self) -> Result<Perceiver> {
        let models = self.models.clone().unwrap_or_else(default_models_dir);
        Ok(Perceiver::new(PerceptionConfig {
            engine: match self.engine {
                EngineArg::Ort => Engine::Ort { library: self.ort_lib.clone().unwrap_or_else(|| ort_library_for(&models)) },
                EngineArg::Tract => Engine::Tract,
            },
            models,
            size: self.size.yolo(),
            threads: self.threads,
            score_threshold: self.score_threshold,
            refine_faces: self.refine_faces,
        })?)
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

pub fn perceive(args: PerceiveArgs) -> Result<()> {
    let img = read_image(&args.image)?;
    let mut p = args.perception.perceiver()?;
    let persons = p.perceive(&img).with_context(|| args.image.display().to_string())?;
    if args.json {
        let list: Vec<serde_json::Value> = persons
            .iter()
            .map(|q| {
                let emotion = q.emotion.map(|e| EMOTION_NAMES.iter().zip(e).map(|(n, v)| ((*n).to_owned(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>());
                serde_json::json!({"box": q.person.box_in_image, "score": q.person.score, "keypoints": q.person.keypoints_in_image, "face_box": q.face_box, "emotion": emotion})
            })
            .collect();
        println!("{}", serde_json::json!({"image": args.image.display().to_string(), "width": img.width(), "height": img.height(), "persons": list}));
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
            q.person.score, b[0], b[1], b[2], b[3], q.person.keypoints_in_image.iter().filter(|k| k[2] > 0.5).count(), top.unwrap_or_else(|| "none (no face)".into())
        );
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct ExtractArgs {
    /// A video file (anything FFmpeg decodes) or a folder of PNG/JPEG frames (sorted by name).
    #[arg(long)]
    pub source: PathBuf,
    /// Folder to write the Beckon dataset into (one session; no raw frames are stored).
    #[arg(long)]
    pub out: PathBuf,
    /// Session id [default: the source's file or folder name].
    #[arg(long)]
    pub session: Option<String>,
    /// Frames per second of an image folder, for frame times (a video's own rate is used).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Stop after this many frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    #[command(flatten)]
    pub perception: PerceptionArgs,
}

pub fn extract(args: ExtractArgs) -> Result<()> {
    let mut source = if args.source.is_dir() {
        Source::Images(ImageFolder::open(&args.source, args.fps)?)
    } else {
        Source::open(&args.source)?
    };
    let mut p = args.perception.perceiver()?;
    let mut tracker = Tracker::new(TrackerConfig::default());
    let total = args.max_frames.or(source.len_hint()).unwrap_or(0);
    let pb = progress::bar(total, "frames");
    let started = std::time::Instant::now();
    let mut frames = Vec::new();
    let mut size = None;
    while args.max_frames.is_none_or(|m| frames.len() < m) {
        let Some(f) = source.next_frame()? else { break };
        size.get_or_insert([f.image.width(), f.image.height()]);
        let persons = p.perceive(&f.image).with_context(|| format!("{}: frame {}", args.source.display(), f.index))?;
        let mut obs: Vec<_> = persons.iter().map(|q| q.observation()).collect();
        beckon_dataset::assign_tracks(&mut tracker, &mut obs);
        let time_s = (args.fps.is_some() || source.fps().is_some()).then_some(f.time_s);
        frames.push(Frame { frame: frames.len() as u32, time_s, persons: obs });
        pb.set_position(frames.len() as u64);
        pb.set_message(format!("{:.1} fps", frames.len() as f64 / started.elapsed().as_secs_f64().max(1e-9)));
    }
    pb.finish_and_clear();
    anyhow::ensure!(!frames.is_empty(), "{}: no frames", args.source.display());
    let stem = if args.source.is_dir() { args.source.file_name() } else { args.source.file_stem() };
    let id = args.session.clone().unwrap_or_else(|| stem.map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "session".into()));
    let session = Session {
        meta: SessionMeta { id, scene: None, recorded: None, source: args.source.display().to_string(), image_size: size, fps: args.fps.or(source.fps()) },
        frames,
    };
    native::write_dataset(&args.out, std::slice::from_ref(&session)).with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!(
        "wrote {} frames, {} detections, {} tracks to {} ({:.1} fps)",
        session.frames.len(), session.detections(), session.tracks().len(), args.out.display(), session.frames.len() as f64 / started.elapsed().as_secs_f64().max(1e-9)
    );
    Ok(())
}
