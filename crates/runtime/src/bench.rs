//! Speed measurements behind `beckon bench`: the live pipeline end to end (a sink of the one
//! frame loop), perception alone on one image, and streaming inference for one track.

use std::time::Instant;

use beckon_core::rng::SplitMix64;
use beckon_core::Machine;
use beckon_features::{FeatureSet, Standardiser, COORD_DIMS, FRAME_DIMS};
use beckon_intent::{Arch, CheckpointHeader, LiveCheckpoint, LiveModel, Streamer, TemporalConfig};
use beckon_perception::{Perceiver, PerceptionConfig, PerceptionError};
use beckon_sources::{SourceError, VideoWriter};
use image::RgbImage;
use serde::Serialize;

use crate::frame_loop::{LoopFrame, RunSummary, Sink, SinkError};
use crate::{Event, Step};

/// Median and 99th percentile of a stage, in milliseconds (or microseconds where named);
/// `null` when nothing was timed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quantiles {
    /// 50th percentile.
    pub median: Option<f64>,
    /// 99th percentile (nearest rank).
    pub p99: Option<f64>,
}

/// The nearest-rank `p` quantile of ascending `sorted` values; `None` when there are none.
pub fn nearest_rank(sorted: &[f64], p: f64) -> Option<f64> {
    sorted.get(((sorted.len().max(1) - 1) as f64 * p).round() as usize).copied()
}

impl Quantiles {
    /// Of `values`.
    pub fn of(values: &[f64]) -> Self {
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        Self { median: nearest_rank(&v, 0.5), p99: nearest_rank(&v, 0.99) }
    }
}

/// Resident and peak resident memory of this process in MB (Linux `/proc/self/status`; NaN
/// elsewhere).
pub fn memory_mb() -> (f64, f64) {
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

/// Per-stage times of the end-to-end run, in milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StageQuantiles {
    /// Reading and decoding a frame.
    pub decode: Quantiles,
    /// Letterbox, YOLO-pose, decode and NMS.
    pub pose: Quantiles,
    /// Face boxes and emotion.
    pub face_emotion: Quantiles,
    /// Track assignment.
    pub tracking: Quantiles,
    /// Features, temporal model, engagement rule.
    pub intent: Quantiles,
    /// All of them.
    pub total: Quantiles,
}

/// What `beckon bench run` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunBench {
    /// The source.
    pub source: String,
    /// YOLO input size (the long side) in pixels.
    pub size: u32,
    /// The YOLO input the first frame got, `WxH` (see `--yolo-input`).
    pub yolo_input: Option<String>,
    /// Intra-op threads (per perception worker).
    pub threads: usize,
    /// Perception workers (frames perceived at once).
    pub workers: usize,
    /// Whether frames were dropped to keep the source's clock.
    pub realtime: bool,
    /// Frames processed.
    pub frames: usize,
    /// Frames dropped.
    pub dropped: usize,
    /// Wall time.
    pub seconds: f64,
    /// Frames processed per second.
    pub fps: f64,
    /// Detections per processed frame.
    pub people_per_frame: f64,
    /// `--pose-windows N` (null: every frame whole).
    pub pose_windows_every: Option<u32>,
    /// Share of processed frames whose pose ran on windows (the rest whole).
    pub windowed_share: f64,
    /// `--perceive-every K` (1: every frame perceived).
    pub perceive_every: u32,
    /// Share of processed frames not perceived (their people held from the last perceived).
    pub held_share: f64,
    /// Stage times, each over the frames that ran the stage (pose, face + emotion and
    /// tracking skip the held frames; the total is each frame's work).
    pub stages_ms: StageQuantiles,
    /// Latency from the start of a frame's read to its probability and events, in ms: with one
    /// perception worker the frame's stage total; with several (`--workers`), frames overlap,
    /// throughput rises and this holds what a frame waits as well.
    pub latency_ms: Quantiles,
    /// RSS after the first frame.
    pub rss_start_mb: f64,
    /// RSS at the end.
    pub rss_end_mb: f64,
    /// Peak RSS.
    pub peak_rss_mb: f64,
    /// `[seconds, RSS MB]`, one sample every 10 s.
    pub rss_mb_over_time: Vec<[f64; 2]>,
    /// Where it ran.
    pub machine: Machine,
}

/// Collects stage times and memory as the frame loop runs.
#[derive(Debug)]
pub struct BenchSink {
    started: Instant,
    times: [Vec<f64>; 7],
    persons: usize,
    windowed: usize,
    held: usize,
    frame_size: Option<(u32, u32)>,
    rss_start_mb: f64,
    rss_over_time: Vec<[f64; 2]>,
    next_sample_s: f64,
}

