//! One checkpoint file: model config + weights + standardiser + threshold + feature layout.
//!
//! ```text
//! b"BECKON-CHECKPOINT\n"   magic
//! u32 LE                   container version (2; 1 is still read)
//! u64 LE                   length of the JSON header
//! JSON header              CheckpointHeader
//! burnpack bytes           the weights (burn's own format, read here without burn)
//! ```
//! The trainer writes it (through a temporary file and a rename, so a crash never leaves half a
//! checkpoint); this reads it for the live path. Loading refuses a different feature layout
//! rather than guessing, and a model that could not give a finite probability.

use std::path::Path;

use beckon_features::{FeatureSet, Standardiser, FRAME_DIMS, MULTIMODAL_DIMS, WINDOW_LEN};
use serde::{Deserialize, Serialize};

use crate::config::TemporalConfig;
use crate::engagement::{EngagementConfig, OperatingPoint};
use crate::step::LiveModel;

/// The first bytes of every checkpoint.
pub const MAGIC: &[u8] = b"BECKON-CHECKPOINT\n";
/// The checkpoint container's version. 2: the model's weights are a `TemporalModel` with one
/// `Backbone`; 1 (still read): three optional backbones (`TemporalModelV1`).
pub const CHECKPOINT_VERSION: u32 = 2;
/// Versions of containers whose layout did not change since version 1 (RVAE files).
pub const FIRST_VERSION: u32 = 1;

/// The frame layout this build computes; a checkpoint must name it, or the first 58 values of
/// it ([`FEATURE_LAYOUT_V1`], for models that read no more).
pub const FEATURE_LAYOUT: &str = "beckon-frame-v4: 17 COCO keypoints x (u in box, v in box, confidence), then 7 emotion probabilities \
     (angry..neutral), no face = zeros, then box height / image height, box centre x / width - 0.5, centre y / height - 0.5, \
     their rates of height and centre x per second of the frames' times, head yaw, then over the track's last second of frame \
     times: d ln h / dt, d2 ln h / dt2, time to contact / 10 s, lateral speed in box heights / s, facing, seconds since the \
     track's previous step";
/// Layouts whose motion values counted frames at an assumed 10 fps: refused, a model trained on
/// them reads another scale of motion than this build computes.
const FEATURE_LAYOUTS_IN_FRAMES: [&str; 2] = ["beckon-frame-v3", "beckon-frame-v2"];
/// The paper's 58 values, as checkpoints before the geometry values name them.
pub const FEATURE_LAYOUT_V1: &str =
    "beckon-frame-v1: 17 COCO keypoints x (u in box, v in box, confidence), then 7 emotion probabilities (angry..neutral), no face = zeros";

/// How the runtime steps a track's model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stepping {
    /// Once per perceived frame, whatever the camera's rate; the step time is in the frame
    /// vector and the rule counts seconds. A frame that is not perceived (held) does not step
    /// the model, so it never reads as a person standing still.
    PerFrame,
    /// At the checkpoint's `rate_hz` on the source's timestamps: a faster camera's extra frames
    /// take no step, a slower camera's missing steps repeat its last frame vector.
    Clock,
}

impl Stepping {
    /// Its name in flags and cards.
    pub fn name(self) -> &'static str {
        match self {
            Stepping::PerFrame => "per-frame",
            Stepping::Clock => "clock",
        }
    }
}

/// When a track's first probability comes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FirstProbability {
    /// Once the track's 15-step window is full (the paper's; every checkpoint before issue 52):
    /// the steps before it have none.
    #[default]
    FullWindow,
    /// From the track's first step: a recurrent model's output after the steps the track has
    /// had (its state started at the track's first step), which training's loss on every step
    /// of a window fits; from the 15th step on, the full window's as before. A GRU or LSTM only:
    /// the Transformer attends over the whole window.
    FirstStep,
}

impl FirstProbability {
    /// Its name in flags and cards.
    pub fn name(self) -> &'static str {
        match self {
            FirstProbability::FullWindow => "full-window",
            FirstProbability::FirstStep => "first-step",
        }
    }

    /// Whether `arch` can give it.
    pub fn fits(self, arch: crate::Arch) -> bool {
        self == FirstProbability::FullWindow || arch != crate::Arch::Transformer
    }

    fn is_default(&self) -> bool {
        *self == FirstProbability::default()
    }
}

