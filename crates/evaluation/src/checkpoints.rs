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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a test fails loudly on purpose
    use super::*;
    use beckon_features::FRAME_DIMS;

    /// Four sessions of one 40-step track each, two with intent from step 10.
    fn sequences() -> Vec<TrackSequence> {
        (0..4)
            .map(|s| {
                let features =
                    (0..40).map(|i| std::array::from_fn(|j| ((i * 7 + j * 3 + s) % 11) as f32 / 11.0)).collect::<Vec<[f32; FRAME_DIMS]>>();
                let labels = (0..40).map(|i| s % 2 == 0 && i >= 10).collect();
                TrackSequence::of_frames(&format!("s{s}"), 1, (0..40).collect(), features, labels)
            })
            .collect()
    }

    fn facts() -> DataFacts {
        DataFacts { dir: "t".into(), format: "t".into(), frames: 160, sessions: 4, test_data: None, tracks: 4, windows_stride_1: 104 }
    }

    #[test]
    fn one_checkpoint_is_named_by_its_configuration_several_by_their_files_and_the_first_stays_on_a_tie() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default.bkn");
        let ckpt = beckon_models::checkpoint::load(&path).unwrap();
        let seqs = sequences();
        let machine = || beckon_core::Machine::this(1);
        let (one, deploy) = score_checkpoints(&[(&path, &ckpt)], &seqs, facts(), &[], 1, machine());
        assert_eq!(deploy, None);
        let key = one.configs.keys().next().unwrap().clone();
        assert_eq!((one.configs.len(), key.as_str()), (1, "gru/pose-trajectory"));
        assert!(one.protocol_note.contains("default.bkn") && !one.protocol_note.contains("To deploy"));
        let (two, deploy) = score_checkpoints(&[(&path, &ckpt), (&path, &ckpt)], &seqs, facts(), &[], 1, machine());
        assert_eq!(deploy, Some(0), "the same model twice: the one in service stays");
        assert_eq!(two.configs.keys().cloned().collect::<Vec<_>>(), ["1-default/gru/pose-trajectory", "2-default/gru/pose-trajectory"]);
        assert!(two.protocol_note.ends_with("or both the same and a higher frame AUROC)."));
        // Both copies scored alike, each on every session as one test split.
        let (a, b) = (&two.configs["1-default/gru/pose-trajectory"], &two.configs["2-default/gru/pose-trajectory"]);
        assert_eq!(a.splits[0].test_sessions, ["s0", "s1", "s2", "s3"]);
        assert_eq!(a.frame_auroc.mean.to_bits(), b.frame_auroc.mean.to_bits());
    }
}
