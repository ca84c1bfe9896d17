//! `beckon bench`: speed measurements that belong in benchmarks, not in tests.

use anyhow::{Context, Result};
use beckon_core::models_dir::cache_dir;
use beckon_evaluation::bench::{bench_train, TrainBenchConfig};
use beckon_runtime::bench::{bench_perceive, bench_stream, untrained_checkpoint, write_synthetic_clip, BenchSink, Quantiles};
use beckon_runtime::{run_frames, LoopConfig, Pipeline};
use beckon_sources::Source;
use clap::Subcommand;

use super::model_args::ArchArg;

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Per-stage perception latency on one image: the letterbox alone, letterbox + YOLO-pose +
    /// decode, face box (+ BlazeFace with --refine-faces) + emotion, and the whole step, on the
    /// chosen engine and threads.
    Perceive {
        /// A PNG or JPEG image.
        image: std::path::PathBuf,
        /// Timed repetitions (after 5 warm-up runs).
        #[arg(long, default_value_t = 50)]
        runs: usize,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        perception: super::perceive::PerceptionArgs,
    },
    /// The whole live pipeline, end to end: decode, pose, face + emotion, tracking, intent.
    /// Prints fps, frames, dropped, per-stage median/p99 ms and memory (peak, start, end RSS).
    /// Run it with `--threads 1` and `--threads 2` to compare.
    Run {
        /// A video file or frame folder [default: a synthetic 640x480 clip, see --people].
        #[arg(long)]
        source: Option<std::path::PathBuf>,
        /// Without --source: a 640 x 480, 30 fps clip of this many people (1, 2 or 3), made once
        /// from ../shared/media/astronaut.png into the cache.
        #[arg(long, default_value_t = 1)]
        people: usize,
        /// Intent checkpoint.
        #[arg(long, default_value = "models/default.bkn")]
        model: std::path::PathBuf,
        /// Keep looping the source until this many seconds have passed (memory over time);
        /// default: one pass.
        #[arg(long)]
        seconds: Option<f64>,
        /// Drop frames when the pipeline falls behind the source's clock, as live input would.
        #[arg(long)]
        realtime: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        perception: super::perceive::PerceptionArgs,
    },
    /// Pose on windows around tracked people (`--pose-windows N`) and frames held between
    /// perceived ones (`--perceive-every K`) against the whole frame perceived, on the same
    /// frames: share of frames in windows and held, recall of the whole frame's people (score
    /// above 0.5, matched at IoU 0.5 or more), extra detections, keypoint distance (px and
    /// share of box height; apart on held frames) and confidence difference of matched people,
    /// pose ms of each. Each frame is perceived twice.
    Windows {
        /// A video file or frame folder [default: ../shared/media/vtest.avi].
        #[arg(long, default_value = "../shared/media/vtest.avi")]
        source: std::path::PathBuf,
        /// At most this many frames from the start.
        #[arg(long, default_value_t = 300, value_parser = super::values::at_least_one)]
        frames: usize,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        perception: super::perceive::PerceptionArgs,
    },
    /// Training throughput of the paper's multimodal models (Transformer 256 wide, GRU 96; batch
    /// 64, Adam) on every window of a dataset: seconds per epoch and windows per second, one JSON
    /// line per model in the shape of ../shared/reference/torch_train_bench.py's, for
    /// scripts/bench_training.sh to compare side by side.
    Train {
        /// Labelled dataset folder (the release or a Beckon dataset).
        #[arg(long, default_value = "../shared/data/mint-rvae/Env1_2")]
        data: std::path::PathBuf,
        /// Models to time, comma-separated.
        #[arg(long, value_enum, value_delimiter = ',', default_value = "transformer,gru")]
        arch: Vec<ArchArg>,
        /// Window stride.
        #[arg(long, default_value_t = 1, value_parser = super::values::at_least_one)]
        stride: usize,
        /// Epochs per model (the first is left out of the median).
        #[arg(long, default_value_t = 3, value_parser = super::values::at_least_one)]
        epochs: usize,
        /// The Transformer's feed-forward width.
        #[arg(long, default_value_t = 256, value_parser = super::values::at_least_one)]
        ff: usize,
        /// Worker threads for tensor kernels.
        #[arg(long, default_value_t = 1, value_parser = super::values::at_least_one)]
        threads: usize,
        /// Seeds initialisation and shuffling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Per-frame latency of streaming inference for one track (random weights and inputs:
    /// the cost does not depend on their values).
    Stream {
        /// Backbone.
        #[arg(long, value_enum, default_value = "gru")]
        arch: ArchArg,
        /// Use a checkpoint instead of a randomly initialised paper-sized multimodal model.
        #[arg(long)]
        model: Option<std::path::PathBuf>,
        /// Frames to time (after 100 warm-up frames).
        #[arg(long, default_value_t = 5000)]
        frames: usize,
        /// Worker threads for tensor kernels.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

/// The synthetic bench clip for `people`, made once into the cache.
fn synthetic_clip(people: usize) -> Result<std::path::PathBuf> {
    anyhow::ensure!((1..=3).contains(&people), "--people must be 1, 2 or 3, not {people}");
    let path = cache_dir().join(format!("bench/people-{people}-640x480.mp4"));
    if path.is_file() {
        return Ok(path);
    }
    let src = std::path::Path::new("../shared/media/astronaut.png");
    let person = image::open(src).with_context(|| format!("{}: needed to make the bench clip", src.display()))?.to_rgb8();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
    }
    write_synthetic_clip(&path, &person, people as u32)?;
    Ok(path)
}

fn ms(q: Quantiles) -> f64 {
    q.median.unwrap_or(f64::NAN)
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Run { source, people, model, seconds, realtime, json, perception } => {
            beckon_models::set_threads(perception.threads);
            let source = match source {
                Some(s) => s,
                None => synthetic_clip(people)?,
            };
            let ckpt = beckon_intent::load(&model)?;
            let mut pipeline = Pipeline::with_workers(&ckpt, perception.perceivers()?, ckpt.header.engagement_rule(None))?;
            let mut sink = BenchSink::default();
            let config = LoopConfig { realtime, repeat_for_s: seconds, ..LoopConfig::default() };
            let name = source.display().to_string();
            let (summary, outcome) =
                run_frames(&name, Source::open(&source)?, &mut || Source::open(&source), &mut pipeline, &config, &mut [&mut sink]);
            outcome?;
            let r = sink.report(&summary, &perception.config(), perception.workers, realtime);
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                let s = r.stages_ms;
                println!(
                    "{} frames ({} dropped) in {:.1} s at {}: {:.1} fps, {:.1} people/frame, {:.0} % of frames in pose windows, {:.0} % held; latency p50 {:.1} ms, p99 {:.1} ms; median ms: decode {:.1}, pose {:.1}, face+emotion {:.1}, tracking {:.2}, intent {:.2}; RSS {:.0} -> {:.0} MB, peak {:.0} MB ({} worker(s) x {} thread(s))",
                    r.frames, r.dropped, r.seconds, r.yolo_input.as_deref().unwrap_or("-"), r.fps, r.people_per_frame, 100.0 * r.windowed_share, 100.0 * r.held_share,
                    ms(r.latency_ms), r.latency_ms.p99.unwrap_or(f64::NAN),
                    ms(s.decode), ms(s.pose), ms(s.face_emotion), ms(s.tracking), ms(s.intent),
                    r.rss_start_mb, r.rss_end_mb, r.peak_rss_mb, r.workers, r.threads
                );
            }
            Ok(())
        }
        BenchCommand::Windows { source, frames, json, perception } => {
            anyhow::ensure!(
                perception.pose_windows.is_some() || perception.perceive_every > 1,
                "bench windows needs --pose-windows N or --perceive-every K (K > 1)"
            );
            let whole_config = beckon_perception::PerceptionConfig {
                looking: beckon_perception::Looking::WholeFrames,
                perceive_every: 1,
                tiles: None,
                ..perception.config()
            };
            let mut whole = beckon_perception::Perceiver::new(whole_config)?;
            let mut windowed = Pipeline::perception_only(perception.perceiver()?);
            let mut src = Source::open(&source)?;
            let mut images = std::iter::from_fn(|| src.next_frame().transpose()).take(frames).map(|f| f.map(|f| f.image));
            let name = source.display().to_string();
            let r = beckon_runtime::bench::bench_windows(&name, &mut whole, &mut windowed, &mut images)?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                let m = |s: beckon_runtime::bench::Spread| (s.median.unwrap_or(f64::NAN), s.p95.unwrap_or(f64::NAN));
                let ((kp, kp95), (kb, kb95), (c, c95)) = (m(r.keypoint_px), m(r.keypoint_of_box), m(r.confidence_diff));
                let (hp, hp95) = m(r.held_keypoint_px);
                println!(
                    "{} frames of {}, whole every {}, perceived every {}: {:.0} % in windows, {:.0} % held; recall {:.3} of {} people, {:.3} extra per frame; keypoints {:.2} px median / {:.2} p95 ({:.4} / {:.4} of box height), on held frames {:.2} / {:.2} px; |confidence diff| {:.3} / {:.3}; pose median {:.1} ms whole vs {:.1} ms windowed",
                    r.frames, r.source, r.whole_every, r.perceive_every, 100.0 * r.windowed_share, 100.0 * r.held_share, r.recall, r.people, r.extra_per_frame,
                    kp, kp95, kb, kb95, hp, hp95, c, c95, ms(r.pose_ms_whole), ms(r.pose_ms_windowed)
                );
            }
            Ok(())
        }
        BenchCommand::Perceive { image, runs, json, perception } => {
            let img = image::open(&image).with_context(|| format!("{}: not a readable image", image.display()))?.to_rgb8();
            let mut p = perception.perceiver()?;
            let r = bench_perceive(&mut p, &img, runs)?;
            if json {
                let engine = format!("{:?}", perception.engine).to_lowercase();
                let report = PerceiveJson {
                    image: image.display().to_string(),
                    threads: perception.threads,
                    engine,
                    refine_faces: perception.refine_faces,
                    bench: &r,
                    machine: beckon_core::Machine::this(perception.threads),
                };
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!(
                    "perception at {} ({}): letterbox+pose+decode {:.1} ms (p99 {:.1}; letterbox alone {:.2}), face+emotion {:.1} ms, whole step {:.1} ms (p99 {:.1}), {} thread(s), {} runs",
                    r.size,
                    r.yolo_input,
                    ms(r.stages_ms.pose),
                    r.stages_ms.pose.p99.unwrap_or(f64::NAN),
                    ms(r.stages_ms.letterbox),
                    ms(r.stages_ms.face_emotion),
                    ms(r.stages_ms.total),
                    r.stages_ms.total.p99.unwrap_or(f64::NAN),
                    perception.threads,
                    r.runs
                );
            }
            Ok(())
        }
        BenchCommand::Train { data, arch, stride, epochs, ff, threads, seed } => {
            beckon_models::set_threads(threads);
            let (_, sessions) = super::data::load(&data)?;
            let seqs =
                beckon_features::track_sequences(&sessions).with_context(|| format!("{}: training needs labelled data", data.display()))?;
            let cfg = TrainBenchConfig { stride, epochs, d_ff: ff, threads, seed };
            for a in arch {
                let r =
                    bench_train(&seqs, a.into(), &cfg, &mut |e| eprintln!("bench train: {:?} epoch {}: {:.2} s", a, e.epoch, e.seconds))?;
                println!("{}", serde_json::to_string(&r)?);
            }
            Ok(())
        }
        BenchCommand::Stream { arch, model, frames, threads, json } => {
            beckon_models::set_threads(threads);
            let ckpt = match model {
                Some(p) => beckon_intent::load(&p)?,
                None => untrained_checkpoint(arch.into()).map_err(anyhow::Error::msg)?,
            };
            let r = bench_stream(&ckpt, frames, threads);
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!(
                    "{} streaming: median {:.1} us, p99 {:.1} us, mean {:.1} us per frame over {} frames, {} thread(s)",
                    r.arch.name(),
                    r.median_us,
                    r.p99_us,
                    r.mean_us,
                    r.frames,
                    r.threads
                );
            }
            Ok(())
        }
    }
}

/// `bench perceive --json`: the measurement with what it was measured on.
#[derive(Debug, serde::Serialize)]
struct PerceiveJson<'a> {
    image: String,
    threads: usize,
    engine: String,
    refine_faces: bool,
    #[serde(flatten)]
    bench: &'a beckon_runtime::bench::PerceiveBench,
    machine: beckon_core::Machine,
}