/// Everything but the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointHeader {
    /// Model architecture and sizes.
    pub model: TemporalConfig,
    /// Which part of the frame vector the model reads.
    pub features: FeatureSet,
    /// Must equal [`FEATURE_LAYOUT`].
    pub feature_layout: String,
    /// Values per full frame vector (58).
    pub frame_dims: usize,
    /// Frames per window (15).
    pub window_len: usize,
    /// Standardiser fitted on the training split.
    pub standardiser: Standardiser,
    /// Decision threshold on the per-frame probability.
    pub threshold: f32,
    /// Free-form facts about the training run (data, sessions, seed, epochs, ...).
    pub training: serde_json::Value,
    /// Temperature scaling fitted on validation sessions (`None`: uncalibrated; files written
    /// before it have none). Streamed probabilities are `sigmoid(logit(p) / T)`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature: Option<f32>,
    /// The engagement rule chosen for this model on validation sessions (`None`: the paper's
    /// rule at `threshold`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engagement: Option<EngagementConfig>,
    /// The frame rate of the training data (the release's: [`beckon_core::time::RELEASE_RATE_HZ`]);
    /// with [`Stepping::Clock`], the model's steps per second (`None`, files written before
    /// it: [`beckon_core::time::MODEL_CLOCK_HZ`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// How the runtime steps the model (`None`, files written before it: the clock).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stepping: Option<Stepping>,
    /// The camera rates (frames per second) the training windows were cut at, as cameras at
    /// those rates deliver the training data (empty: the data's own rate only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub camera_rates: Vec<f64>,
    /// When a track's first probability comes (absent, files written before it: once the
    /// window is full).
    #[serde(default, skip_serializing_if = "FirstProbability::is_default")]
    pub first_probability: FirstProbability,
    /// The lag-versus-false-engagement curve of the rules tried on the validation sessions (its
    /// lower front, fewest false engagements first; empty: files written before it, or no rule
    /// tuned), and the point of the stored `engagement` rule on it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub operating_points: Vec<OperatingPoint>,
    /// Where the stored rule stands on the validation sessions (with `operating_points`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub operating_point: Option<OperatingPoint>,
}

/// The model rates a checkpoint may declare.
pub const RATE_HZ: std::ops::RangeInclusive<f64> = 0.1..=1000.0;

/// A checkpoint loaded for the live path: its header and its model, ready for the per-frame
/// step (shared by every track's [`crate::Streamer`]).
#[derive(Debug, Clone)]
pub struct LiveCheckpoint {
    /// Its header.
    pub header: CheckpointHeader,
    /// The model.
    pub model: LiveModel,
}

/// Why a checkpoint (or another Beckon container) could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file is not one, or what it holds cannot make a model.
    #[error("{path}: {detail}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong, in a few words.
        detail: String,
    },
    /// A file could not be written (nothing is left under its name).
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// An error about the file at `path`, from what is wrong with it.
pub fn invalid_at(path: &Path) -> impl Fn(String) -> CheckpointError + '_ {
    move |detail| CheckpointError::Invalid { path: path.display().to_string(), detail }
}

impl CheckpointHeader {
    /// A header for the current layout.
    pub fn new(
        model: TemporalConfig,
        features: FeatureSet,
        standardiser: Standardiser,
        threshold: f32,
        training: serde_json::Value,
    ) -> Self {
        Self {
            model,
            features,
            feature_layout: FEATURE_LAYOUT.to_owned(),
            frame_dims: FRAME_DIMS,
            window_len: WINDOW_LEN,
            standardiser,
            threshold,
            training,
            temperature: None,
            engagement: None,
            rate_hz: None,
            stepping: None,
            camera_rates: Vec::new(),
            first_probability: FirstProbability::FullWindow,
            operating_points: Vec::new(),
            operating_point: None,
        }
    }

