//! Named recipes and the training choices made over them: what `beckon train` and `beckon eval`
//! turn their flags into, so that a library user gets the configuration the commands would.
//! Every choice is named here by the flag that sets it, and every error names that flag.

use beckon_features::FeatureSet;
use beckon_models::{Arch, FirstProbability, Stepping, TemporalConfig, TrainConfig};
use serde::{Deserialize, Serialize};

use crate::rule_trials::RuleRanking;
use crate::stress::Remedy;
use crate::ExperimentConfig;

/// A named set of choices; choices made beside it override it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Recipe {
    /// How models/default.bkn is made: see the `DEFAULT_RECIPE_*` values.
    Default,
    /// The paper's Table I settings: the multimodal Transformer, every training session trained
    /// on, tau 0.5 and the paper's rule (7 of 15 frames).
    Paper,
    /// The paper's settings with each split's training windows rebalanced by MINT-RVAE as the
    /// paper draws it, for the cross-subject and cross-scene protocols.
    Rvae,
}

impl Recipe {
    /// Its name, as `--recipe` takes it and a card records it.
    pub fn name(self) -> &'static str {
        match self {
            Recipe::Default => "default",
            Recipe::Paper => "paper",
            Recipe::Rvae => "rvae",
        }
    }

    /// Refuses `--recipe rvae` where `command` trains without rebalancing.
    pub fn refuse_rebalancing(recipe: Option<Recipe>, command: &str) -> Result<(), RecipeError> {
        match recipe {
            Some(Recipe::Rvae) => Err(RecipeError(format!(
                "--recipe rvae rebalances each split's training windows; `{command}` does not rebalance (use `beckon eval cross-subject` or `cross-scene` with it)"
            ))),
            _ => Ok(()),
        }
    }
}

/// The default recipe's backbone (the shipped model's; models/README.md says how it was chosen).
pub const DEFAULT_RECIPE_ARCH: Arch = Arch::Gru;
/// The default recipe's features.
pub const DEFAULT_RECIPE_FEATURES: FeatureSet = FeatureSet::PoseTrajectory;
/// The default recipe's camera rates (`--camera-rates`): the rates robots' cameras run at, from
/// a loaded Raspberry Pi's 5 fps to a laptop's 30.
pub const DEFAULT_RECIPE_CAMERA_RATES: [u16; 4] = crate::stress::CAMERA_RATES;
/// Whether the default recipe's rule may gate on the path (`--tune-gate`).
pub const DEFAULT_RECIPE_TUNE_GATE: bool = false;
/// How the default recipe ranks its rule's candidates (`--rule-ranking`; models/README.md, "The
/// rule's ranking for a robot").
pub const DEFAULT_RECIPE_RULE_RANKING: RuleRanking = RuleRanking::Deployment;
/// How the default recipe's models are stepped (`--stepping`), on the model clock
/// ([`beckon_core::time::MODEL_CLOCK_HZ`]; models/README.md, "The default at every camera rate"
/// and "The model's clock").
pub const DEFAULT_RECIPE_STEPPING: Stepping = Stepping::Clock;
/// The default recipe's share of validation sessions.
pub const DEFAULT_RECIPE_VALIDATION_SHARE: f64 = 0.2;

/// Epochs and learning rate of a fine-tuning (`train --init`, `eval adaptation`) unless given:
/// two fifths of the epochs at a tenth of the rate, so that a few target sessions move the model
/// without erasing what the source taught it. Chosen by the rule declared in docs/history.md on
/// env1 -> env2, k = 4, 3 seeds, from 10 / 20 / 40 epochs x 1e-4 / 3e-4 / 1e-3 (the rule chosen
/// again after it: trials 0.912, frame AUROC 0.914; the earlier 20 at 3e-4: 0.877, 0.905).
pub const FINE_TUNE_EPOCHS: usize = 40;
/// See [`FINE_TUNE_EPOCHS`].
pub const FINE_TUNE_LR: f64 = 1e-4;
/// Epochs and learning rate of a training from scratch unless given (the paper's).
pub const EPOCHS: usize = 100;
/// See [`EPOCHS`].
pub const LR: f64 = 1e-3;
/// The Transformer's feed-forward width unless given (the paper does not state it).
pub const D_FF: usize = 256;

