//! `beckon data`: stats, export and convert.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use beckon_dataset::suggest::{agreement, suggest_labels, SuggestConfig};
use beckon_dataset::{native, DatasetSource, DatasetStats, Session};
use beckon_features::{track_sequences, window_counts};
use clap::{Args, Subcommand};
use serde::Serialize;

use crate::progress;

#[derive(Debug, Subcommand)]
pub enum DataCommand {
    /// Count sessions, frames, detections, labels, faces, tracks and windows.
    ///
    /// DIR is a folder of MINT-RVAE release `.npz` files or a Beckon dataset.
    Stats {
        /// Dataset folder.
        dir: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Write one CSV row per person-frame, for pandas or R.
    ///
    /// Columns: session, scene, track (empty for a duplicate detection), frame, label (1 intent,
    /// 0 not, empty if unlabelled), the box, 17 keypoints x 3 (x, y, confidence) and the 7
    /// emotion probabilities (empty when no face was found).
    Export {
        /// Dataset folder.
        dir: PathBuf,
        /// CSV file to write (atomically: a failed run leaves no partial file).
        #[arg(long)]
        out: PathBuf,
        /// Write keypoints normalised in their box (the paper's eq. 1) instead of image pixels.
        #[arg(long)]
        normalised: bool,
    },
    /// Convert a dataset (e.g. the release) into Beckon's own format, with its tracks; or a
    /// part of it (`--scenes`, `--sessions`), e.g. a robot's sessions split into some to adapt
    /// on and some to test on.
    Convert {
        /// Dataset folder to read.
        dir: PathBuf,
        /// Folder to write the Beckon dataset into.
        #[arg(long)]
        out: PathBuf,
        /// Only the sessions of these scenes, comma-separated.
        #[arg(long, value_delimiter = ',')]
        scenes: Vec<String>,
        /// Only these sessions (ids, comma-separated); with --scenes, those of them in the scenes.
        #[arg(long, value_delimiter = ',')]
        sessions: Vec<String>,
        /// All but these sessions (ids, comma-separated).
        #[arg(long, value_delimiter = ',', conflicts_with = "sessions")]
        except_sessions: Vec<String>,
    },
    /// Suggest labels from what people did: a track that came up to the camera and stayed (its
    /// box at least --min-height-share of the image's height, moving sideways at most
    /// --max-lateral-speed, for --min-time-s in a row) is an interaction from the start of its
    /// last approach; every other track is "no intent". With --out, writes the dataset with those
    /// labels (a start for labelling, to be checked); when DIR has labels, prints how the
    /// suggestion agrees with them, overall and per scene.
    Suggest {
        /// Dataset folder to read.
        dir: PathBuf,
        /// Folder to write the dataset with suggested labels into.
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        rule: SuggestArgs,
        /// Frames per second of recordings without frame times (the release: an assumption).
        #[arg(long, default_value_t = 10.0, value_parser = super::values::frame_rate)]
        fps: f64,
    },
}

/// The outcome rule's parameters (`data suggest`, `label --suggest`).
#[derive(Debug, Clone, Args)]
pub struct SuggestArgs {
    /// Box height over image height at which a person has reached the robot.
    #[arg(long, default_value_t = SuggestConfig::default().min_height_share, value_parser = super::values::probability)]
    min_height_share: f32,
    /// Seconds the person must stay there (and not pass by) in a row.
    #[arg(long, default_value_t = SuggestConfig::default().min_time_s, value_parser = super::values::positive)]
    min_time_s: f64,
    /// Sideways speed, in box heights per second, above which a person is passing by.
    #[arg(long, default_value_t = SuggestConfig::default().max_lateral_speed, value_parser = super::values::positive_f32)]
    max_lateral_speed: f32,
}

impl SuggestArgs {
    pub fn config(&self) -> SuggestConfig {
        SuggestConfig { min_height_share: self.min_height_share, min_time_s: self.min_time_s, max_lateral_speed: self.max_lateral_speed }
    }
}

pub fn run(cmd: DataCommand) -> Result<()> {
    match cmd {
        DataCommand::Stats { dir, json } => stats(&dir, json),
        DataCommand::Export { dir, out, normalised } => export(&dir, &out, normalised),
        DataCommand::Convert { dir, out, scenes, sessions, except_sessions } => convert(&dir, &out, &scenes, &sessions, &except_sessions),
        DataCommand::Suggest { dir, out, rule, fps } => suggest(&dir, out.as_deref(), &rule.config(), fps),
    }
}

/// Opens and loads every session of `dir`, with a progress bar.
pub fn load(dir: &Path) -> Result<(DatasetSource, Vec<Session>)> {
    let source = DatasetSource::open(dir)?;
    let pb = progress::bar(source.len(), "sessions");
    let sessions = source.load_all(|i| pb.set_position(i as u64));
    pb.finish_and_clear();
    Ok((source, sessions?))
}

/// Several datasets loaded as one (see [`beckon_dataset::combine::combine`]): their sessions,
/// each dataset's name and format, in the order given.
#[derive(Debug)]
pub struct Loaded {
    /// Every session (ids and scenes prefixed by the dataset's name when there are several).
    pub sessions: Vec<Session>,
    /// Each dataset's folder, name and format.
    pub datasets: Vec<(PathBuf, String, &'static str)>,
}

impl Loaded {
    /// The folders, as reports name the data (`A + B`).
    pub fn dirs(&self) -> String {
        self.datasets.iter().map(|(d, _, _)| d.display().to_string()).collect::<Vec<_>>().join(" + ")
    }