    /// The stored curve's rule of least lag with at most `max_false_per_min` false engagements
    /// a minute on the validation sessions (ties: fewer false engagements), or why there is none.
    pub fn rule_at(&self, max_false_per_min: f64) -> Result<OperatingPoint, String> {
        if self.operating_points.is_empty() {
            return Err("the checkpoint stores no operating points (trained before them, or without --tune-rule)".into());
        }
        let lag = |p: &OperatingPoint| p.lag_s.unwrap_or(f64::INFINITY);
        self.operating_points
            .iter()
            .filter(|p| p.false_engagements_per_min <= max_false_per_min)
            .min_by(|a, b| lag(a).total_cmp(&lag(b)).then(a.false_engagements_per_min.total_cmp(&b.false_engagements_per_min)))
            .copied()
            .ok_or_else(|| {
                let least = self.operating_points.iter().map(|p| p.false_engagements_per_min).fold(f64::INFINITY, f64::min);
                format!("no stored rule has at most {max_false_per_min} false engagements a minute; the fewest is {least:.2}")
            })
    }

    /// How the runtime steps this model.
    pub fn stepping(&self) -> Stepping {
        self.stepping.unwrap_or(Stepping::Clock)
    }

    /// The model's steps per second (see [`CheckpointHeader::rate_hz`]).
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz.unwrap_or(beckon_core::time::MODEL_CLOCK_HZ)
    }

    /// The engagement rule a runtime of this checkpoint uses: the stored one, else the
    /// paper's at the threshold; `tau` overrides the threshold of either (the release threshold
    /// moves with it, keeping the rule's hysteresis).
    pub fn engagement_rule(&self, tau: Option<f32>) -> EngagementConfig {
        Self::with_tau(self.engagement.unwrap_or_else(|| EngagementConfig::paper(self.threshold)), tau)
    }

    /// `rule` with threshold `tau` if given; the release threshold keeps its distance below tau
    /// (never below 0).
    pub fn with_tau(rule: EngagementConfig, tau: Option<f32>) -> EngagementConfig {
        match tau {
            Some(t) => EngagementConfig { tau: t, release_tau: (t - (rule.tau - rule.release_tau)).clamp(0.0, t), ..rule },
            None => rule,
        }
    }

    /// A checkpoint's facts as a model card lists them, `(field, value)` in order: the model,
    /// what it reads, how it decides, and how it was trained (what the header records).
    pub fn card(&self) -> Vec<(&'static str, String)> {
        let layout = self.feature_layout.split(':').next().unwrap_or("").to_owned();
        let rule = self.engagement_rule(None);
        let t = &self.training;
        let get = |k: &str| t.get(k).filter(|v| !v.is_null()).map(|v| v.as_str().map_or_else(|| v.to_string(), str::to_owned));
        let mut out = vec![
            (
                "model",
                format!(
                    "{} hidden {}{}",
                    self.model.arch.name(),
                    self.model.d_hidden,
                    match self.model.arch {
                        crate::Arch::Transformer => format!(" ff {} heads {}", self.model.d_ff, self.model.n_heads),
                        _ => String::new(),
                    }
                ),
            ),
            ("features", format!("{} ({} values per frame, layout {layout})", self.features.name(), self.features.dims())),
            (
                "standardiser",
                format!(
                    "fitted on {} frames{}",
                    self.standardiser.fitted_frames,
                    self.standardiser.mask_below.map(|m| format!(", keypoints below {m} masked")).unwrap_or_default()
                ),
            ),
            (
                "rate",
                match (self.rate_hz, self.stepping()) {
                    (Some(r), Stepping::PerFrame) => format!("trained on data at {r} fps; steps once per perceived frame"),
                    (Some(r), Stepping::Clock) => format!("{r} model steps per second"),
                    (None, _) => format!("{} model steps per second (assumed: the file declares none)", beckon_core::time::MODEL_CLOCK_HZ),
                },
            ),
            (
                "data rate",
                match (t.get("data_rate_hz").and_then(serde_json::Value::as_f64), get("data_rate_from")) {
                    (Some(r), Some(from)) => format!("frames recorded at {r} fps ({from})"),
                    (Some(r), None) => format!("frames recorded at {r} fps"),
                    _ => "not recorded (files written before it)".to_owned(),
                },
            ),
            (
                "camera rates",
                if self.camera_rates.is_empty() {
                    "the data's own rate only".to_owned()
                } else {
                    let rates: Vec<String> = self.camera_rates.iter().map(|r| format!("{r}")).collect();
                    format!("trained and validated as cameras at {} fps deliver the data", rates.join(", "))
                },
            ),
            (
                "first probability",
                match self.first_probability {
                    FirstProbability::FullWindow => format!("once a track's {}-step window is full", self.window_len),
                    FirstProbability::FirstStep => "from a track's first step (the state over the steps it has had)".to_owned(),
                },
            ),
            (
                "operating point",
                match self.operating_point {
                    Some(p) => format!(
                        "on its validation sessions {:.2} false engagements a minute, median lag after onset {}, flicker {:.3} per interaction, trial accuracy {:.3} ({} points stored: `run --operating-point`)",
                        p.false_engagements_per_min,
                        p.lag_s.map_or("never (most missed)".to_owned(), |l| format!("{l:.2} s")),
                        p.flicker_per_interaction,
                        p.trial_accuracy,
                        self.operating_points.len()
                    ),
                    None => "not stored (files written before it, or no rule tuned)".to_owned(),
                },
            ),
            (
                "operating points",
                if self.operating_points.is_empty() {
                    "none stored".to_owned()
                } else {
                    self.operating_points
                        .iter()
                        .map(|p| {
                            format!(
                                "{:.2}/min {}",
                                p.false_engagements_per_min,
                                p.lag_s.map_or_else(|| "never".to_owned(), |l| format!("{l:.2} s"))
                            )
                        })
                        .collect::<Vec<_>>()
                        .join("; ")
                },
            ),
            ("threshold", format!("{}", self.threshold)),
            ("temperature", self.temperature.map_or_else(|| "none (uncalibrated)".to_owned(), |v| v.to_string())),
            (
                "engagement rule",
                format!(
                    "{rule} ({})",
                    if self.engagement.is_some() { "chosen on validation sessions" } else { "the paper's at the threshold" }
                ),
            ),
        ];
        for (field, key) in [
            ("recipe", "recipe"),
            ("data", "data"),
            ("datasets", "datasets"),
            ("data share", "data_share"),
            ("standardise on", "standardise_on"),
            ("fine-tuned from", "init"),
            ("rule chosen on", "rule_from"),
            ("rule ranked by", "rule_ranking"),
            ("labels led by (s)", "label_lead_s"),
            ("tracks mirrored (share)", "mirror_share"),
            ("training sessions", "sessions"),
            ("training windows", "train_windows"),
            ("train stride", "train_stride"),
            ("epochs run", "epochs_run"),
            ("epoch kept", "kept_epoch"),
            ("final training loss", "final_train_loss"),
            ("final validation loss", "final_valid_loss"),
            ("beckon", "beckon"),
        ] {
            if let Some(v) = get(key) {
                out.push((field, v));
            }
        }
        let validation = self.validation_sessions().len();
        if validation > 0 {
            out.push(("validation sessions", validation.to_string()));
        }
        if let Some(s) = t.get("settings") {
            let f = |k: &str| s.get(k).map_or_else(|| "?".to_owned(), |v| v.to_string());
            out.push((
                "optimiser",
                format!(
                    "Adam lr {}, batch {}, weight decay {}, seed {}, epochs at most {}",
                    f("learning_rate"),
                    f("batch_size"),
                    f("weight_decay"),
                    f("seed"),
                    f("epochs")
                ),
            ));
        }
        out
    }

    /// The sessions held out of training as validation (empty when none were, or the file
    /// does not say).
    pub fn validation_sessions(&self) -> Vec<String> {
        let listed = self.training.get("validation_sessions").and_then(|v| v.as_array());
        listed.map(|ids| ids.iter().filter_map(|id| id.as_str().map(str::to_owned)).collect()).unwrap_or_default()
    }
}

