//! Flags shared by `train` and `eval`: the model and how it is trained.

use beckon_evaluation::recipe::{Choices, Recipe};
use beckon_evaluation::stress::Remedy;
use beckon_features::FeatureSet;
use beckon_models::Arch;
use clap::{Args, ValueEnum};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ArchArg {
    Gru,
    Lstm,
    Transformer,
}

impl From<ArchArg> for Arch {
    fn from(a: ArchArg) -> Self {
        match a {
            ArchArg::Gru => Arch::Gru,
            ArchArg::Lstm => Arch::Lstm,
            ArchArg::Transformer => Arch::Transformer,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FeaturesArg {
    Pose,
    Emotion,
    Multimodal,
    /// Beyond the paper: multimodal plus the box in the image, its motion and head yaw.
    MultimodalGeometry,
    /// Beyond the paper: pose plus the box in the image, its motion and head yaw (no emotion).
    PoseGeometry,
    /// Beyond the paper: pose-geometry plus the track's last second: scale rate and its
    /// acceleration, time to contact, lateral speed, facing the camera (docs/training.md, "Features").
    PoseTrajectory,
    /// Beyond the paper: multimodal-geometry plus the trajectory values.
    MultimodalTrajectory,
}

impl From<FeaturesArg> for FeatureSet {
    fn from(f: FeaturesArg) -> Self {
        match f {
            FeaturesArg::Pose => FeatureSet::Pose,
            FeaturesArg::Emotion => FeatureSet::Emotion,
            FeaturesArg::Multimodal => FeatureSet::Multimodal,
            FeaturesArg::MultimodalGeometry => FeatureSet::MultimodalGeometry,
            FeaturesArg::PoseGeometry => FeatureSet::PoseGeometry,
            FeaturesArg::PoseTrajectory => FeatureSet::PoseTrajectory,
            FeaturesArg::MultimodalTrajectory => FeatureSet::MultimodalTrajectory,
        }
    }
}

/// A named set of model and training flags; flags given beside it override it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RecipeArg {
    /// How models/default.bkn is made: a GRU on the default's features at the paper's size, a
    /// fifth of the training sessions held out, on which the engagement rule is tuned
    /// (--tune-rule) and a temperature fitted (--calibrate); 100 epochs.
    Default,
    /// The paper's Table I settings: the multimodal Transformer, every training session trained
    /// on, tau 0.5 and the paper's rule (7 of 15 frames).
    Paper,
    /// The paper's settings with each split's training windows rebalanced by MINT-RVAE as the
    /// paper draws it (`--augment rvae`), for the protocols of `beckon eval cross-subject` and
    /// `cross-scene`: it lifted env2 -> env1 frame AUROC by more than its sd and lost in neither
    /// direction (issue 42's rule; docs/history.md, "Does realism buy intent?").
    Rvae,
}

impl From<RecipeArg> for Recipe {
    fn from(r: RecipeArg) -> Self {
        match r {
            RecipeArg::Default => Recipe::Default,
            RecipeArg::Paper => Recipe::Paper,
            RecipeArg::Rvae => Recipe::Rvae,
        }
    }
}

/// Model and training flags. Without a recipe the defaults are the paper's (section V.A).
#[derive(Debug, Clone, Args)]
pub struct ModelArgs {
    /// Start from a named set of flags; flags given beside it override it [default: `default`
    /// for `train` and `eval adaptation` (the model you deploy), `paper` for the paper's
    /// protocols (`eval cross-subject`, `cross-scene`, `offline-trials`: they reproduce its
    /// Table I); with `train --init`: none, the checkpoint is the starting point].
    #[arg(long, value_enum)]
    pub recipe: Option<RecipeArg>,
    /// Temporal backbone [default: transformer; with `train --init`: the checkpoint's].
    #[arg(long, value_enum)]
    pub arch: Option<ArchArg>,
    /// Features the model reads [default: multimodal; with `train --init`: the checkpoint's].
    #[arg(long, value_enum)]
    pub features: Option<FeaturesArg>,
    /// Hidden size / Transformer width [default: the paper's: 96 GRU/LSTM multimodal, 256 pose
    /// and Transformer, 16 emotion-only].
    #[arg(long, value_parser = super::values::at_least_one)]
    pub hidden: Option<usize>,
    /// Transformer feed-forward width (the paper does not state it) [default: 256; with `train
    /// --init`: the checkpoint's].
    #[arg(long, value_parser = super::values::at_least_one)]
    pub ff: Option<usize>,
    /// Training epochs [default: 100; fine-tuning (`train --init`): 40, and 0 gives the initial
    /// model back].
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Windows per batch.
    #[arg(long, default_value_t = 64, value_parser = super::values::at_least_one)]
    pub batch_size: usize,
    /// Adam learning rate [default: 1e-3; fine-tuning: 1e-4].
    #[arg(long, value_parser = super::values::positive)]
    pub lr: Option<f64>,
    /// L2 weight decay.
    #[arg(long, default_value_t = 1e-5, value_parser = super::values::non_negative)]
    pub weight_decay: f64,
    /// Step between training windows; 1 is the paper's (every window). Evaluation always
    /// scores every frame.
    #[arg(long, default_value_t = 5, value_parser = super::values::at_least_one)]
    pub train_stride: usize,
    /// Stop when the validation loss has not improved for this many epochs (needs
    /// --validation-share > 0); keeps the best epoch.
    #[arg(long, value_parser = super::values::at_least_one)]
    pub patience: Option<usize>,
    /// Share of training sessions held out for validation (early stopping, threshold tuning)
    /// [default: 0; the default recipe: 0.2].
    #[arg(long, value_parser = super::values::share)]
    pub validation_share: Option<f64>,
    /// Pick tau on the validation sessions (max frame macro-F1) instead of using --tau.
    #[arg(long)]
    pub tune_threshold: bool,
    /// Fit a temperature on the validation sessions (minimum log-loss) and use calibrated
    /// probabilities: scored by the evaluation, stored in the checkpoint, streamed by `run`.
    #[arg(long)]
    pub calibrate: bool,
    /// Choose the engagement rule (in seconds: tau and time above it to engage, release
    /// threshold and time below it to release) on the validation sessions by their trial
    /// outcome: highest session accuracy, then as --rule-ranking says; stored in the checkpoint
    /// and used by `run`.
    #[arg(long)]
    pub tune_rule: bool,
    /// With --tune-rule: the candidates also include approach gates, so the rule may engage only
    /// while the person is not walking across the image (lateral speed at most 0.2, 0.3 or 0.45
    /// box heights/s) or away (scale rate at least -0.1 or -0.05 /s); read from the trajectory
    /// values whatever features the model reads.
    #[arg(long)]
    pub tune_gate: bool,
    /// With --tune-rule: how the candidates are ranked on the validation sessions: `trials`
    /// (session accuracy, then track accuracy, flicker, false engagements), `deployment`
    /// (session accuracy, then the median lag after the labelled onset over 0.5 s, plus flicker
    /// over 0.05 per interaction, plus false engagements over 0.3 a minute, least first; then
    /// track accuracy) or `operating-point` (within 0.3 false engagements a minute and 0.05
    /// flicker, the least median lag; not session accuracy first) [default: trials; the default
    /// recipe: deployment].
    #[arg(long, value_enum)]
    pub rule_ranking: Option<RuleRankingArg>,
    /// Beyond the paper: train on labels whose intent onsets come this many seconds earlier
    /// (validation and test keep the labels as they are), so that the model rises by the
    /// labelled onset rather than after it [default: 0, the default recipe's too: a 0.5 s lead
    /// lost accuracy at every camera rate (models/README.md, "Anticipation")].
    #[arg(long, value_parser = super::values::non_negative)]
    pub label_lead_s: Option<f64>,
    /// Training-time remedies against another perception stack, comma-separated (`all` for
    /// every one): each changes a seeded half of the training tracks (see docs/training.md).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub remedies: Vec<RemedyArg>,
    /// Beyond the paper: mirror this share of the training tracks left to right (seeded; each
    /// keypoint to its mirror's slot, the box, its place and motion and the head's yaw
    /// reflected), so that the side a person comes from teaches the model nothing.
    #[arg(long, default_value_t = 0.0, value_parser = super::values::share)]
    pub mirror_share: f64,
    /// Beyond the paper: mask keypoints whose confidence is below this to the box centre (the
    /// release's undetected keypoints sit at pixel (0, 0), confidence <= 0.5); the confidence
    /// stays as the indicator. Stored in the checkpoint's standardiser.
    #[arg(long, value_parser = super::values::probability)]
    pub mask_below: Option<f32>,
    /// Beyond the paper: train, validate and choose the rule on the data as cameras at these
    /// frame rates deliver it from its own rate (comma-separated frames per second, 1-240; each
    /// rate a copy of every track, its motion values measured over the frames such a camera
    /// shows), so that one model serves all of them [default: none, the data as recorded; the
    /// default recipe: 30,15,10,5].
    #[arg(long, value_delimiter = ',', value_parser = clap::value_parser!(u16).range(1..=240))]
    pub camera_rates: Vec<u16>,
    /// Train on the data as recorded only, even under the default recipe.
    #[arg(long, conflicts_with = "camera_rates")]
    pub no_camera_rates: bool,
    /// How the runtime steps the model, which training follows: `per-frame` (once per perceived
    /// frame, the step time an input; held frames take no step) or `clock` (at the data's rate
    /// on the frames' times, missing steps holding the last frame) [default: the default
    /// recipe's, a 10 Hz clock; without it, per-frame with camera rates, else clock].
    #[arg(long, value_enum)]
    pub stepping: Option<SteppingArg>,
    /// With `--stepping clock`: the clock's steps per second [default: 10 under the default
    /// recipe with camera rates; otherwise the data's frame rate (the release: 28)].
    #[arg(long, value_parser = super::values::frame_rate)]
    pub clock_hz: Option<f64>,
    /// When a track's first probability comes, as the runtime will give it and as validation
    /// tunes and tests score it: `full-window` (once its 15 steps are in) or `first-step` (from
    /// its first step, the recurrent state over the steps it has had; GRU and LSTM only)
    /// [default: full-window].
    #[arg(long, value_enum)]
    pub first_probability: Option<FirstProbabilityArg>,
    /// Decision threshold on the per-frame probability.
    #[arg(long, default_value_t = 0.5, value_parser = super::values::probability)]
    pub tau: f32,
    /// Seed of initialisation, dropout, shuffling and folds.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// Worker threads for tensor kernels, and for `eval` the folds trained side by side
    /// [default: the cores this process may use]. The same data, seed and thread count give the
    /// same numbers bit for bit.
    #[arg(long, default_value_t = super::values::cores(), value_parser = super::values::threads)]
    pub threads: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SteppingArg {
    /// Once per perceived frame, whatever the camera's rate.
    PerFrame,
    /// On a clock at the data's rate.
    Clock,
}

impl From<SteppingArg> for beckon_models::Stepping {
    fn from(s: SteppingArg) -> Self {
        match s {
            SteppingArg::PerFrame => beckon_models::Stepping::PerFrame,
            SteppingArg::Clock => beckon_models::Stepping::Clock,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FirstProbabilityArg {
    /// Once a track's window is full.
    FullWindow,
    /// From a track's first step.
    FirstStep,
}

impl From<FirstProbabilityArg> for beckon_models::FirstProbability {
    fn from(f: FirstProbabilityArg) -> Self {
        match f {
            FirstProbabilityArg::FullWindow => beckon_models::FirstProbability::FullWindow,
            FirstProbabilityArg::FirstStep => beckon_models::FirstProbability::FirstStep,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RuleRankingArg {
    /// Track accuracy, then flicker, then false engagements.
    Trials,
    /// The lag, flicker and false engagements in units of their goals, summed.
    Deployment,
    /// Within 0.3 false engagements a minute and 0.05 flicker per interaction, the least
    /// median lag; with none within them, the least excess over the two.
    OperatingPoint,
}

impl From<RuleRankingArg> for beckon_evaluation::offline_trials::RuleRanking {
    fn from(r: RuleRankingArg) -> Self {
        match r {
            RuleRankingArg::Trials => Self::Trials,
            RuleRankingArg::Deployment => Self::Deployment,
            RuleRankingArg::OperatingPoint => Self::OperatingPoint,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RemedyArg {
    /// Every one below.
    All,
    /// Another emotion model: tempered, mixed toward uniform, faces dropped.
    EmotionModel,
    /// Another pose model's confidence calibration: s -> s^g.
    ConfidenceWarp,
    /// Another pose model's precision: keypoints jittered.
    KeypointJitter,
}

impl RemedyArg {
    /// The remedies a flag list names, each once, in a fixed order.
    fn remedies(args: &[RemedyArg]) -> Vec<Remedy> {
        let named = |r: Remedy| match r {
            Remedy::EmotionModel => RemedyArg::EmotionModel,
            Remedy::ConfidenceWarp => RemedyArg::ConfidenceWarp,
            Remedy::KeypointJitter => RemedyArg::KeypointJitter,
        };
        Remedy::ALL.into_iter().filter(|&r| args.contains(&RemedyArg::All) || args.contains(&named(r))).collect()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AugmentArg {
    /// No rebalancing.
    None,
    /// MINT-RVAE's windows as the paper draws them: the decoder's means.
    Rvae,
    /// Beyond the paper: MINT-RVAE's windows drawn through the observation model
    /// (`--rvae-sampler`), fitted on the split's training windows.
    RvaeDrawn,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SamplerArg {
    /// Every part.
    All,
    /// Keypoints lost and found.
    Lost,
    /// Coordinate jitter of seen keypoints.
    Coordinates,
    /// Confidences of seen keypoints (logit space).
    Confidences,
    /// Faces found and missed.
    Face,
    /// Emotion jitter.
    Emotion,
    /// Scale the coordinate jitter so that drawn reconstructions move as much as the real
    /// windows (median step).
    MatchStep,
    /// Coordinate jitter as whole real residual sequences instead of the AR(1) process.
    Bootstrap,
    /// Confidences of seen keypoints through each keypoint's real distribution (a Gaussian
    /// copula on the decoder's rank) instead of logit jitter; implies `confidences`.
    ConfidenceMarginals,
}

/// The parts `--sampler` (or `--rvae-sampler`) names (`None` without it).
pub fn sampler_parts(args: &[SamplerArg]) -> Option<beckon_models::rvae_sampler::SamplerParts> {
    if args.is_empty() {
        return None;
    }
    if args.contains(&SamplerArg::All) {
        let (match_step, bootstrap) = (args.contains(&SamplerArg::MatchStep), args.contains(&SamplerArg::Bootstrap));
        let confidence_marginals = args.contains(&SamplerArg::ConfidenceMarginals);
        return Some(beckon_models::rvae_sampler::SamplerParts {
            match_step,
            bootstrap,
            confidence_marginals,
            ..beckon_models::rvae_sampler::SamplerParts::ALL
        });
    }
    let has = |a| args.contains(&a);
    Some(beckon_models::rvae_sampler::SamplerParts {
        lost: has(SamplerArg::Lost),
        coordinates: has(SamplerArg::Coordinates),
        confidences: has(SamplerArg::Confidences) || has(SamplerArg::ConfidenceMarginals),
        confidence_marginals: has(SamplerArg::ConfidenceMarginals),
        face: has(SamplerArg::Face),
        emotion: has(SamplerArg::Emotion),
        match_step: has(SamplerArg::MatchStep),
        bootstrap: has(SamplerArg::Bootstrap),
    })
}

/// Rebalancing flags of `beckon eval`.
#[derive(Debug, Clone, Args)]
pub struct AugmentArgs {
    /// Rebalance each split's training windows with MINT-RVAE samples. A list runs each:
    /// `--augment none,rvae` trains with and without on the same splits, side by side with
    /// their deltas in report.md.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "none")]
    pub augment: Vec<AugmentArg>,
    /// With --augment rvae or rvae-drawn: add synthetic intent windows until this share of training frames
    /// is intent.
    #[arg(long, default_value_t = 0.5, value_parser = super::values::share)]
    pub target_share: f64,
    /// With --augment rvae-drawn: the observation model's parts (see `beckon rvae realism
    /// --sampler`); the default is the variant least told apart from real windows on
    /// validation seeds (docs/history.md).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "lost,coordinates,face,emotion,bootstrap,confidence-marginals")]
    pub rvae_sampler: Vec<SamplerArg>,
    #[command(flatten)]
    pub rvae: RvaeArgs,
}

/// MINT-RVAE flags (paper section IV).
#[derive(Debug, Clone, Args)]
pub struct RvaeArgs {
    /// RVAE epochs; the KL warm-up and teacher-forcing schedules are scaled to keep the paper's
    /// shape (E_warm = 5000 x epochs / 700).
    #[arg(long, default_value_t = 120, value_parser = super::values::at_least_one)]
    pub rvae_epochs: usize,
    /// The paper's preset instead: 700 epochs, E_warm 5000 (about 2 h per fold here).
    #[arg(long)]
    pub rvae_paper_preset: bool,
    /// Beyond the paper: give the decoder a face-present head, so synthetic windows can have
    /// frames with no face (all-zero emotion) as 23 % of real windows do.
    #[arg(long)]
    pub rvae_face_head: bool,
    /// Beyond the paper: a latent of this size drawn at every decoder step (a VRNN), so that
    /// synthetic motion carries learned, body-wide randomness from step to step instead of the
    /// decoder's smooth mean; 0, the paper's decoder, for none (at most 256).
    #[arg(long, default_value_t = 0, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..=256))]
    pub rvae_step_latent: usize,
    /// Beyond the paper: also train the decoder against a window critic (a GRU-32 telling the
    /// training windows from windows drawn from the prior), its non-saturating loss added to the
    /// RVAE's objective at this weight, warmed up over the first quarter of the epochs; 0, the
    /// paper's objective, for none (docs/training.md).
    #[arg(long, default_value_t = 0.0, value_parser = super::values::non_negative)]
    pub rvae_adversarial: f64,
}

impl AugmentArgs {
    /// These flags under `recipe`: `--recipe rvae` without an `--augment` of its own rebalances
    /// with MINT-RVAE.
    pub fn with_recipe(&self, recipe: Option<Recipe>) -> Self {
        let mut out = self.clone();
        if recipe == Some(Recipe::Rvae) && out.augment == [AugmentArg::None] {
            out.augment = vec![AugmentArg::Rvae];
        }
        out
    }

    /// Whether a run without augmentation was asked for too (or only it).
    pub fn without_augment(&self) -> bool {
        self.augment.is_empty() || self.augment.contains(&AugmentArg::None)
    }

    /// The rebalancings asked for, in the order `rvae`, `rvae-drawn`.
    pub fn augments(&self, seed: u64) -> Vec<beckon_evaluation::AugmentConfig> {
        let config = |sampler| beckon_evaluation::AugmentConfig {
            model: self.rvae.model_config(),
            train: self.rvae.train_config(seed),
            target_share: self.target_share,
            max_draws: 50_000,
            sampler,
        };
        let mut out = Vec::new();
        if self.augment.contains(&AugmentArg::Rvae) {
            out.push(config(None));
        }
        if self.augment.contains(&AugmentArg::RvaeDrawn) {
            out.push(config(sampler_parts(&self.rvae_sampler)));
        }
        out
    }
}

impl RvaeArgs {
    pub fn train_config(&self, seed: u64) -> beckon_models::RvaeTrainConfig {
        let mut c = if self.rvae_paper_preset {
            beckon_models::RvaeTrainConfig::paper(seed)
        } else {
            beckon_models::RvaeTrainConfig::scaled(self.rvae_epochs, seed)
        };
        if self.rvae_adversarial > 0.0 {
            c.adversarial = Some(beckon_models::AdversarialConfig::new(self.rvae_adversarial, c.epochs));
        }
        c
    }

    /// The RVAE's network configuration.
    pub fn model_config(&self) -> beckon_models::RvaeConfig {
        beckon_models::RvaeConfig::new().with_face_head(self.rvae_face_head).with_d_step_latent(self.rvae_step_latent)
    }
}

impl ModelArgs {
    /// The recipe named by `--recipe`.
    pub fn recipe(&self) -> Option<Recipe> {
        self.recipe.map(Into::into)
    }

    /// These flags over `--recipe`, else over `fallback` (the command's default recipe; `None`:
    /// none), as the library's choices.
    pub fn with_recipe(&self, fallback: Option<Recipe>) -> Choices {
        Choices {
            recipe: self.recipe(),
            arch: self.arch.map(Into::into),
            features: self.features.map(Into::into),
            hidden: self.hidden,
            ff: self.ff,
            epochs: self.epochs,
            batch_size: self.batch_size,
            lr: self.lr,
            weight_decay: self.weight_decay,
            train_stride: self.train_stride,
            patience: self.patience,
            validation_share: self.validation_share,
            tune_threshold: self.tune_threshold,
            calibrate: self.calibrate,
            tune_rule: self.tune_rule,
            tune_gate: self.tune_gate,
            rule_ranking: self.rule_ranking.map(Into::into),
            label_lead_s: self.label_lead_s,
            remedies: RemedyArg::remedies(&self.remedies),
            mirror_share: self.mirror_share,
            mask_below: self.mask_below,
            camera_rates: self.camera_rates.clone(),
            no_camera_rates: self.no_camera_rates,
            stepping: self.stepping.map(Into::into),
            clock_hz: self.clock_hz,
            first_probability: self.first_probability.map(Into::into),
            tau: self.tau,
            seed: self.seed,
        }
        .with_recipe(fallback)
    }
}
