//! `beckon bench`: speed measurements that belong in benchmarks, not in tests.

use std::time::Instant;

use anyhow::{Context, Result};
use beckon_features::{FeatureSet, Standardiser, FRAME_DIMS};
use beckon_models::checkpoint::CheckpointHeader;
use beckon_models::{Checkpoint, SplitMix64, Streamer, TemporalConfig};
use clap::Subcommand;
use serde::Serialize;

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

/// Resident and peak resident memory of this process, in MB (Linux `/proc/self/status`).
fn memory_mb() -> (f64, f64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|kb| kb.parse::<f64>().ok())
            .map_or(f64::NAN, |kb| kb / 1024.0)
    };
    (field("VmRSS:"), field("VmHWM:"))
}

/// The synthetic bench clip: `people` copies of astronaut.png's person on a grey 640 x 480
/// canvas, drifting a pixel per frame, 300 frames at 30 fps, encoded once into the cache.
fn synthetic_clip(people: usize) -> Result<std::path::PathBuf> {
    anyhow::ensure!((1..=3).contains(&people), "--people must be 1, 2 or 3, not {people}");
    let path = beckon_perception::cache_dir().join(format!("bench/people-{people}-640x480.mp4"));
    if path.is_file() {
        return Ok(path);
    }
    let src = std::path::Path::new("../shared/media/astronaut.png");
    let person = image::open(src).with_context(|| format!("{}: needed to make the bench clip", src.display()))?.to_rgb8();
    // Each copy fills an equal share of the width, at most the full height.
    let side = (640 / people as u32).min(480) - 10;
    let person = image::imageops::resize(&person, side, side, image::imageops::FilterType::Triangle);
    std::fs::create_dir_all(path.parent().unwrap_or(std::path::Path::new("."))).with_context(|| path.display().to_string())?;
    let mut writer = beckon_sources::VideoWriter::create(&path, 640, 480, 30.0)?;
    for f in 0..300u32 {
        let mut canvas = image::RgbImage::from_pixel(640, 480, image::Rgb([120, 120, 120]));
        for k in 0..people as u32 {
            let x = k * (640 / people as u32) + (f % 10);
            image::imageops::replace(&mut canvas, &person, i64::from(x), i64::from(480 - side));
        }
        writer.write(&canvas)?;
    }
    writer.finish()?;
    Ok(path)
}

