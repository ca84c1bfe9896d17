//! `beckon train`: fit one model on one or several datasets, or fine-tune a checkpoint, and save
//! a checkpoint.

use std::path::PathBuf;

use anyhow::{Context, Result};
use beckon_evaluation::protocol::{fit_from, repeats_for_shares, Init, TrainingFacts};
use beckon_evaluation::ExperimentConfig;
use beckon_features::{track_sequences, windows, TrackSequence};
use beckon_models::checkpoint;
use clap::{Args, ValueEnum};

use super::data::{load_many, Loaded};
use super::model_args::ModelArgs;
use crate::progress;
use beckon_evaluation::recipe::{Recipe, TARGET_SHARE};

/// Which training sessions the standardiser is fitted on when several datasets are given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum StandardiseOn {
    /// Every training session of every dataset.
    All,
    /// The first --data only (the source, e.g. the release).
    First,
    /// The later --data only (the robot's own sessions).
    Rest,
}

/// How several datasets train together (shared by `train` and the protocols).
#[derive(Debug, Clone, Args)]
pub struct DataArgs {
    /// Labelled dataset folder (the release or a Beckon dataset); repeat it to train on several
    /// at once: session ids then become `NAME/ID` and scenes `NAME/SCENE` (NAME: the folder's
    /// name), so none collide. The first is the source.
    #[arg(long, required = true)]
    pub data: Vec<PathBuf>,
    /// With several --data: each dataset's share of the training windows, in --data order
    /// (e.g. `0.7,0.3` lets 4 robot sessions weigh 30 % beside 77 of the release); a dataset's
    /// windows are repeated to reach it [default: the first 50 %, the others together 50 %, in
    /// proportion to their windows — chosen on the adaptation protocol, docs/history.md].
    #[arg(long, value_delimiter = ',', value_parser = super::values::share, conflicts_with = "natural_shares")]
    pub data_share: Vec<f64>,
    /// With several --data: each dataset's windows as many as they are (no repeats).
    #[arg(long)]
    pub natural_shares: bool,
    /// With several --data: which training sessions the standardiser is fitted on.
    #[arg(long, value_enum, default_value = "all")]
    pub standardise_on: StandardiseOn,
}

impl DataArgs {
    /// Loads the datasets.
    pub fn load(&self) -> Result<Loaded> {
        if !self.data_share.is_empty() && self.data_share.len() != self.data.len() {
            anyhow::bail!("--data-share gives {} shares for {} --data", self.data_share.len(), self.data.len());
        }
        if self.data_share.iter().all(|s| *s == 0.0) && !self.data_share.is_empty() {
            anyhow::bail!("--data-share: at least one share must be above 0");
        }
        load_many(&self.data)
    }

    /// Sets `cfg`'s window repeats and standardiser sessions for `loaded` (a no-op for one
    /// dataset), from the training sequences `seqs`.
    pub fn apply(&self, loaded: &Loaded, seqs: &[TrackSequence], stride: usize, cfg: &mut ExperimentConfig) {
        let n = loaded.datasets.len();
        if n < 2 {
            return;
        }
        let ids: Vec<Vec<String>> = (0..n).map(|i| loaded.session_ids(i)).collect();
        let window_count = |sessions: &[String]| {
            let mine: Vec<TrackSequence> = seqs.iter().filter(|s| sessions.contains(&s.session)).cloned().collect();
            windows(&mine, stride).len()
        };
        let groups: Vec<(Vec<String>, f64)> = if self.natural_shares {
            Vec::new()
        } else if self.data_share.is_empty() {
            // The source at one share, the robot's datasets together at the other.
            let target = TARGET_SHARE;
            vec![(ids[0].clone(), 1.0 - target), (ids[1..].concat(), target)]
        } else {
            ids.iter().cloned().zip(self.data_share.iter().copied()).collect()
        };
        if !groups.is_empty() {
            let groups: Vec<(Vec<String>, usize, f64)> =
                groups.into_iter().map(|(s, share)| (s.clone(), window_count(&s), share)).collect();
            cfg.repeat_sessions = repeats_for_shares(&groups);
        }
        cfg.standardise_sessions = match self.standardise_on {
            StandardiseOn::All => None,
            StandardiseOn::First => Some(ids[0].clone()),
            StandardiseOn::Rest => Some(ids[1..].concat()),
        };
    }
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub data: DataArgs,
    /// Checkpoint file to write (atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Fine-tune: start from this checkpoint's weights (same backbone, size and features; give
    /// them as it was trained), with fewer epochs and a lower learning rate by default. Its
    /// standardiser, threshold, temperature and engagement rule are kept unless
    /// --refit-standardiser, --tune-threshold, --calibrate or --tune-rule (with
    /// --validation-share) fit them on the new data.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// With --init: fit a new standardiser on the new training sessions.
    #[arg(long, requires = "init")]
    pub refit_standardiser: bool,
    /// With --init: choose the engagement rule again for the fine-tuned model, on the sessions
    /// the checkpoint's own validation held out, read from this dataset (the one it was trained
    /// on): sessions neither training saw. Fine-tuning moves the probabilities under the old
    /// rule (measured in docs/history.md: trials 0.77 kept, 0.88 re-chosen, at four sessions).
    #[arg(long, requires = "init", value_name = "DIR")]
    pub rule_from: Option<PathBuf>,
    /// The training data's frames per second, declared in the checkpoint (with `--stepping
    /// clock`, the model's steps per second, at which the runtime steps it whatever the camera)
    /// [default: the data's frame times; recordings without (the release): 28, its walking
    /// cadence's estimate (25-30); with --init: the checkpoint's].
    #[arg(long, value_parser = super::values::frame_rate)]
    pub rate_hz: Option<f64>,
    #[command(flatten)]
    pub model: ModelArgs,
}

