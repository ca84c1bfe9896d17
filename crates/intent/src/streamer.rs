//! Streaming inference for one track: one new frame in, that frame's intent probability out —
//! exactly the probability the evaluation scores for it (the model's output for the frame as the
//! last of its 15-frame window), so the robot runs what was measured.
//!
//! GRU and LSTM keep their state, one step per frame: 15 recurrent states advance together as a
//! batch of 15, each started at a different frame (row `t mod 15` is reset to zero at frame `t`).
//! At frame `t` the row started at `t - 14` has seen exactly that frame's window, so its output
//! is the window's last-frame output, at the cost of a single batched step. The Transformer
//! keeps the last 15 frames' cached parts and attends over them.

use std::collections::VecDeque;

use beckon_features::{FrameVector, WINDOW_LEN};

use crate::checkpoint::{FirstProbability, LiveCheckpoint};
use crate::step::LiveModel;

/// `p` with its logit divided by `temperature`: temperature scaling, monotone, so rankings and
/// AUROC stay as they are.
pub fn temperature_scaled(p: f32, temperature: f64) -> f32 {
    let p = f64::from(p).clamp(1e-7, 1.0 - 1e-7);
    (1.0 / (1.0 + (-(p / (1.0 - p)).ln() / temperature).exp())) as f32
}

/// Per-track streaming state.
#[derive(Debug)]
pub struct Streamer<'a> {
    checkpoint: &'a LiveCheckpoint,
    /// Frames pushed so far.
    seen: usize,
    /// GRU / LSTM: 15 staggered hidden states `[15][H]`.
    states: Vec<f32>,
    /// LSTM: their cells `[15][H]`.
    cells: Vec<f32>,
    /// Transformer: the last 15 frames' cached parts.
    cached: VecDeque<Vec<f32>>,
}

impl<'a> Streamer<'a> {
    /// A streamer for one track of `checkpoint`'s model.
    pub fn new(checkpoint: &'a LiveCheckpoint) -> Self {
        let rows = |h: usize| vec![0.0; WINDOW_LEN * h];
        let (states, cells) = match &checkpoint.model {
            LiveModel::Gru(g) => (rows(g.h), Vec::new()),
            LiveModel::Lstm(l) => (rows(l.h), rows(l.h)),
            LiveModel::Transformer(_) => (Vec::new(), Vec::new()),
        };
        Self { checkpoint, seen: 0, states, cells, cached: VecDeque::with_capacity(WINDOW_LEN) }
    }

    /// Frames pushed so far.
    pub fn seen(&self) -> usize {
        self.seen
    }

    /// Pushes the frame vector of the track's newest observation and returns its probability
    /// (temperature-scaled when the checkpoint carries a temperature), or `None` until 15
    /// frames have been seen (no full window yet) unless the checkpoint gives one from the
    /// first step ([`FirstProbability::FirstStep`]).
    pub fn push(&mut self, raw: &FrameVector) -> Option<f32> {
        let header = &self.checkpoint.header;
        let mut v = *raw;
        header.standardiser.apply(&mut v);
        let mut frame = Vec::with_capacity(header.features.dims());
        header.features.select_into(&v, &mut frame);
        let t = self.seen;
        self.seen += 1;
        let read = self.row_to_read(t);
        let n = WINDOW_LEN;
        let p = match &self.checkpoint.model {
            LiveModel::Transformer(w) => {
                if self.cached.len() == n {
                    self.cached.pop_front();
                }
                self.cached.push_back(w.frame(&frame));
                (self.cached.len() == n).then(|| w.probability(&self.cached))
            }
            LiveModel::Gru(w) => {
                // Row `t mod 15` starts afresh at this frame.
                let (h, start) = (w.h, t % n);
                self.states[start * h..(start + 1) * h].fill(0.0);
                w.gru_step(&frame, &mut self.states);
                read.map(|done| w.probability(&self.states[done * h..(done + 1) * h]))
            }
            LiveModel::Lstm(w) => {
                let (h, start) = (w.h, t % n);
                self.states[start * h..(start + 1) * h].fill(0.0);
                self.cells[start * h..(start + 1) * h].fill(0.0);
                w.lstm_step(&frame, &mut self.states, &mut self.cells);
                read.map(|done| w.probability(&self.states[done * h..(done + 1) * h]))
            }
        }?;
        Some(match header.temperature {
            Some(temperature) => temperature_scaled(p, f64::from(temperature)),
            None => p,
        })
    }

    /// The staggered row whose state is step `t`'s output: from step 14 on, the row started 14
    /// steps ago, which has seen exactly this step's window; before, with
    /// [`FirstProbability::FirstStep`], row 0, started at the track's first step.
    fn row_to_read(&self, t: usize) -> Option<usize> {
        if t + 1 >= WINDOW_LEN {
            Some((t + 1) % WINDOW_LEN)
        } else {
            (self.checkpoint.header.first_probability == FirstProbability::FirstStep).then_some(0)
        }
    }
}