fn stage(v: &[f64]) -> serde_json::Value {
    if v.is_empty() {
        return serde_json::json!({"median": null, "p99": null});
    }
    let (m, p99) = quantiles(v.to_vec());
    serde_json::json!({"median": m, "p99": p99})
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Run { source, people, model, seconds, realtime, json, perception } => {
            beckon_models::set_threads(perception.threads);
            let source = match source {
                Some(s) => s,
                None => synthetic_clip(people)?,
            };
            let ckpt = beckon_models::checkpoint::load(&model)?;
            let rule = beckon_runtime::EngagementConfig::paper(ckpt.header.threshold);
            let mut pipeline = beckon_runtime::Pipeline::new(&ckpt, perception.perceiver()?, rule);
            let names = ["decode", "pose", "face_emotion", "tracking", "intent", "total"];
            let mut times: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
            let (mut frames, mut dropped, mut persons) = (0usize, 0usize, 0usize);
            let mut rss_start = f64::NAN;
            let started = Instant::now();
            let mut offset = 0.0f64;
            let (mut rss_over_time, mut next_sample) = (Vec::new(), 0.0f64);
            'passes: loop {
                let mut src = beckon_sources::Source::open(&source)?;
                let mut last_time = 0.0;
                loop {
                    let t = Instant::now();
                    let Some(f) = src.next_frame()? else { break };
                    let decode_ms = t.elapsed().as_secs_f64() * 1e3;
                    last_time = f.time_s;
                    let clock = offset + f.time_s;
                    if realtime && frames > 0 && started.elapsed().as_secs_f64() > clock + 1e-3 {
                        dropped += 1;
                        continue;
                    }
                    let step = pipeline.step(&f.image, frames as u64, clock).with_context(|| format!("{}: frame {}", source.display(), f.index))?;
                    let st = step.times;
                    let total = decode_ms + st.pose_ms + st.face_emotion_ms + st.tracking_ms + st.intent_ms;
                    for (v, x) in times.iter_mut().zip([decode_ms, st.pose_ms, st.face_emotion_ms, st.tracking_ms, st.intent_ms, total]) {
                        v.push(x);
                    }
                    persons += step.observations.len();
                    frames += 1;
                    if frames == 1 {
                        rss_start = memory_mb().0;
                    }
                    // Memory over time: one sample every 10 s.
                    let now = started.elapsed().as_secs_f64();
                    if now >= next_sample {
                        rss_over_time.push([now.round(), memory_mb().0]);
                        next_sample += 10.0;
                    }
                    if seconds.is_some_and(|s| started.elapsed().as_secs_f64() >= s) {
                        break 'passes;
                    }
                }
                offset += last_time + 1.0 / src.fps().unwrap_or(30.0);
                if seconds.is_none_or(|s| started.elapsed().as_secs_f64() >= s) {
                    break;
                }
            }
            let elapsed = started.elapsed().as_secs_f64();
            let (rss_end, peak) = memory_mb();
            let stages: serde_json::Map<String, serde_json::Value> = names.iter().zip(&times).map(|(n, v)| ((*n).to_owned(), stage(v))).collect();
            let report = serde_json::json!({
                "source": source.display().to_string(),
                "size": perception.size.yolo().pixels(),
                "threads": perception.threads,
                "realtime": realtime,
                "frames": frames,
                "dropped": dropped,
                "seconds": elapsed,
                "fps": frames as f64 / elapsed.max(1e-9),
                "people_per_frame": persons as f64 / frames.max(1) as f64,
                "stages_ms": stages,
                "rss_start_mb": rss_start,
                "rss_end_mb": rss_end,
                "peak_rss_mb": peak,
                "rss_mb_over_time": rss_over_time,
                "machine": beckon_evaluation::report::machine(perception.threads),
            });
            if json {
                println!("{report}");
            } else {
                let med = |k: &str| report["stages_ms"][k]["median"].as_f64().unwrap_or(f64::NAN);
                println!(
                    "{frames} frames ({dropped} dropped) in {elapsed:.1} s: {:.1} fps, {:.1} people/frame; median ms: decode {:.1}, pose {:.1}, face+emotion {:.1}, tracking {:.2}, intent {:.2}, total {:.1}; RSS {rss_start:.0} -> {rss_end:.0} MB, peak {peak:.0} MB ({} thread(s))",
                    report["fps"].as_f64().unwrap_or(0.0),
                    report["people_per_frame"].as_f64().unwrap_or(0.0),
                    med("decode"), med("pose"), med("face_emotion"), med("tracking"), med("intent"), med("total"),
                    perception.threads
                );
            }
            Ok(())
        }
        BenchCommand::Perceive { image, runs, json, perception } => {
            let img = image::open(&image).map_err(|e| anyhow::anyhow!("{}: not a readable image ({e})", image.display()))?.to_rgb8();
            let mut p = perception.perceiver()?;
            for _ in 0..5 {
                p.perceive(&img)?;
            }
            let runs = runs.max(1);
            let (mut pose_ms, mut total_ms, mut letterbox_ms) = (Vec::with_capacity(runs), Vec::with_capacity(runs), Vec::with_capacity(runs));
            let side = p.config().size.pixels();
            for _ in 0..runs {
                let t = Instant::now();
                std::hint::black_box(beckon_perception::image_ops::letterbox(&img, side));
                letterbox_ms.push(t.elapsed().as_secs_f64() * 1e3);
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
            let (lm, l99) = quantiles(letterbox_ms);
            let size = p.config().size.pixels();
            let report = serde_json::json!({"image": image.display().to_string(), "size": size, "threads": perception.threads, "runs": runs,
                "engine": format!("{:?}", perception.engine).to_lowercase(), "refine_faces": perception.refine_faces,
                "stages_ms": {"letterbox": {"median": lm, "p99": l99}, "pose": {"median": pm, "p99": p99}, "face_emotion": {"median": em, "p99": e99}, "total": {"median": tm, "p99": t99}},
                "machine": beckon_evaluation::report::machine(perception.threads)});
            if json {
                println!("{report}");
            } else {
                println!("perception at {size}: letterbox+pose+decode {pm:.1} ms (p99 {p99:.1}; letterbox alone {lm:.2}), face+emotion {em:.1} ms, whole step {tm:.1} ms (p99 {t99:.1}), {} thread(s), {runs} runs", perception.threads);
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
            let mean_us = us.iter().sum::<f64>() / us.len() as f64;
            let (median_us, p99_us) = quantiles(us);
            let r = StreamReport {
                arch: ckpt.header.model.arch.name().to_owned(),
                frames,
                threads,
                median_us,
                p99_us,
                mean_us,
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