pub fn run(args: TrainArgs) -> Result<()> {
    beckon_models::set_threads(args.model.threads);
    let init_ckpt = args.init.as_deref().map(checkpoint::load).transpose()?;
    // Fine-tuning continues the checkpoint's model: its backbone, features and sizes unless given.
    // Training makes what the default recipe makes unless told; fine-tuning starts from the
    // checkpoint, with no recipe unless one is named.
    Recipe::refuse_rebalancing(args.model.recipe(), "train")?;
    let mut model_args = args.model.with_recipe(if init_ckpt.is_some() { None } else { Some(Recipe::Default) });
    if let Some(c) = &init_ckpt {
        let h = &c.header;
        model_args.arch = model_args.arch.or(Some(h.model.arch));
        model_args.features = model_args.features.or(Some(h.features));
        model_args.hidden = model_args.hidden.or(Some(h.model.d_hidden));
        model_args.ff = model_args.ff.or(Some(h.model.d_ff));
    }
    let mut cfg = model_args.experiment_for(model_args.arch(), model_args.features(), init_ckpt.is_some())?;
    let loaded = args.data.load()?;
    let (data_rate_hz, data_rate_from) = data_rate(&loaded.sessions);
    let rate_hz = args.rate_hz.or(init_ckpt.as_ref().map(|c| c.header.rate_hz())).unwrap_or(data_rate_hz);
    // The clock's rate is the data's unless given.
    let rate_hz = cfg.rate_hz.filter(|_| cfg.feed().stepping == beckon_models::Stepping::Clock).unwrap_or(rate_hz);
    cfg.rate_hz = Some(rate_hz);
    if let (Some(c), None, false) = (&init_ckpt, model_args.stepping, model_args.recipe.is_some()) {
        // Fine-tuning keeps how the checkpoint is stepped and the rates it was trained for.
        cfg.stepping = Some(c.header.stepping());
        if cfg.camera_rates.is_empty() && !model_args.no_camera_rates {
            cfg.camera_rates = c.header.camera_rates.iter().map(|&r| r.round() as u16).collect();
        }
    }
    let data = loaded.dirs();
    let seqs = track_sequences(&loaded.sessions).with_context(|| format!("{data}: training needs labelled data"))?;
    args.data.apply(&loaded, &seqs, cfg.train_stride, &mut cfg);
    let init = match (&init_ckpt, &args.init) {
        (Some(c), Some(path)) => Some(Init::of(c, &cfg, args.refit_standardiser).with_context(|| path.display().to_string())?),
        _ => None,
    };
    let pb = progress::bar(cfg.train.epochs, "epochs");
    let fitted = fit_from(&seqs, &cfg, init.as_ref(), &mut |e| {
        pb.set_position(e.epoch as u64);
        pb.set_message(format!("loss {:.4}", e.train_loss));
    })?;
    pb.finish_and_clear();
    let mut fitted = fitted;
    if let (Some(dir), Some(c)) = (&args.rule_from, &init_ckpt) {
        let ids = c.header.validation_sessions();
        anyhow::ensure!(
            !ids.is_empty(),
            "--rule-from: {} lists no validation sessions to choose a rule on",
            args.init.as_deref().unwrap_or(dir).display()
        );
        let (_, sessions) = super::data::load(dir)?;
        let valid: Vec<_> = track_sequences(&sessions)
            .with_context(|| format!("{}: --rule-from needs labelled data", dir.display()))?
            .into_iter()
            .filter(|s| ids.contains(&s.session))
            .collect();
        anyhow::ensure!(
            !valid.is_empty(),
            "--rule-from {}: none of the checkpoint's {} validation sessions is there",
            dir.display(),
            ids.len()
        );
        let curve = beckon_evaluation::offline_trials::rule_on(&fitted, &valid, cfg.features, cfg.tune_gate, cfg.rule_ranking);
        fitted.tuned_rule = Some(curve.chosen.rule);
        fitted.rule_curve = Some(curve);
    }
    let rule = fitted.rule();
    let facts = TrainingFacts::of(&data, &seqs, &fitted, &cfg);
    let mut training = serde_json::to_value(&facts)?;
    if let Some(obj) = training.as_object_mut() {
        // The rate the data's frames were recorded at, and its evidence: with a clock the
        // checkpoint's own rate is the clock's, so the card would not say it otherwise.
        obj.insert("data_rate_hz".into(), serde_json::json!(data_rate_hz));
        obj.insert("data_rate_from".into(), serde_json::json!(data_rate_from));
        obj.insert("recipe".into(), serde_json::json!(model_args.recipe.map(Recipe::name)));
        if cfg.tune_rule || args.rule_from.is_some() {
            obj.insert("rule_ranking".into(), serde_json::to_value(cfg.rule_ranking)?);
        }
        if let Some(lead) = cfg.label_lead_s {
            obj.insert("label_lead_s".into(), serde_json::json!(lead));
        }
        if cfg.mirror_share > 0.0 {
            obj.insert("mirror_share".into(), serde_json::json!(cfg.mirror_share));
        }
    }
    if let (Some(dir), Some(obj)) = (&args.rule_from, training.as_object_mut()) {
        obj.insert("rule_from".into(), serde_json::json!(dir.display().to_string()));
    }
    if let (Some(path), Some(obj)) = (&args.init, training.as_object_mut()) {
        obj.insert("init".into(), serde_json::json!(path.display().to_string()));
        obj.insert("refit_standardiser".into(), serde_json::json!(args.refit_standardiser));
    }
    if let Some(obj) = training.as_object_mut().filter(|_| loaded.datasets.len() > 1) {
        obj.insert("datasets".into(), serde_json::json!(loaded.datasets.iter().map(|(_, n, _)| n).collect::<Vec<_>>()));
        let shares = match (args.data.natural_shares, args.data.data_share.is_empty()) {
            (true, _) => serde_json::json!("natural"),
            (false, true) => serde_json::json!({"first": 1.0 - TARGET_SHARE, "rest": TARGET_SHARE}),
            (false, false) => serde_json::json!(args.data.data_share),
        };
        obj.insert("data_share".into(), shares);
        obj.insert("standardise_on".into(), serde_json::json!(format!("{:?}", args.data.standardise_on).to_lowercase()));
    }
    debug_assert_eq!((fitted.feed.rate_hz, fitted.feed.stepping), (rate_hz, cfg.feed().stepping));
    let header = fitted.header(&cfg, training);
    let clocked = cfg.feed().stepping == beckon_models::Stepping::Clock;
    if let Some(s) = loaded.sessions.iter().filter(|_| clocked).find(|s| s.frame_rate().is_some_and(|r| (r / rate_hz - 1.0).abs() > 0.1)) {
        eprintln!(
            "warning: session {} runs at {:.3} fps, not the model's {rate_hz}: its windows span another time than the model's",
            beckon_core::escaped_id(&s.meta.id),
            s.frame_rate().unwrap_or(f64::NAN)
        );
    }
    checkpoint::save(&args.out, &header, &fitted.model)?;
    eprintln!(
        "wrote {} ({} {} on {} windows, {} epochs, tau {:.2}; engagement rule: {})",
        args.out.display(),
        cfg.arch.name(),
        cfg.features.name(),
        facts.train_windows,
        facts.epochs_run,
        fitted.threshold,
        rule
    );
    Ok(())
}

/// The frames per second of training data — the median of its sessions' rates, else (no session
/// has frame times: the release) the release's, [`beckon_core::time::RELEASE_RATE_HZ`] — and what
/// it rests on, as the model card says it.
pub fn data_rate(sessions: &[beckon_core::Session]) -> (f64, String) {
    match beckon_core::median_of(sessions.iter().filter_map(beckon_core::Session::frame_rate).collect()) {
        Some(r) => (r, "the sessions' frame times (median)".to_owned()),
        None => {
            let (lo, hi) = beckon_core::time::RELEASE_RATE_SPREAD_HZ;
            (beckon_core::time::RELEASE_RATE_HZ, format!("no frame times: taken at the release's walking-cadence estimate, {lo}-{hi} fps"))
        }
    }
}