/// Joint training's share of the training windows for a robot's own sessions beside the
/// source's (`train` with several --data: the later ones together; `eval adaptation`: the k
/// target sessions). Chosen by the rule declared in docs/history.md on env1 -> env2, k = 4, 3
/// seeds (trials 0.930 at 0.5, as at their natural 7 %, with frame AUROC 0.925 against 0.918;
/// 0.25: 0.895).
pub const TARGET_SHARE: f64 = 0.5;

/// Choices that cannot make a configuration, said as the flag that made them.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct RecipeError(String);

/// What a user chose for a model and its training; `None` (or `false`) leaves a choice to the
/// recipe, then to the paper (section V.A).
#[derive(Debug, Clone, PartialEq)]
pub struct Choices {
    /// The recipe applied (after [`Choices::with_recipe`]).
    pub recipe: Option<Recipe>,
    /// Temporal backbone [the paper's: transformer].
    pub arch: Option<Arch>,
    /// Features the model reads [multimodal].
    pub features: Option<FeatureSet>,
    /// Hidden size / Transformer width [the paper's for the backbone and features].
    pub hidden: Option<usize>,
    /// Transformer feed-forward width [`D_FF`].
    pub ff: Option<usize>,
    /// Training epochs [`EPOCHS`; fine-tuning: `FINE_TUNE_EPOCHS`].
    pub epochs: Option<usize>,
    /// Windows per batch.
    pub batch_size: usize,
    /// Adam learning rate [`LR`; fine-tuning: `FINE_TUNE_LR`].
    pub lr: Option<f64>,
    /// L2 weight decay.
    pub weight_decay: f64,
    /// Step between training windows.
    pub train_stride: usize,
    /// Early stopping's patience in epochs.
    pub patience: Option<usize>,
    /// Share of training sessions held out for validation [0].
    pub validation_share: Option<f64>,
    /// Pick tau on the validation sessions.
    pub tune_threshold: bool,
    /// Fit a temperature on the validation sessions.
    pub calibrate: bool,
    /// Choose the engagement rule on the validation sessions.
    pub tune_rule: bool,
    /// The rule's candidates include the approach gates.
    pub tune_gate: bool,
    /// How the rule's candidates are ranked [trials].
    pub rule_ranking: Option<RuleRanking>,
    /// Train on labels whose onsets come this many seconds earlier.
    pub label_lead_s: Option<f64>,
    /// Training-time remedies against another perception stack.
    pub remedies: Vec<Remedy>,
    /// Share of the training tracks mirrored left to right.
    pub mirror_share: f64,
    /// Mask keypoints below this confidence to the box centre.
    pub mask_below: Option<f32>,
    /// Train on the data as cameras at these rates deliver it.
    pub camera_rates: Vec<u16>,
    /// The data as recorded only, even under the default recipe.
    pub no_camera_rates: bool,
    /// How the runtime steps the model [per frame with camera rates, else a clock].
    pub stepping: Option<Stepping>,
    /// The clock's rate, with a clock.
    pub clock_hz: Option<f64>,
    /// When a track's first probability comes [once its window is full].
    pub first_probability: Option<FirstProbability>,
    /// Decision threshold.
    pub tau: f32,
    /// Seeds initialisation, shuffling, splits and draws.
    pub seed: u64,
}

impl Choices {
    /// These choices over `self.recipe`, else over `fallback` (a command's own recipe; `None`:
    /// none); the recipe applied is kept in `recipe`.
    pub fn with_recipe(&self, fallback: Option<Recipe>) -> Self {
        let mut out = self.clone();
        out.recipe = self.recipe.or(fallback);
        if out.recipe == Some(Recipe::Default) {
            out.arch = out.arch.or(Some(DEFAULT_RECIPE_ARCH));
            out.features = out.features.or(Some(DEFAULT_RECIPE_FEATURES));
            out.validation_share = out.validation_share.or(Some(DEFAULT_RECIPE_VALIDATION_SHARE));
            out.tune_rule = true;
            out.calibrate = true;
            out.tune_gate |= DEFAULT_RECIPE_TUNE_GATE;
            out.rule_ranking = out.rule_ranking.or(Some(DEFAULT_RECIPE_RULE_RANKING));
            if out.camera_rates.is_empty() && !out.no_camera_rates {
                out.camera_rates = DEFAULT_RECIPE_CAMERA_RATES.to_vec();
            }
            // As recorded (`--no-camera-rates`) keeps the clock at the data's own rate.
            if !out.no_camera_rates {
                out.stepping = out.stepping.or(Some(DEFAULT_RECIPE_STEPPING));
                if out.stepping == Some(Stepping::Clock) {
                    out.clock_hz = out.clock_hz.or(Some(beckon_core::time::MODEL_CLOCK_HZ));
                }
            }
        }
        out
    }