impl Default for BenchSink {
    fn default() -> Self {
        Self {
            started: Instant::now(),
            times: Default::default(),
            persons: 0,
            windowed: 0,
            held: 0,
            frame_size: None,
            rss_start_mb: f64::NAN,
            rss_over_time: Vec::new(),
            next_sample_s: 0.0,
        }
    }
}

impl BenchSink {
    /// The report, once the loop has run with perception `config` on `workers` workers.
    pub fn report(&self, summary: &RunSummary, config: &PerceptionConfig, workers: usize, realtime: bool) -> RunBench {
        let (size, threads) = (config.size.pixels(), config.threads);
        let yolo_input = self.frame_size.map(|(w, h)| beckon_perception::yolo_input(config, w, h).to_string());
        let (rss_end_mb, peak_rss_mb) = memory_mb();
        let [decode, pose, face_emotion, tracking, intent, total, latency] = self.times.each_ref().map(|v| Quantiles::of(v));
        RunBench {
            source: summary.source.clone(),
            size,
            yolo_input,
            threads,
            workers,
            realtime,
            frames: summary.frames_processed,
            dropped: summary.frames_dropped,
            seconds: summary.seconds,
            fps: summary.achieved_fps,
            people_per_frame: self.persons as f64 / summary.frames_processed.max(1) as f64,
            pose_windows_every: config.looking.whole_every(),
            windowed_share: self.windowed as f64 / summary.frames_processed.max(1) as f64,
            perceive_every: config.perceive_every,
            held_share: self.held as f64 / summary.frames_processed.max(1) as f64,
            stages_ms: StageQuantiles { decode, pose, face_emotion, tracking, intent, total },
            latency_ms: latency,
            rss_start_mb: self.rss_start_mb,
            rss_end_mb,
            peak_rss_mb,
            rss_mb_over_time: self.rss_over_time.clone(),
            machine: Machine::this(threads),
        }
    }
}

impl Sink for BenchSink {
    fn frame(&mut self, frame: &LoopFrame<'_>, step: &Step) -> Result<(), SinkError> {
        self.frame_size.get_or_insert(frame.image.dimensions());
        let t = step.times;
        let perceived = !step.held;
        for ((v, x), ran) in self
            .times
            .iter_mut()
            .zip([t.decode_ms, t.pose_ms, t.face_emotion_ms, t.tracking_ms, t.intent_ms, t.total_ms(), t.latency_ms])
            .zip([true, perceived, perceived, perceived, true, true, true])
        {
            if ran {
                v.push(x);
            }
        }
        self.persons += step.observations.len();
        self.windowed += usize::from(step.pose_windows > 0);
        self.held += usize::from(step.held);
        if self.times[0].len() == 1 {
            self.rss_start_mb = memory_mb().0;
        }
        let now = self.started.elapsed().as_secs_f64();
        if now >= self.next_sample_s {
            self.rss_over_time.push([now.round(), memory_mb().0]);
            self.next_sample_s += 10.0;
        }
        Ok(())
    }

    fn finish(&mut self, _: &[Event], _: &RunSummary) -> Result<(), SinkError> {
        Ok(())
    }
}

/// The synthetic bench clip: `people` (1-3) copies of `person` on a grey 640 x 480 canvas,
/// drifting a pixel per frame, 300 frames at 30 fps, encoded to `path`.
pub fn write_synthetic_clip(path: &std::path::Path, person: &RgbImage, people: u32) -> Result<(), SourceError> {
    let people = people.clamp(1, 3);
    // Each copy fills an equal share of the width, at most the full height.
    let side = (640 / people).min(480) - 10;
    let person = image::imageops::resize(person, side, side, image::imageops::FilterType::Triangle);
    let mut writer = VideoWriter::create(path, 640, 480, 30.0)?;
    for f in 0..300u32 {
        let mut canvas = RgbImage::from_pixel(640, 480, image::Rgb([120, 120, 120]));
        for k in 0..people {
            let x = k * (640 / people) + (f % 10);
            image::imageops::replace(&mut canvas, &person, i64::from(x), i64::from(480 - side));
        }
        writer.write(&canvas)?;
    }
    writer.finish()
}

/// What `beckon bench perceive` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PerceiveBench {
    /// Timed runs.
    pub runs: usize,
    /// YOLO input side.
    pub size: u32,
    /// The YOLO input, `WxH`.
    pub yolo_input: String,
    /// Stage times in milliseconds.
    pub stages_ms: PerceiveStages,
}

/// Perception stage times, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PerceiveStages {
    /// Letterbox alone.
    pub letterbox: Quantiles,
    /// Letterbox + YOLO-pose + decode.
    pub pose: Quantiles,
    /// Face box (+ BlazeFace) + emotion: the whole step less the pose step.
    pub face_emotion: Quantiles,
    /// The whole step.
    pub total: Quantiles,
}

