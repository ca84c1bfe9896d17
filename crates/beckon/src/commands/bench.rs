//! `beckon bench`: speed measurements that belong in benchmarks, not in tests.

use std::time::Instant;

use anyhow::Result;
use beckon_features::{FeatureSet, Standardiser, FRAME_DIMS};
use beckon_models::checkpoint::CheckpointHeader;
use beckon_models::{Checkpoint, SplitMix64, Streamer, TemporalConfig};
use clap::Subcommand;
use serde::Serialize;

use super::model_args::ArchArg;

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Per-stage perception latency on one image: letterbox + YOLO-pose + decode, then face box
    /// + emotion, and the whole step (ONNX Runtime, the given threads).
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

#[derive(Debug, Serialize)]
struct StreamReport {
    arch: String,
    frames: usize,
    threads: usize,
    median_us: f64,
    p99_us: f64,
    mean_us: f64,
    machine: serde_json::Value,
}

fn quantiles(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.99))
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Perceive { image, runs, json, perception } => {
            let img = image::open(&image).map_err(|e| anyhow::anyhow!("{}: not a readable image ({e})", image.display()))?.to_rgb8();
            let mut p = perception.perceiver()?;
            for _ in 0..5 {
                p.perceive(&img)?;
            }
            let runs = runs.max(1);
            let (mut pose_ms, mut total_ms) = (Vec::with_capacity(runs), Vec::with_capacity(runs));
            for _ in 0..runs {
                let t = Instant::now();
                std::hint::black_box(p.detect(&img)?);
                pose_ms.push(t.elapsed().as_secs_f64() * 1e3);
                let t = Instant::now();
                std::hint::black_box(p.perceive(&img)?);
                total_ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
            let face_emotion_ms: Vec<f64> = total_ms.iter().zip(&pose_ms).map(|(t, p)| (t - p).max(0.0)).collect();
            let (pm, p99) = quantiles(pose_ms);
            let (em, e99) = quantiles(face_emotion_ms);
            let (tm, t99) = quantiles(total_ms);
            let size = p.config().size.pixels();
            let report = serde_json::json!({"image": image.display().to_string(), "size": size, "threads": perception.threads, "runs": runs,
                "stages_ms": {"pose": {"median": pm, "p99": p99}, "face_emotion": {"median": em, "p99": e99}, "total": {"median": tm, "p99": t99}},
                "machine": beckon_evaluation::report::machine(perception.threads)});
            if json {
                println!("{report}");
            } else {
                println!("perception at {size}: letterbox+pose+decode {pm:.1} ms (p99 {p99:.1}), face+emotion {em:.1} ms, whole step {tm:.1} ms (p99 {t99:.1}), {} thread(s), {runs} runs", perception.threads);
            }
            Ok(())
        }
        BenchCommand::Stream { arch, model, frames, threads, json } => {
            beckon_models::set_threads(threads);
            let ckpt = match model {
                Some(p) => beckon_models::checkpoint::load(&p)?,
                None => {
                    let cfg = TemporalConfig::paper(arch.into(), FRAME_DIMS);
                    let model = beckon_models::with_seed(1, |d| cfg.init(d));
                    let st = Standardiser { mean: vec![0.0; 34], sd: vec![1.0; 34], fitted_frames: 0 };
                    Checkpoint { header: CheckpointHeader::new(cfg, FeatureSet::Multimodal, st, 0.5, serde_json::Value::Null), model }
                }
            };
            let mut rng = SplitMix64::new(7);
            let mut streamer = Streamer::new(&ckpt);
            let mut frame = || std::array::from_fn::<f32, FRAME_DIMS, _>(|_| rng.below(1000) as f32 / 1000.0);
            for _ in 0..100 {
                streamer.push(&frame());
            }
            let frames = frames.max(1);
            let mut us: Vec<f64> = Vec::with_capacity(frames);
            for _ in 0..frames {
                let f = frame();
                let t = Instant::now();
                std::hint::black_box(streamer.push(&f));
                us.push(t.elapsed().as_secs_f64() * 1e6);
            }
            us.sort_by(f64::total_cmp);
            let q = |p: f64| us[((us.len() - 1) as f64 * p).round() as usize];
            let r = StreamReport {
                arch: ckpt.header.model.arch.name().to_owned(),
                frames,
                threads,
                median_us: q(0.5),
                p99_us: q(0.99),
                mean_us: us.iter().sum::<f64>() / us.len() as f64,
                machine: beckon_evaluation::report::machine(threads),
            };
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!(
                    "{} streaming: median {:.1} us, p99 {:.1} us, mean {:.1} us per frame over {} frames, {} thread(s)",
                    r.arch, r.median_us, r.p99_us, r.mean_us, frames, threads
                );
            }
            Ok(())
        }
    }
}
