//! Fixed checkpoints scored on data as they are, without training (`beckon eval model`), and the
//! choice of which of several to deploy.

use std::collections::BTreeMap;
use std::path::Path;

use beckon_features::TrackSequence;
use beckon_models::Checkpoint;

use crate::adaptation::{to_deploy, DeployScore};
use crate::protocol::{score_test, session_counts, Scorer};
use crate::report::{ConfigReport, DataFacts, Report};
use crate::stress::Stress;
use crate::{ExperimentConfig, SplitOutcome};

/// What scoring one checkpoint gave.
#[derive(Debug, Clone)]
pub struct ScoredCheckpoint {
    /// Its configuration's key.
    pub key: String,
    /// Its settings, as far as its header states them.
    pub settings: ExperimentConfig,
    /// Every session of the data as one test split.
    pub outcome: SplitOutcome,
    /// The report's sentence on it.
    pub note: String,
}

/// `ckpt` (read from `path`) scored on every one of `seqs`, under each of `stress`.
pub fn score_checkpoint(path: &Path, ckpt: &Checkpoint, seqs: &[TrackSequence], stress: &[Stress], seed: u64) -> ScoredCheckpoint {
    let scorer = Scorer::of_checkpoint(ckpt);
    let tested = score_test(&scorer, seqs, stress, seed);
    let sessions: Vec<String> = session_counts(seqs).into_iter().map(|c| c.0).collect();
    let outcome = SplitOutcome::new(&[], &sessions, &scorer, tested);
    let h = &ckpt.header;
    // A card from before its training settings were recorded: the defaults stand in.
    let train = serde_json::from_value(h.training["settings"].clone()).unwrap_or_default();
    let stride = h.training["train_stride"].as_u64().map_or(5, |s| s as usize);
    let settings = ExperimentConfig {
        tau: h.threshold,
        calibrate: h.temperature.is_some(),
        tune_rule: h.engagement.is_some(),
        mask_below: h.standardiser.mask_below,
        stress: stress.to_vec(),
        ..ExperimentConfig::new(h.model.clone(), h.features, train, stride)
    };
    let rule = h.engagement_rule(None);
    let note = format!(
        "A fixed checkpoint, `{}`, scored without training on every session of the data: every frame with a full 15-frame window at the \
         checkpoint's threshold {}{}, every session and track as an offline trial of its engagement rule ({rule}). Times assume {} \
         fps where recordings have none.",
        path.display(),
        h.threshold,
        h.temperature.map(|t| format!(", probabilities scaled by its temperature {t}")).unwrap_or_default(),
        beckon_core::time::RELEASE_RATE_HZ
    );
    ScoredCheckpoint { key: settings.key(), settings, outcome, note }
}

/// Every checkpoint of `models` ((path, checkpoint), the first the one in service) scored on
/// `seqs`, as one report, and with several the index of the one to deploy
/// ([`to_deploy`]). `seconds` is filled by the caller.
pub fn score_checkpoints(
    models: &[(&Path, &Checkpoint)],
    seqs: &[TrackSequence],
    data: DataFacts,
    stress: &[Stress],
    seed: u64,
    machine: beckon_core::Machine,
) -> (Report, Option<usize>) {
    let mut configs = BTreeMap::new();
    let mut notes = Vec::new();
    let mut keys = Vec::new();
    for (i, &(path, ckpt)) in models.iter().enumerate() {
        let scored = score_checkpoint(path, ckpt, seqs, stress, seed);
        // One model: its configuration names it; several: their files (in order) do.
        let key = if models.len() == 1 {
            scored.key
        } else {
            let stem = path.file_stem().map_or_else(|| "model".into(), |s| s.to_string_lossy().into_owned());
            format!("{}-{stem}/{}", i + 1, scored.key)
        };
        configs.insert(key.clone(), ConfigReport::new(scored.settings, vec![scored.outcome]));
        notes.push(scored.note);
        keys.push(key);
    }
    let deploy = (models.len() > 1).then(|| {
        let scores: Vec<DeployScore> = keys
            .iter()
            .map(|k| {
                let c = &configs[k];
                DeployScore {
                    trial_accuracy: c.trials.sessions.accuracy,
                    false_engagements_per_min: c.trials.false_engagements_per_min,
                    frame_auroc: c.frame_auroc.mean,
                }
            })
            .collect();
        to_deploy(&scores)
    });
    if let Some(best) = deploy {
        notes.push(format!(
            "To deploy: `{}` ({}; the first model stays unless another has a higher trial accuracy, or the same with fewer false \
             engagements per minute, or both the same and a higher frame AUROC).",
            models[best].0.display(),
            if best == 0 { "the model in service" } else { "better than the model in service on these sessions" }
        ));
    }
    let report = Report { protocol: "model".into(), protocol_note: notes.join(" "), data, seed, machine, configs, seconds: 0.0 };
    (report, deploy)
}
