//! `beckon eval trials`: the paper's deployment protocol (Table III). Each trial is a video
//! labelled `interaction` or `no_interaction`; the live pipeline runs on it, and the trial
//! counts as detected when an `engage` event fires.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use beckon_evaluation::metrics::Confusion;
use beckon_runtime::{EngagementConfig, Pipeline};
use beckon_sources::Source;
use clap::Args;
use serde::Serialize;

use super::perceive::PerceptionArgs;

#[derive(Debug, Args)]
pub struct TrialsArgs {
    /// CSV with one trial per row: `video,label`, label `interaction` or `no_interaction`
    /// (an optional header row `video,label`; `#` starts a comment; relative paths are from the
    /// CSV's folder).
    #[arg(long)]
    pub trials: PathBuf,
    /// Intent checkpoint.
    #[arg(long, default_value = "models/default.bkn")]
    pub model: PathBuf,
    /// Decision threshold [default: the checkpoint's].
    #[arg(long)]
    pub tau: Option<f32>,
    /// Stop each trial after this many frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// Folder for trials.json, trials.md and confusion.png.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub perception: PerceptionArgs,
}

/// One trial's outcome.
#[derive(Debug, Serialize)]
struct Trial {
    video: String,
    label: &'static str,
    detected: bool,
    /// Seconds from the first frame to the first `engage`.
    time_to_engage_s: Option<f64>,
    first_engage_frame: Option<u64>,
    engagements: usize,
    frames: usize,
}

fn read_trials(path: &Path) -> Result<Vec<(PathBuf, bool)>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut cols = line.rsplitn(2, ',');
        let (label, video) = (cols.next().unwrap_or("").trim(), cols.next().map(str::trim));
        let interaction = match label {
            "interaction" => true,
            "no_interaction" => false,
            l if out.is_empty() && l.eq_ignore_ascii_case("label") => continue, // a header row
            other => anyhow::bail!("{}: line {}: label `{other}` is not `interaction` or `no_interaction`", path.display(), i + 1),
        };
        let video = video.filter(|v| !v.is_empty()).with_context(|| format!("{}: line {}: no video path", path.display(), i + 1))?;
        let video = Path::new(video.trim_matches('"'));
        out.push((if video.is_absolute() { video.to_owned() } else { base.join(video) }, interaction));
    }
    anyhow::ensure!(!out.is_empty(), "{}: no trials", path.display());
    Ok(out)
}

pub fn run(args: TrialsArgs) -> Result<()> {
    let trials = read_trials(&args.trials)?;
    let ckpt = beckon_models::checkpoint::load(&args.model)?;
    let tau = args.tau.unwrap_or(ckpt.header.threshold);
    std::fs::create_dir_all(&args.out).with_context(|| args.out.display().to_string())?;
    let started = Instant::now();
    let mut results = Vec::new();
    for (k, (video, interaction)) in trials.iter().enumerate() {
        // A fresh pipeline per trial: no track or state carries over between videos.
        let mut pipeline = Pipeline::new(&ckpt, args.perception.perceiver()?, EngagementConfig::paper(tau));
        let mut source = Source::open(video)?;
        let (mut frames, mut engagements, mut first) = (0usize, 0usize, None);
        let mut start_time = None;
        while args.max_frames.is_none_or(|m| frames < m) {
            let Some(f) = source.next_frame()? else { break };
            let t0 = *start_time.get_or_insert(f.time_s);
            let step = pipeline.step(&f.image, f.index as u64, f.time_s).with_context(|| format!("{}: frame {}", video.display(), f.index))?;
            for e in step.events.iter().filter(|e| e.event == "engage") {
                engagements += 1;
                first.get_or_insert((e.time_s - t0, e.frame));
            }
            frames += 1;
        }
        eprintln!("trial {}/{}: {} ({}): {}", k + 1, trials.len(), video.display(), if *interaction { "interaction" } else { "no_interaction" }, if first.is_some() { "engaged" } else { "no engagement" });
        results.push(Trial {
            video: video.display().to_string(),
            label: if *interaction { "interaction" } else { "no_interaction" },
            detected: first.is_some(),
            time_to_engage_s: first.map(|f| f.0),
            first_engage_frame: first.map(|f| f.1),
            engagements,
            frames,
        });
    }
    let c = Confusion::of(results.iter().map(|t| t.detected), trials.iter().map(|t| t.1));
    let report = serde_json::json!({
        "trials_file": args.trials.display().to_string(),
        "model": args.model.display().to_string(),
        "tau": tau,
        "size": args.perception.size.yolo().pixels(),
        "confusion": {"tp": c.tp, "fp": c.fp, "tn": c.tn, "fn": c.fn_},
        "accuracy": c.accuracy(),
        "precision": c.precision(),
        "recall": c.recall(),
        "f1": c.f1(),
        "trials": results,
        "seconds": started.elapsed().as_secs_f64(),
        "machine": beckon_evaluation::report::machine(args.perception.threads),
    });
    let json = serde_json::to_string_pretty(&report)?;
    beckon_dataset::io::write_atomic(&args.out.join("trials.json"), |w| writeln!(w, "{json}"))?;
    let mut md = format!(
        "# Trials\n\n{} trials from `{}`, model `{}`, tau {tau}, YOLO input {}.\n\n| | predicted engage | predicted none |\n|---|---|---|\n| interaction | TP {} | FN {} |\n| no interaction | FP {} | TN {} |\n\naccuracy {:.3}, precision {:.3}, recall {:.3}, F1 {:.3}\n\n| video | label | engaged | time to first engage (s) |\n|---|---|---|---|\n",
        results.len(), args.trials.display(), args.model.display(), args.perception.size.yolo().pixels(), c.tp, c.fn_, c.fp, c.tn, c.accuracy(), c.precision(), c.recall(), c.f1()
    );
    for t in &results {
        md.push_str(&format!("| {} | {} | {} | {} |\n", t.video, t.label, t.detected, t.time_to_engage_s.map_or("—".into(), |s| format!("{s:.2}"))));
    }
    beckon_dataset::io::write_atomic(&args.out.join("trials.md"), |w| write!(w, "{md}"))?;
    beckon_evaluation::plots::confusion(&args.out.join("confusion.png"), "Trials: engage event vs label", &c)?;
    println!("{} trials: accuracy {:.3}, precision {:.3}, recall {:.3}, F1 {:.3} -> {}", results.len(), c.accuracy(), c.precision(), c.recall(), c.f1(), args.out.display());
    Ok(())
}