    /// The backbone chosen, else the paper's.
    pub fn arch(&self) -> Arch {
        self.arch.unwrap_or(Arch::Transformer)
    }

    /// The features chosen, else the paper's.
    pub fn features(&self) -> FeatureSet {
        self.features.unwrap_or(FeatureSet::Multimodal)
    }

    /// The experiment of `arch` reading `features` these choices make.
    pub fn experiment(&self, arch: Arch, features: FeatureSet) -> Result<ExperimentConfig, RecipeError> {
        self.experiment_for(arch, features, false)
    }

    /// As [`Choices::experiment`]; `fine_tuning`: with the defaults of a fine-tuning.
    pub fn experiment_for(&self, arch: Arch, features: FeatureSet, fine_tuning: bool) -> Result<ExperimentConfig, RecipeError> {
        let fail = |s: String| Err(RecipeError(s));
        let (epochs, lr) = if fine_tuning { (FINE_TUNE_EPOCHS, FINE_TUNE_LR) } else { (EPOCHS, LR) };
        let epochs = self.epochs.unwrap_or(epochs);
        if epochs == 0 && !fine_tuning {
            return fail("--epochs 0 trains nothing; it is allowed only when fine-tuning (--init)".into());
        }
        let mut model = TemporalConfig::paper(arch, features).with_d_ff(self.ff.unwrap_or(D_FF));
        if let Some(h) = self.hidden {
            model.d_hidden = h;
            model.n_heads = if h % 4 == 0 { 4 } else { 1 };
        }
        let validation_share = self.validation_share.unwrap_or(0.0);
        if self.tune_gate && !self.tune_rule {
            return fail("--tune-gate needs --tune-rule (the gate is tuned with the rule)".into());
        }
        let uses_validation = [
            ("--tune-threshold", self.tune_threshold),
            ("--tune-rule", self.tune_rule),
            ("--calibrate", self.calibrate),
            ("--patience", self.patience.is_some()),
        ];
        if let Some((flag, _)) = uses_validation.iter().find(|(_, on)| *on && validation_share <= 0.0) {
            let recipe = if self.recipe == Some(Recipe::Default) {
                " (the default recipe tunes on validation sessions; --recipe paper uses none)"
            } else {
                ""
            };
            return fail(format!("{flag} needs --validation-share > 0 (e.g. 0.2){recipe}"));
        }
        let first_probability = self.first_probability.unwrap_or_default();
        if !first_probability.fits(arch) {
            return fail(
                "--first-probability first-step needs a recurrent model (--arch gru or lstm): the Transformer attends over its whole window"
                    .into(),
            );
        }
        if !(0.0..0.9).contains(&validation_share) {
            return fail("--validation-share must be in [0, 0.9)".into());
        }
        let train = TrainConfig {
            epochs,
            batch_size: self.batch_size,
            learning_rate: self.lr.unwrap_or(lr),
            weight_decay: self.weight_decay,
            seed: self.seed,
            patience: self.patience,
            ..TrainConfig::default()
        };
        let as_recorded = self.camera_rates.is_empty() || self.no_camera_rates;
        Ok(ExperimentConfig {
            tau: self.tau,
            tune_threshold: self.tune_threshold,
            validation_share,
            calibrate: self.calibrate,
            tune_rule: self.tune_rule,
            tune_gate: self.tune_gate,
            rule_ranking: self.rule_ranking.unwrap_or(RuleRanking::Trials),
            remedies: self.remedies.clone(),
            mirror_share: self.mirror_share,
            mask_below: self.mask_below,
            camera_rates: if self.no_camera_rates { Vec::new() } else { self.camera_rates.clone() },
            stepping: Some(self.stepping.unwrap_or(if as_recorded { Stepping::Clock } else { Stepping::PerFrame })),
            rate_hz: self.clock_hz,
            label_lead_s: self.label_lead_s.filter(|&l| l > 0.0),
            first_probability,
            ..ExperimentConfig::new(model, features, train, self.train_stride.max(1))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Choices with nothing chosen (the flags' own defaults).
    fn none() -> Choices {
        Choices {
            recipe: None,
            arch: None,
            features: None,
            hidden: None,
            ff: None,
            epochs: None,
            batch_size: 64,
            lr: None,
            weight_decay: 1e-5,
            train_stride: 5,
            patience: None,
            validation_share: None,
            tune_threshold: false,
            calibrate: false,
            tune_rule: false,
            tune_gate: false,
            rule_ranking: None,
            label_lead_s: None,
            remedies: Vec::new(),
            mirror_share: 0.0,
            mask_below: None,
            camera_rates: Vec::new(),
            no_camera_rates: false,
            stepping: None,
            clock_hz: None,
            first_probability: None,
            tau: 0.5,
            seed: 42,
        }
    }

    #[test]
    fn the_default_recipe_makes_the_default_and_a_choice_beside_it_wins() {
        let c = none().with_recipe(Some(Recipe::Default));
        let e = c.experiment(c.arch(), c.features()).unwrap();
        assert_eq!((e.arch, e.features), (Arch::Gru, FeatureSet::PoseTrajectory));
        assert_eq!((e.validation_share, e.tune_rule, e.calibrate, e.tune_gate), (0.2, true, true, false));
        assert_eq!((e.rule_ranking, e.camera_rates.clone()), (RuleRanking::Deployment, vec![30, 15, 10, 5]));
        assert_eq!((e.stepping, e.rate_hz), (Some(Stepping::Clock), Some(beckon_core::time::MODEL_CLOCK_HZ)));
        assert_eq!((e.train.epochs, e.train.learning_rate, e.model.d_ff), (EPOCHS, LR, D_FF));
        // A recipe named beside the fallback wins; a choice beside the recipe wins over it.
        let paper = Choices { recipe: Some(Recipe::Paper), ..none() }.with_recipe(Some(Recipe::Default));
        assert_eq!((paper.recipe, paper.arch(), paper.tune_rule), (Some(Recipe::Paper), Arch::Transformer, false));
        let mine = Choices { arch: Some(Arch::Lstm), no_camera_rates: true, ..none() }.with_recipe(Some(Recipe::Default));
        let e = mine.experiment(mine.arch(), mine.features()).unwrap();
        assert_eq!((e.arch, e.camera_rates.len(), e.stepping, e.rate_hz), (Arch::Lstm, 0, Some(Stepping::Clock), None));
        // The paper's: no validation, per frame only with camera rates.
        let p = none().experiment(Arch::Gru, FeatureSet::Pose).unwrap();
        assert_eq!((p.validation_share, p.tune_rule, p.stepping), (0.0, false, Some(Stepping::Clock)));
        let rated = Choices { camera_rates: vec![10], ..none() }.experiment(Arch::Gru, FeatureSet::Pose).unwrap();
        assert_eq!(rated.stepping, Some(Stepping::PerFrame));
        let tuned = Choices { epochs: None, ..none() }.experiment_for(Arch::Gru, FeatureSet::Pose, true).unwrap();
        assert_eq!((tuned.train.epochs, tuned.train.learning_rate), (FINE_TUNE_EPOCHS, FINE_TUNE_LR));
    }

    #[test]
    fn choices_that_cannot_train_say_the_flag() {
        let err = |c: Choices| c.experiment(c.arch(), c.features()).unwrap_err().to_string();
        assert!(err(Choices { tune_gate: true, ..none() }).starts_with("--tune-gate needs --tune-rule"));
        assert!(err(Choices { calibrate: true, ..none() }).starts_with("--calibrate needs --validation-share > 0"));
        let default_without_validation = Choices { validation_share: Some(0.0), ..none() }.with_recipe(Some(Recipe::Default));
        assert!(err(default_without_validation).ends_with("--recipe paper uses none)"));
        assert!(err(Choices { epochs: Some(0), ..none() }).starts_with("--epochs 0 trains nothing"));
        assert!(err(Choices { validation_share: Some(0.95), ..none() }).contains("[0, 0.9)"));
        let first = Choices { first_probability: Some(FirstProbability::FirstStep), ..none() };
        assert!(err(first).contains("needs a recurrent model"), "the paper's Transformer");
        assert!(Recipe::refuse_rebalancing(Some(Recipe::Rvae), "train").unwrap_err().to_string().contains("`train` does not rebalance"));
        assert!(Recipe::refuse_rebalancing(Some(Recipe::Default), "train").is_ok());
    }
}
