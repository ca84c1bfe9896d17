//! Streaming inference for one track: one new frame in, that frame's intent probability out —
//! exactly the probability the evaluation scores for it (the model's output for the frame as the
//! last of its 15-frame window), so the robot runs what was measured.
//!
//! GRU and LSTM keep their state, one step per frame: 15 recurrent states advance together as a
//! batch of 15, each started at a different frame (row `t mod 15` is reset to zero at frame `t`).
//! At frame `t` the row started at `t - 14` has seen exactly that frame's window, so its output
//! is the window's last-frame output, at the cost of a single batched step. The Transformer
//! keeps a ring of the last 15 frames and attends over it.

use std::collections::VecDeque;

use beckon_features::{FrameVector, Standardiser, WINDOW_LEN};
use burn::nn::LstmState;
use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor, TensorData};

use crate::checkpoint::Checkpoint;
use crate::temporal::{Backbone, TemporalModel};

/// `p` with its logit divided by `temperature`: temperature scaling, monotone, so rankings and
/// AUROC stay as they are.
pub fn temperature_scaled(p: f32, temperature: f64) -> f32 {
    let p = f64::from(p).clamp(1e-7, 1.0 - 1e-7);
    (1.0 / (1.0 + (-(p / (1.0 - p)).ln() / temperature).exp())) as f32
}

/// Per-track streaming state.
#[derive(Debug)]
pub struct Streamer<'a> {
    model: &'a TemporalModel,
    standardiser: &'a Standardiser,
    range: std::ops::Range<usize>,
    temperature: Option<f32>,
    /// Frames pushed so far.
    seen: usize,
    /// Transformer: the last 15 selected, standardised frames.
    ring: VecDeque<Vec<f32>>,
    /// GRU: 15 staggered hidden states `[15, H]`.
    hidden: Option<Tensor<2>>,
    /// LSTM: 15 staggered states.
    lstm: Option<LstmState<2>>,
    device: Device,
}

impl<'a> Streamer<'a> {
    /// A streamer for one track of `checkpoint`'s model.
    pub fn new(checkpoint: &'a Checkpoint) -> Self {
        Self {
            model: &checkpoint.model,
            standardiser: &checkpoint.header.standardiser,
            range: checkpoint.header.features.range(),
            temperature: checkpoint.header.temperature,
            seen: 0,
            ring: VecDeque::with_capacity(WINDOW_LEN),
            hidden: None,
            lstm: None,
            device: Device::flex(),
        }
    }

    /// Frames pushed so far.
    pub fn seen(&self) -> usize {
        self.seen
    }

    /// Pushes the frame vector of the track's newest observation and returns its probability
    /// (temperature-scaled when the checkpoint carries a temperature), or `None` until 15
    /// frames have been seen (no full window yet).
    pub fn push(&mut self, raw: &FrameVector) -> Option<f32> {
        let p = self.push_raw(raw)?;
        Some(match self.temperature {
            Some(t) => temperature_scaled(p, f64::from(t)),
            None => p,
        })
    }

    fn push_raw(&mut self, raw: &FrameVector) -> Option<f32> {
        let mut v = *raw;
        self.standardiser.apply(&mut v);
        let frame = v[self.range.clone()].to_vec();
        let t = self.seen;
        self.seen += 1;
        match &self.model.backbone {
            Backbone::Transformer(_) => self.push_window(frame),
            Backbone::Gru(_) | Backbone::Lstm(_) => self.push_recurrent(frame, t),
        }
    }

    fn push_window(&mut self, frame: Vec<f32>) -> Option<f32> {
        let d = frame.len();
        if self.ring.len() == WINDOW_LEN {
            self.ring.pop_front();
        }
        self.ring.push_back(frame);
        if self.ring.len() < WINDOW_LEN {
            return None;
        }
        let flat: Vec<f32> = self.ring.iter().flatten().copied().collect();
        let x = Tensor::<3>::from_data(TensorData::new(flat, [1, WINDOW_LEN, d]), &self.device);
        let p: Vec<f32> = self.model.probabilities(x).into_data().try_to_vec::<f32>().unwrap_or_default();
        p.last().copied()
    }

    fn push_recurrent(&mut self, frame: Vec<f32>, t: usize) -> Option<f32> {
        let d = frame.len();
        let n = WINDOW_LEN;
        // Row `t mod 15` starts afresh at this frame.
        let start = t % n;
        let keep: Vec<f32> = (0..n).map(|r| if r == start { 0.0 } else { 1.0 }).collect();
        let keep = Tensor::<2>::from_data(TensorData::new(keep, [n, 1]), &self.device);
        let x = Tensor::<3>::from_data(TensorData::new(frame.repeat(n), [n, 1, d]), &self.device);
        let states: Tensor<2> = match &self.model.backbone {
            Backbone::Gru(gru) => {
                let h = self.hidden.take().map(|h| h * keep.clone());
                let out: Tensor<2> = gru.forward(x, h).reshape([n, gru.d_hidden]);
                self.hidden = Some(out.clone());
                out
            }
            Backbone::Lstm(lstm) => {
                let state = self.lstm.take().map(|s| LstmState::new(s.cell * keep.clone(), s.hidden * keep.clone()));
                let (_, state) = lstm.forward(x, state);
                let h = state.hidden.clone();
                self.lstm = Some(state);
                h
            }
            Backbone::Transformer(_) => return None,
        };
        if t + 1 < n {
            return None;
        }
        // The row started 14 frames ago has seen exactly this frame's window.
        let done = (t + 1) % n;
        let [_, width] = states.dims();
        let row = states.slice([done..done + 1, 0..width]);
        let p: Vec<f32> = softmax(self.model.head.forward(row), 1).into_data().try_to_vec::<f32>().unwrap_or_default();
        p.get(1).copied()
    }
}