/// Times perception on `image`: 5 warm-up runs, then `runs` timed ones.
pub fn bench_perceive(perceiver: &mut Perceiver, image: &RgbImage, runs: usize) -> Result<PerceiveBench, PerceptionError> {
    for _ in 0..5 {
        perceiver.perceive(image)?;
    }
    let runs = runs.max(1);
    let side = perceiver.config().size.pixels();
    let input = perceiver.yolo_input_for(image.width(), image.height());
    let (mut letterbox, mut pose, mut total) = (Vec::with_capacity(runs), Vec::with_capacity(runs), Vec::with_capacity(runs));
    for _ in 0..runs {
        let t = Instant::now();
        std::hint::black_box(beckon_perception::image_ops::letterbox_into(image, input));
        letterbox.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        std::hint::black_box(perceiver.detect(image)?);
        pose.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        std::hint::black_box(perceiver.perceive(image)?);
        total.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let face_emotion: Vec<f64> = total.iter().zip(&pose).map(|(t, p)| (t - p).max(0.0)).collect();
    Ok(PerceiveBench {
        runs,
        size: side,
        yolo_input: input.to_string(),
        stages_ms: PerceiveStages {
            letterbox: Quantiles::of(&letterbox),
            pose: Quantiles::of(&pose),
            face_emotion: Quantiles::of(&face_emotion),
            total: Quantiles::of(&total),
        },
    })
}

/// What `beckon bench stream` prints (microseconds per frame).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StreamBench {
    /// Backbone.
    pub arch: Arch,
    /// Timed frames.
    pub frames: usize,
    /// Worker threads.
    pub threads: usize,
    /// Median.
    pub median_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Mean.
    pub mean_us: f64,
    /// Where it ran.
    pub machine: Machine,
}

/// A paper-sized multimodal model with seeded random weights: the cost of a streaming step does
/// not depend on the weights' values.
pub fn untrained_checkpoint(arch: Arch) -> Result<LiveCheckpoint, String> {
    let cfg = TemporalConfig::paper(arch, FeatureSet::Multimodal);
    let model = LiveModel::seeded(&cfg, 1)?;
    let st = Standardiser { mean: vec![0.0; COORD_DIMS], sd: vec![1.0; COORD_DIMS], fitted_frames: 0, mask_below: None };
    Ok(LiveCheckpoint { header: CheckpointHeader::new(cfg, FeatureSet::Multimodal, st, 0.5, serde_json::Value::Null), model })
}

/// Times `frames` streaming steps of one track (after 100 warm-up frames) on random inputs.
pub fn bench_stream(checkpoint: &LiveCheckpoint, frames: usize, threads: usize) -> StreamBench {
    let mut rng = SplitMix64::new(7);
    let mut streamer = Streamer::new(checkpoint);
    let mut frame = || std::array::from_fn::<f32, FRAME_DIMS, _>(|_| rng.below(1000) as f32 / 1000.0);
    for _ in 0..100 {
        streamer.push(&frame());
    }
    let frames = frames.max(1);
    let mut us = Vec::with_capacity(frames);
    for _ in 0..frames {
        let f = frame();
        let t = Instant::now();
        std::hint::black_box(streamer.push(&f));
        us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let q = Quantiles::of(&us);
    StreamBench {
        arch: checkpoint.header.model.arch,
        frames,
        threads,
        median_us: q.median.unwrap_or(f64::NAN),
        p99_us: q.p99.unwrap_or(f64::NAN),
        mean_us: us.iter().sum::<f64>() / us.len() as f64,
        machine: Machine::this(threads),
    }
}

/// What `beckon bench windows` prints: pose on windows ([`beckon_perception::Looking::Windows`])
/// and frames held between perceived ones (`--perceive-every`) against the whole frame
/// perceived on the same frames.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WindowsBench {
    /// The source.
    pub source: String,
    /// Whole frames this many frames apart.
    pub whole_every: u32,
    /// Frames perceived this many frames apart.
    pub perceive_every: u32,
    /// Frames compared.
    pub frames: usize,
    /// Share of frames the windowed run perceived in windows.
    pub windowed_share: f64,
    /// Share of frames it did not perceive (held).
    pub held_share: f64,
    /// People the whole frame found with score > 0.5, over all frames.
    pub people: usize,
    /// Share of them the windowed run found too (a box with IoU >= 0.5).
    pub recall: f64,
    /// Windowed detections (score > 0.5) with no whole-frame match (IoU >= 0.5, any score), per frame.
    pub extra_per_frame: f64,
    /// Keypoint distance (px) between matched people, keypoints the whole frame sees (> 0.5).
    pub keypoint_px: Spread,
    /// The same as a share of the whole frame's box height.
    pub keypoint_of_box: Spread,
    /// Keypoint distance (px) on the held frames only: how far people moved since the last
    /// perceived frame.
    pub held_keypoint_px: Spread,
    /// |confidence difference| over all 17 keypoints of matched people.
    pub confidence_diff: Spread,
    /// Pose stage per frame, ms: whole frames and the windowed run.
    pub pose_ms_whole: Quantiles,
    /// The windowed run's pose stage, ms.
    pub pose_ms_windowed: Quantiles,
    /// Where it ran.
    pub machine: Machine,
}

