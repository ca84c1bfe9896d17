//! Streaming inference for one track: one new frame in, that frame's intent probability out.
//!
//! The default keeps the last 15 standardised frames in a ring and runs the model over them, so
//! the probability is exactly what the evaluation scores for that frame (its output as the last
//! frame of its window) — the robot runs what was measured. GRU and LSTM can instead carry their
//! recurrent state from frame to frame (`stateful`), one step per frame; after 15 frames that
//! state has seen more history than any training window, so it is offered, not the default.

use std::collections::VecDeque;

use beckon_features::{FrameVector, Standardiser, WINDOW_LEN};
use burn::nn::LstmState;
use burn::tensor::{Device, Tensor, TensorData};

use crate::checkpoint::Checkpoint;
use crate::temporal::TemporalModel;

/// Per-track streaming state.
#[derive(Debug)]
pub struct Streamer<'a> {
    model: &'a TemporalModel,
    standardiser: &'a Standardiser,
    range: std::ops::Range<usize>,
    ring: VecDeque<Vec<f32>>,
    stateful: bool,
    hidden: Option<Tensor<2>>,
    lstm: Option<LstmState<2>>,
    device: Device,
}

impl<'a> Streamer<'a> {
    /// A streamer for `checkpoint` with the window semantics of the evaluation.
    pub fn new(checkpoint: &'a Checkpoint) -> Self {
        Self::with_mode(checkpoint, false)
    }

    /// As [`new`](Self::new); `stateful` carries GRU/LSTM state instead (ignored by the Transformer).
    pub fn with_mode(checkpoint: &'a Checkpoint, stateful: bool) -> Self {
        let stateful = stateful && checkpoint.model.transformer.is_none();
        Self {
            model: &checkpoint.model,
            standardiser: &checkpoint.header.standardiser,
            range: checkpoint.header.features.range(),
            ring: VecDeque::with_capacity(WINDOW_LEN),
            stateful,
            hidden: None,
            lstm: None,
            device: Device::flex(),
        }
    }

    /// Frames seen so far, up to 15.
    pub fn filled(&self) -> usize {
        self.ring.len()
    }

    /// Pushes the frame vector of the track's newest observation and returns its probability,
    /// or `None` until 15 frames have been seen (no full window yet).
    pub fn push(&mut self, raw: &FrameVector) -> Option<f32> {
        let mut v = *raw;
        self.standardiser.apply(&mut v);
        let frame = v[self.range.clone()].to_vec();
        let d = frame.len();
        if self.ring.len() == WINDOW_LEN {
            self.ring.pop_front();
        }
        self.ring.push_back(frame.clone());

        if self.stateful {
            let x = Tensor::<3>::from_data(TensorData::new(frame, [1, 1, d]), &self.device);
            let out = if let Some(gru) = &self.model.gru {
                let y = gru.forward(x, self.hidden.take());
                let h: Tensor<2> = y.reshape([1, gru.d_hidden]);
                self.hidden = Some(h.clone());
                h
            } else if let Some(lstm) = &self.model.lstm {
                let (_, state) = lstm.forward(x, self.lstm.take());
                let h = state.hidden.clone();
                self.lstm = Some(state);
                h
            } else {
                return None;
            };
            let logits = self.model.head.forward(out);
            let p: Vec<f32> = burn::tensor::activation::softmax(logits, 1).into_data().try_to_vec::<f32>().unwrap_or_default();
            return (self.ring.len() == WINDOW_LEN).then(|| p.get(1).copied()).flatten();
        }

        if self.ring.len() < WINDOW_LEN {
            return None;
        }
        let flat: Vec<f32> = self.ring.iter().flatten().copied().collect();
        let x = Tensor::<3>::from_data(TensorData::new(flat, [1, WINDOW_LEN, d]), &self.device);
        let p: Vec<f32> = self.model.probabilities(x).into_data().try_to_vec::<f32>().unwrap_or_default();
        p.last().copied()
    }
}