    /// The format name, or `mixed`.
    pub fn format(&self) -> &'static str {
        match self.datasets.as_slice() {
            [(_, _, f), rest @ ..] if rest.iter().all(|(_, _, g)| g == f) => f,
            _ => "mixed",
        }
    }

    /// The session ids of dataset `i`.
    pub fn session_ids(&self, i: usize) -> Vec<String> {
        let name = &self.datasets[i].1;
        beckon_dataset::combine::of_dataset(&self.sessions, name, self.datasets.len()).iter().map(|s| s.meta.id.clone()).collect()
    }
}

/// Loads every dataset of `dirs` (at least one) and combines them.
pub fn load_many(dirs: &[PathBuf]) -> Result<Loaded> {
    let mut parts = Vec::with_capacity(dirs.len());
    let mut formats = Vec::with_capacity(dirs.len());
    for dir in dirs {
        let (source, sessions) = load(dir)?;
        formats.push(source.format().name());
        parts.push((beckon_dataset::combine::dataset_name(dir), sessions));
    }
    let (sessions, names) = beckon_dataset::combine::combine(parts);
    let datasets = dirs.iter().cloned().zip(names).zip(formats).map(|((d, n), f)| (d, n, f)).collect();
    Ok(Loaded { sessions, datasets })
}

#[derive(Debug, Serialize)]
struct StatsReport {
    format: &'static str,
    #[serde(flatten)]
    counts: DatasetStats,
    /// 15-frame windows at stride 1 over tracks, and how many the paper's rule calls positive.
    windows: usize,
    positive_windows: usize,
    scene_note: Option<&'static str>,
}

fn stats(dir: &Path, json: bool) -> Result<()> {
    let (source, sessions) = load(dir)?;
    let counts = DatasetStats::of(&sessions);
    // Unlabelled data (e.g. fresh from `extract`) has no labelled windows to count.
    let (n_windows, positive) = track_sequences(&sessions).map_or((0, 0), |seqs| window_counts(&seqs));
    let report = StatsReport {
        format: source.format().name(),
        counts,
        windows: n_windows,
        positive_windows: positive,
        scene_note: matches!(source.format(), beckon_dataset::DatasetFormat::Release)
            .then_some("release scenes are inferred from recording dates: env1 = 2025-05-07, 07-23, 07-29; env2 = 2025-07-30"),
    };
    let mut out = std::io::stdout().lock();
    if json {
        serde_json::to_writer(&mut out, &report)?;
        writeln!(out)?;
        return Ok(());
    }
    let c = &report.counts;
    let pct = |a: usize, b: usize| if b == 0 { 0.0 } else { 100.0 * a as f64 / b as f64 };
    writeln!(out, "dataset      {} ({})", dir.display(), report.format)?;
    writeln!(out, "sessions     {} ({} with intent)", c.sessions, c.sessions_with_intent)?;
    writeln!(out, "frames       {}", c.frames)?;
    let by: Vec<String> = c.frames_by_persons.iter().map(|(k, v)| format!("{k} persons: {v}")).collect();
    writeln!(out, "             {}", by.join(", "))?;
    writeln!(out, "detections   {} ({} intent, {:.1} %)", c.detections, c.intent_detections, pct(c.intent_detections, c.detections))?;
    writeln!(out, "no face      {} ({:.1} %)", c.no_face, pct(c.no_face, c.detections))?;
    writeln!(
        out,
        "tracks       {} ({} of >= 15 frames holding {} detections, {} intent)",
        c.tracks, c.tracks_min_15, c.detections_in_tracks_min_15, c.intent_detections_in_tracks_min_15
    )?;
    writeln!(out, "untracked    {} (duplicates of a tracked detection, or low-score detections)", c.duplicates)?;
    writeln!(
        out,
        "windows      {} at stride 1 ({} positive, {:.1} %)",
        report.windows,
        report.positive_windows,
        pct(report.positive_windows, report.windows)
    )?;
    for (scene, s) in &c.by_scene {
        writeln!(
            out,
            "scene {scene:<6} {} sessions, {} frames, {} detections ({} intent)",
            s.sessions, s.frames, s.detections, s.intent_detections
        )?;
    }
    if let Some(note) = report.scene_note {
        writeln!(out, "note         {note}")?;
    }
    Ok(())
}

/// Refuses an output that is one of the dataset's own files (or its folder).
fn not_an_input(source: &beckon_dataset::DatasetSource, out: &Path) -> Result<()> {
    let files = source.files();
    let mut inputs: Vec<(&str, &Path)> = files.iter().map(|f| ("--data", f.as_path())).collect();
    inputs.push(("--data", source.root()));
    beckon_core::atomic::check_outputs(&[("--out", out)], &inputs).map_err(anyhow::Error::msg)
}

fn export(dir: &Path, out: &Path, normalised: bool) -> Result<()> {
    let (source, sessions) = load(dir)?;
    not_an_input(&source, out)?;
    let mut rows = 0usize;
    beckon_dataset::io::write_atomic(out, |w| {
        rows = beckon_features::export::write_csv(w, &sessions, normalised).map_err(std::io::Error::other)?;
        Ok(())
    })?;
    eprintln!("wrote {rows} rows to {}", out.display());
    Ok(())
}

fn convert(dir: &Path, out: &Path, scenes: &[String], ids: &[String], except: &[String]) -> Result<()> {
    let (source, mut sessions) = load(dir)?;
    not_an_input(&source, out)?;
    if let Some(missing) = ids.iter().chain(except).find(|id| !sessions.iter().any(|s| &s.meta.id == *id)) {
        anyhow::bail!("{}: no session {}", dir.display(), beckon_core::escaped_id(missing));
    }
    sessions.retain(|s| {
        (scenes.is_empty() || s.meta.scene.as_ref().is_some_and(|sc| scenes.contains(sc)))
            && (ids.is_empty() || ids.contains(&s.meta.id))
            && !except.contains(&s.meta.id)
    });
    if sessions.is_empty() {
        anyhow::bail!("{}: no session in scenes {scenes:?}", dir.display());
    }
    native::write_dataset(out, &sessions).with_context(|| format!("writing Beckon dataset to {}", out.display()))?;
    eprintln!("wrote {} sessions to {}", sessions.len(), out.display());
    Ok(())
}

fn suggest(dir: &Path, out: Option<&Path>, cfg: &SuggestConfig, fps: f64) -> Result<()> {
    let (source, sessions) = load(dir)?;
    let rate = |s: &Session| s.frame_rate().unwrap_or(fps);
    let mut scenes: Vec<Option<String>> = sessions.iter().map(|s| s.meta.scene.clone()).collect();
    scenes.sort();
    scenes.dedup();
    let mut groups: Vec<(String, Vec<Session>)> = vec![("all".into(), sessions.clone())];
    if scenes.len() > 1 {
        for sc in scenes {
            let of: Vec<Session> = sessions.iter().filter(|s| s.meta.scene == sc).cloned().collect();
            groups.push((sc.map_or_else(|| "no scene".into(), |s| format!("scene {s}")), of));
        }
    }
    for (name, group) in &groups {
        let a = agreement(group, rate, cfg);
        if a.sessions == 0 {
            continue;
        }
        let median_fps = beckon_core::median_of(group.iter().map(rate).collect()).unwrap_or(fps);
        let onset = a.onset_error_median_p90().map_or_else(
            || "no session with intent both ways".to_owned(),
            |(m, p)| format!("median {m} frames ({:.2} s), p90 {p} frames ({:.2} s)", m as f64 / median_fps, p as f64 / median_fps),
        );
        println!(
            "{name}: sessions agreeing {} of {} ({:.3}); tracks {} of {}; onset error |suggested - labelled|: {onset}",
            a.sessions_agreeing,
            a.sessions,
            a.sessions_agreeing as f64 / a.sessions as f64,
            a.tracks_agreeing,
            a.tracks
        );
    }
    if let Some(out) = out {
        not_an_input(&source, out)?;
        let suggested: Vec<Session> = sessions.iter().map(|s| suggest_labels(s, rate(s), cfg)).collect();
        native::write_dataset(out, &suggested).with_context(|| format!("writing Beckon dataset to {}", out.display()))?;
        eprintln!("wrote {} sessions with suggested labels to {}", suggested.len(), out.display());
    }
    Ok(())
}