/// Median, 95th percentile and mean of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// 50th percentile.
    pub median: Option<f64>,
    /// 95th percentile (nearest rank).
    pub p95: Option<f64>,
    /// Mean.
    pub mean: Option<f64>,
}

impl Spread {
    fn of(values: &[f64]) -> Self {
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let mean = (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        Self { median: nearest_rank(&v, 0.5), p95: nearest_rank(&v, 0.95), mean }
    }
}

/// Perceives each of `frames` whole with `whole` and through `windowed`, a perception-only
/// [`crate::Pipeline`] whose perceiver looks by its [`beckon_perception::Looking`] (windows around the people it tracked
/// [`beckon_perception::windows::LAG_FRAMES`] frames before), and compares them.
pub fn bench_windows(
    source_name: &str,
    whole: &mut Perceiver,
    windowed: &mut crate::Pipeline<'_>,
    frames: &mut dyn Iterator<Item = Result<RgbImage, SourceError>>,
) -> Result<WindowsBench, crate::RunError> {
    let (mut n, mut windowed_frames, mut held_frames, mut people, mut found, mut extra) = (0usize, 0usize, 0usize, 0usize, 0usize, 0usize);
    let (mut px, mut of_box, mut conf, mut t_whole, mut t_win) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut held_px = Vec::new();
    for (k, image) in frames.enumerate() {
        let image = image?;
        let fail = |source| crate::RunError::Perception { source_name: source_name.to_owned(), frame: k as u64, source };
        let t = Instant::now();
        let truth = whole.detect(&image).map_err(fail)?;
        t_whole.push(t.elapsed().as_secs_f64() * 1e3);
        let step = windowed.step(&image, k as u64, 0.0).map_err(fail)?;
        if !step.held {
            t_win.push(step.times.pose_ms);
        }
        let got = &step.observations;
        n += 1;
        windowed_frames += usize::from(step.pose_windows > 0);
        held_frames += usize::from(step.held);
        fn best<'p, T>(q: &[f32; 4], among: &'p [T], b: impl Fn(&T) -> [f32; 4]) -> Option<(f32, &'p T)> {
            among.iter().map(|p| (beckon_core::iou(q, &b(p)), p)).max_by(|a, b| a.0.total_cmp(&b.0)).filter(|(iou, _)| *iou >= 0.5)
        }
        for t in truth.iter().filter(|p| p.score > 0.5) {
            people += 1;
            let Some((_, g)) = best(&t.box_in_image, got, |o| o.box_in_image) else { continue };
            found += 1;
            let height = f64::from((t.box_in_image[3] - t.box_in_image[1]).max(1.0));
            for (a, b) in t.keypoints_in_image.iter().zip(&g.keypoints_in_image) {
                conf.push(f64::from((a[2] - b[2]).abs()));
                if a[2] > 0.5 {
                    let d = f64::from((a[0] - b[0]).hypot(a[1] - b[1]));
                    px.push(d);
                    of_box.push(d / height);
                    if step.held {
                        held_px.push(d);
                    }
                }
            }
        }
        extra += got.iter().filter(|g| g.score.unwrap_or(1.0) > 0.5 && best(&g.box_in_image, &truth, |p| p.box_in_image).is_none()).count();
    }
    Ok(WindowsBench {
        source: source_name.to_owned(),
        whole_every: windowed.looking().whole_every().unwrap_or(1),
        perceive_every: windowed.perceive_every(),
        frames: n,
        windowed_share: windowed_frames as f64 / n.max(1) as f64,
        held_share: held_frames as f64 / n.max(1) as f64,
        people,
        recall: found as f64 / people.max(1) as f64,
        extra_per_frame: extra as f64 / n.max(1) as f64,
        keypoint_px: Spread::of(&px),
        keypoint_of_box: Spread::of(&of_box),
        held_keypoint_px: Spread::of(&held_px),
        confidence_diff: Spread::of(&conf),
        pose_ms_whole: Quantiles::of(&t_whole),
        pose_ms_windowed: Quantiles::of(&t_win),
        machine: Machine::this(whole.config().threads),
    })
}
