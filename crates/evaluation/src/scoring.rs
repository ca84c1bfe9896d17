//! Windows of tracks scored by a model: the one place the evaluation turns tracks into model
//! inputs and probabilities, below the protocols and the rule's trials. Which steps of a track
//! get a probability is decided here, as the runtime's streamer decides it.

use beckon_features::{batch, windows, FeatureSet, Standardiser, TrackSequence, WindowBatch, WindowRef, WINDOW_LEN};
use beckon_models::{predict, FirstProbability, TemporalModel};

/// Per-frame probabilities `[windows * 15]` for stride-1 windows over `seqs`.
pub fn scores(model: &TemporalModel, seqs: &[TrackSequence], st: &Standardiser, set: FeatureSet) -> (Vec<WindowRef>, Vec<f32>) {
    let w = windows(seqs, 1);
    let b = batch(seqs, &w, st, set);
    (w, predict(model, &b))
}

/// Tracks scored as the runtime scores them.
#[derive(Debug, Clone)]
pub struct Scored {
    /// Stride-1 windows over the tracks.
    pub windows: Vec<WindowRef>,
    /// Their outputs, `[windows * 15]` (temperature-scaled when asked).
    pub outputs: Vec<f32>,
    /// Per track and step, the probability the runtime gives that step (`None`: none).
    pub steps: Vec<Vec<Option<f32>>>,
}

impl Scored {
    /// Every step's probability with its label, track by track in step order.
    pub fn frame_scores(&self, seqs: &[TrackSequence]) -> Vec<(f32, bool)> {
        seqs.iter().zip(&self.steps).flat_map(|(s, p)| p.iter().zip(&s.labels).filter_map(|(p, &l)| Some(((*p)?, l)))).collect()
    }

    /// Steps with a probability.
    pub fn scored_steps(&self) -> usize {
        self.steps.iter().map(|s| s.iter().filter(|p| p.is_some()).count()).sum()
    }
}

/// `seqs` scored by `model`, each step's probability as the runtime's streamer gives it: the
/// last output of the step's full window; with [`FirstProbability::FirstStep`], a track's first
/// 14 steps too, each the output at that step of the window started at the track's first step
/// (a recurrent output sees no later step, so a track shorter than a window is scored on its
/// steps padded to one by repeating its last). Probabilities are temperature-scaled with
/// `temperature`.
pub fn scored(
    model: &TemporalModel,
    seqs: &[TrackSequence],
    st: &Standardiser,
    set: FeatureSet,
    temperature: Option<f64>,
    first: FirstProbability,
) -> Scored {
    let calibrated = |p: &mut Vec<f32>| {
        if let Some(t) = temperature {
            p.iter_mut().for_each(|v| *v = crate::calibration::apply_temperature(*v, t));
        }
    };
    let (w, mut outputs) = scores(model, seqs, st, set);
    calibrated(&mut outputs);
    let mut steps: Vec<Vec<Option<f32>>> = seqs.iter().map(|s| vec![None; s.labels.len()]).collect();
    let from_first = first == FirstProbability::FirstStep;
    for (k, wr) in w.iter().enumerate() {
        let out = &outputs[k * WINDOW_LEN..(k + 1) * WINDOW_LEN];
        let track = &mut steps[wr.sequence];
        track[wr.start + WINDOW_LEN - 1] = Some(out[WINDOW_LEN - 1]);
        if from_first && wr.start == 0 {
            for (step, &p) in track.iter_mut().zip(&out[..WINDOW_LEN - 1]) {
                *step = Some(p);
            }
        }
    }
    if from_first {
        let short: Vec<usize> = (0..seqs.len()).filter(|&i| (1..WINDOW_LEN).contains(&seqs[i].features.len())).collect();
        if !short.is_empty() {
            let dims = set.dims();
            let mut inputs = Vec::with_capacity(short.len() * WINDOW_LEN * dims);
            for &i in &short {
                let f = &seqs[i].features;
                for t in 0..WINDOW_LEN {
                    let mut v = f[t.min(f.len() - 1)];
                    st.apply(&mut v);
                    set.select_into(&v, &mut inputs);
                }
            }
            let padded = WindowBatch { inputs, frame_labels: vec![0; short.len() * WINDOW_LEN], dims };
            let mut p = predict(model, &padded);
            calibrated(&mut p);
            for (k, &i) in short.iter().enumerate() {
                for (step, &v) in steps[i].iter_mut().zip(&p[k * WINDOW_LEN..(k + 1) * WINDOW_LEN]) {
                    *step = Some(v);
                }
            }
        }
    }
    Scored { windows: w, outputs, steps }
}