/// Writes a container — `magic`, `version`, `header` as JSON, then `weights` — to `path`,
/// atomically.
pub fn write_container(path: &Path, magic: &[u8], version: u32, header: &impl Serialize, weights: &[u8]) -> Result<(), CheckpointError> {
    let json = serde_json::to_vec(header).map_err(|e| invalid_at(path)(e.to_string()))?;
    beckon_core::atomic::write_atomic(path, |w| {
        w.write_all(magic)?;
        w.write_all(&version.to_le_bytes())?;
        w.write_all(&(json.len() as u64).to_le_bytes())?;
        w.write_all(&json)?;
        w.write_all(weights)
    })
    .map_err(|source| CheckpointError::Write { path: path.to_owned(), source })
}

/// Reads a container written by [`write_container`] in one of the `versions`: its version, the
/// parsed header and the weight bytes (parse them once the header has been checked).
pub fn read_container<H: serde::de::DeserializeOwned>(
    path: &Path,
    magic: &[u8],
    versions: std::ops::RangeInclusive<u32>,
    what: &str,
) -> Result<(u32, H, Vec<u8>), CheckpointError> {
    let bytes = read_checked(path, magic, what)?;
    parse_container(path, &bytes, magic, versions, what)
}

/// The bytes of the file at `path` once its first bytes are `magic`: a file that is not a
/// container is refused before it is read whole (a 1 GiB file of zeros costs a few bytes).
pub fn read_checked(path: &Path, magic: &[u8], what: &str) -> Result<Vec<u8>, CheckpointError> {
    use std::io::Read;
    let fail = invalid_at(path);
    let mut file = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
    let mut head = vec![0u8; magic.len()];
    let mut got = 0;
    while got < head.len() {
        match file.read(&mut head[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(fail(e.to_string())),
        }
    }
    if head[..got] != *magic {
        return Err(fail(format!("not a {what} (bad magic)")));
    }
    let mut bytes = head;
    file.read_to_end(&mut bytes).map_err(|e| fail(e.to_string()))?;
    Ok(bytes)
}

/// As [`read_container`], on the bytes of the file `path` names (for errors only).
pub fn parse_container<H: serde::de::DeserializeOwned>(
    path: &Path,
    bytes: &[u8],
    magic: &[u8],
    versions: std::ops::RangeInclusive<u32>,
    what: &str,
) -> Result<(u32, H, Vec<u8>), CheckpointError> {
    let fail = invalid_at(path);
    let rest = bytes.strip_prefix(magic).ok_or_else(|| fail(format!("not a {what} (bad magic)")))?;
    if rest.len() < 12 {
        return Err(fail("truncated header".into()));
    }
    let version = u32::from_le_bytes([rest[0], rest[1], rest[2], rest[3]]);
    if !versions.contains(&version) {
        return Err(fail(format!(
            "container version {version} is not supported (this build reads {} to {})",
            versions.start(),
            versions.end()
        )));
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&rest[4..12]);
    let json_len = usize::try_from(u64::from_le_bytes(len)).map_err(|_| fail("header length".into()))?;
    let body = &rest[12..];
    if json_len > body.len() {
        return Err(fail("truncated header".into()));
    }
    let header: H = serde_json::from_slice(&body[..json_len]).map_err(|e| fail(format!("header: {e}")))?;
    Ok((version, header, body[json_len..].to_vec()))
}

/// A checkpoint file's parts, each checked: what the trainer's loader rebuilds its modules from.
#[derive(Debug)]
pub struct CheckpointParts {
    /// The container version (1 or 2).
    pub version: u32,
    /// The weights' burnpack bytes.
    pub weights: Vec<u8>,
    /// The live model the weights make.
    pub live: LiveCheckpoint,
}

/// Reads a checkpoint for the live path.
pub fn load(path: &Path) -> Result<LiveCheckpoint, CheckpointError> {
    let bytes = read_checked(path, MAGIC, "Beckon checkpoint")?;
    Ok(load_parts(path, &bytes)?.live)
}

/// As [`load`], from the bytes of a checkpoint file (`path` only names it in errors), with the
/// container version and the weight bytes (the trainer's loader
/// rebuilds its modules from them).
pub fn load_parts(path: &Path, bytes: &[u8]) -> Result<CheckpointParts, CheckpointError> {
    let fail = invalid_at(path);
    let (version, header, weights): (_, CheckpointHeader, _) =
        parse_container(path, bytes, MAGIC, FIRST_VERSION..=CHECKPOINT_VERSION, "Beckon checkpoint")?;
    let layout_ok = match header.feature_layout.as_str() {
        FEATURE_LAYOUT => header.frame_dims == FRAME_DIMS,
        // The paper's 58 values are the first 58 of today's: a model reading no further fits.
        FEATURE_LAYOUT_V1 => header.frame_dims == MULTIMODAL_DIMS && header.features.end() <= MULTIMODAL_DIMS,
        _ => false,
    };
    if FEATURE_LAYOUTS_IN_FRAMES.iter().any(|l| header.feature_layout.starts_with(&format!("{l}:")))
        && header.features.end() > MULTIMODAL_DIMS
    {
        return Err(fail(format!(
            "feature layout `{}` measured motion in frames at an assumed 10 fps; this build measures it per second of the \
             frames' times: train the model again",
            header.feature_layout.split(':').next().unwrap_or("")
        )));
    }
    let layout_ok = layout_ok
        || (FEATURE_LAYOUTS_IN_FRAMES.iter().any(|l| header.feature_layout.starts_with(&format!("{l}:")))
            && header.features.end() <= MULTIMODAL_DIMS);
    if !layout_ok || header.window_len != WINDOW_LEN {
        return Err(fail(format!(
            "feature layout `{}` ({} values, {}-frame windows) differs from this build's `{FEATURE_LAYOUT}`",
            header.feature_layout, header.frame_dims, header.window_len
        )));
    }
    if header.model.d_input != header.features.dims() {
        return Err(fail(format!(
            "model reads {} values per frame but feature set `{}` has {}",
            header.model.d_input,
            header.features.name(),
            header.features.dims()
        )));
    }
    // Sizes are checked before anything is allocated: a header declaring d_hidden = 2^40 is an
    // error, not an allocation abort.
    if let Some(problem) = header.model.problem() {
        return Err(fail(format!("model: {problem}")));
    }
    header.standardiser.validate().map_err(|e| fail(e.to_string()))?;
    if !(0.0..=1.0).contains(&header.threshold) {
        return Err(fail(format!("threshold {} is not a probability in [0, 1]: no probability could cross it", header.threshold)));
    }
    if let Some(t) = header.temperature.filter(|t| !(t.is_finite() && *t > 0.0)) {
        return Err(fail(format!("temperature {t} is not a positive number")));
    }
    if let Some(problem) = header.engagement.as_ref().and_then(EngagementConfig::problem) {
        return Err(fail(format!("engagement rule: {problem}")));
    }
    if let Some(r) = header.rate_hz.filter(|r| !RATE_HZ.contains(r)) {
        return Err(fail(format!("rate_hz {r} is not a rate in [{}, {}] steps per second", RATE_HZ.start(), RATE_HZ.end())));
    }
    if let Some(problem) = header.operating_points.iter().chain(&header.operating_point).find_map(OperatingPoint::problem) {
        return Err(fail(problem));
    }
    if !header.first_probability.fits(header.model.arch) {
        return Err(fail(format!(
            "first_probability {}: a {} attends over its whole window and gives none before it is full",
            header.first_probability.name(),
            header.model.arch.name()
        )));
    }
    let tensors = crate::burnpack::read(&weights).map_err(|e| fail(format!("weights are truncated or damaged ({e})")))?;
    let model = LiveModel::from_tensors(&header.model, version, tensors).map_err(&fail)?;
    finite_probabilities(&model).map_err(fail)?;
    Ok(CheckpointParts { version, weights, live: LiveCheckpoint { header, model } })
}

/// A model that cannot give finite probabilities is refused at load: its weights are all finite
/// (checked as they are read), but a damaged or tampered file could still overflow; NaN would
/// score every frame NaN, which JSON writes as `null` ("not yet scored") and which sorts as a
/// perfect AUROC. Windows of standardised values at 0 and at +-8 deviations are scored.
fn finite_probabilities(model: &LiveModel) -> Result<(), String> {
    for v in [0.0f32, 8.0, -8.0] {
        let frames = vec![v; WINDOW_LEN * model.d_input()];
        if model.window_probabilities(&frames).iter().flatten().any(|p| !p.is_finite()) {
            return Err("weights give NaN or infinite probabilities on ordinary inputs".into());
        }
    }
    Ok(())
}
