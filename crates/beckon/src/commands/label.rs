//! `beckon label`: the labelling page for a Beckon dataset.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::{Context, Result};
use beckon_dataset::{native, DatasetFormat, DatasetSource};
use beckon_serve::label::{LabelConfig, LabelServer, SessionProbabilities};
use beckon_serve::Limits;
use clap::Args;

use super::data::SuggestArgs;
use super::run::{announce, ServeAccessArgs};

#[derive(Debug, Args)]
pub struct LabelArgs {
    /// A Beckon dataset (`beckon extract`, `run --record`; `data convert` turns the release into
    /// one): its session files are where the page saves labels, the replaced ones kept in
    /// DIR/label-backups/.
    #[arg(long)]
    pub data: PathBuf,
    /// Where to serve the page, `IP:PORT` or `NAME:PORT` (port 0: any free port). The URL to
    /// open, with a random token, is printed on standard error; the same doors as the live view.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8090")]
    pub serve: String,
    #[command(flatten)]
    pub access: ServeAccessArgs,
    /// Show labels suggested from what people did (the rule of `data suggest`, its parameters
    /// below), apart from the labels; the A key accepts a track's suggestion.
    #[arg(long)]
    pub suggest: bool,
    #[command(flatten)]
    pub rule: SuggestArgs,
    /// Show this checkpoint's probability per track and frame (the live runtime's, as `replay`
    /// gives it) under each track's labels.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Frames per second of sessions without a rate of their own.
    #[arg(long, default_value_t = beckon_core::time::RELEASE_RATE_HZ, value_parser = super::values::frame_rate)]
    pub fps: f64,
    /// Blur every face in the frames the page shows, before they are encoded.
    #[arg(long)]
    pub blur_faces: bool,
}

pub fn label(args: LabelArgs) -> Result<()> {
    let data = DatasetSource::open(&args.data)?;
    if data.format() != DatasetFormat::Beckon {
        anyhow::bail!(
            "{}: the page saves labels into a Beckon dataset; this is the release's format (`beckon data convert {} --out DIR` makes one)",
            args.data.display(),
            args.data.display()
        );
    }
    let probabilities = match &args.model {
        // The page names the checkpoint by its file name: a path can say more than needed.
        Some(path) => Some((
            path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned()),
            probabilities(&args, path)?,
        )),
        None => None,
    };
    // Held while the page serves: a second labelling page, or a recording, on this dataset is
    // refused (two pages saving one session would each report saved).
    let _claim = native::claim(&args.data, native::DatasetUse::Labelling)?;
    let (addr, host_name, access) = args.access.access(&args.serve)?;
    let stop = crate::signals::stop_on_signals()?;
    let server = LabelServer::start(LabelConfig {
        addr,
        access,
        limits: Limits::default(),
        dataset: args.data.clone(),
        suggest: args.suggest.then(|| args.rule.config()),
        fps: args.fps,
        blur_faces: args.blur_faces,
        probabilities,
    })?;
    announce("labelling page", server.local_addr(), host_name.as_deref(), |h| server.url(h), server.urls_beyond());
    eprintln!("beckon: labelling {} ({} sessions); Ctrl-C to stop", args.data.display(), data.len());
    while stop.load(Ordering::SeqCst) == 0 {
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(server);
    Ok(())
}

/// Per session, frame and track: the checkpoint's live probability.
fn probabilities(args: &LabelArgs, path: &std::path::Path) -> Result<SessionProbabilities> {
    let ckpt = beckon_intent::load(path).with_context(|| format!("--model {}", path.display()))?;
    let rule = super::engagement_rule(&ckpt, None, None)?;
    let manifest = native::read_manifest(&args.data)?;
    let mut out = BTreeMap::new();
    for entry in &manifest.sessions {
        let session = native::read_session(&args.data, entry)?;
        let fps = session.meta.fps.unwrap_or(args.fps);
        let mut frames = Vec::with_capacity(session.frames.len());
        beckon_runtime::stream_session(&ckpt, rule, &session, fps, |_, _, states| {
            frames.push(states.iter().filter_map(|s| s.probability.map(|p| (s.track, p))).collect());
        });
        out.insert(entry.meta.id.clone(), frames);
    }
    Ok(out)
}
