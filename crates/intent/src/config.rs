//! What a checkpoint's model is: the backbone and its sizes (the paper's section V.A). The
//! trainer builds its modules from this; the live model reads its weights by it.

use beckon_features::{FeatureSet, WINDOW_LEN};
use serde::{Deserialize, Serialize};

/// Which temporal backbone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Arch {
    /// One GRU layer + linear head.
    Gru,
    /// One LSTM layer + linear head.
    Lstm,
    /// One Transformer encoder block with learnable positions + LayerNorm + linear head.
    Transformer,
}

impl Arch {
    /// Lower-case name, as flags and reports spell it.
    pub fn name(self) -> &'static str {
        match self {
            Arch::Gru => "gru",
            Arch::Lstm => "lstm",
            Arch::Transformer => "transformer",
        }
    }
}

/// A temporal model's backbone and sizes. Each model maps a window `[batch, 15, d_input]` to
/// intent logits for every frame, `[batch, 15, 2]`. Serialised as checkpoints have always
/// stored it (every field by name; the defaulted ones may be absent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TemporalConfig {
    /// The backbone.
    pub arch: Arch,
    /// Values per frame (51 pose, 7 emotion, 58 multimodal, ...).
    pub d_input: usize,
    /// Recurrent hidden size, or the Transformer's model width.
    pub d_hidden: usize,
    /// Frames per window (the positional table's length) [default: 15].
    #[serde(default = "default_window_len")]
    pub window_len: usize,
    /// Transformer feed-forward width [default: 256].
    #[serde(default = "default_d_ff")]
    pub d_ff: usize,
    /// Transformer attention heads [default: 4].
    #[serde(default = "default_n_heads")]
    pub n_heads: usize,
    /// Transformer dropout, in training only [default: 0.1].
    #[serde(default = "default_dropout")]
    pub dropout: f64,
}

fn default_window_len() -> usize {
    WINDOW_LEN
}
fn default_d_ff() -> usize {
    256
}
fn default_n_heads() -> usize {
    4
}
fn default_dropout() -> f64 {
    0.1
}

/// Largest width a checkpoint may declare: far above any model here, far below what would
/// exhaust memory before the weights are even read.
pub const MAX_WIDTH: usize = 8192;

impl TemporalConfig {
    /// `arch` reading `d_input` values per frame with width `d_hidden`; the rest at their defaults.
    pub fn new(arch: Arch, d_input: usize, d_hidden: usize) -> Self {
        Self {
            arch,
            d_input,
            d_hidden,
            window_len: default_window_len(),
            d_ff: default_d_ff(),
            n_heads: default_n_heads(),
            dropout: default_dropout(),
        }
    }

    /// With `window_len` frames per window.
    pub fn with_window_len(self, window_len: usize) -> Self {
        Self { window_len, ..self }
    }

    /// With a Transformer feed-forward width of `d_ff`.
    pub fn with_d_ff(self, d_ff: usize) -> Self {
        Self { d_ff, ..self }
    }

    /// With `n_heads` Transformer attention heads.
    pub fn with_n_heads(self, n_heads: usize) -> Self {
        Self { n_heads, ..self }
    }

    /// With Transformer dropout `dropout` in training.
    pub fn with_dropout(self, dropout: f64) -> Self {
        Self { dropout, ..self }
    }

    /// Why these sizes cannot make a model, if they cannot: zero or absurd widths, heads that
    /// do not divide the width, a dropout outside [0, 1).
    pub fn problem(&self) -> Option<String> {
        let widths = [("d_input", self.d_input), ("d_hidden", self.d_hidden), ("d_ff", self.d_ff), ("n_heads", self.n_heads)];
        if let Some((name, v)) = widths.iter().find(|(_, v)| !(1..=MAX_WIDTH).contains(v)) {
            return Some(format!("{name} = {v} is not in 1..={MAX_WIDTH}"));
        }
        if self.arch == Arch::Transformer && !self.d_hidden.is_multiple_of(self.n_heads) {
            return Some(format!("{} heads do not divide d_hidden {}", self.n_heads, self.d_hidden));
        }
        if self.window_len != WINDOW_LEN {
            return Some(format!("window_len {} is not {WINDOW_LEN}", self.window_len));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Some(format!("dropout {} is not in [0, 1)", self.dropout));
        }
        None
    }

    /// The paper's sizes: H = 96 for multimodal GRU/LSTM, 256 pose-only, 16 emotion-only;
    /// the Transformer is 256 wide for pose and multimodal (16 for emotion-only). With the
    /// geometry values (beyond the paper), the multimodal sizes.
    pub fn paper(arch: Arch, features: FeatureSet) -> Self {
        let d_hidden = match (arch, features) {
            (_, FeatureSet::Emotion) => 16,
            (Arch::Transformer, _) | (_, FeatureSet::Pose) => 256,
            (_, FeatureSet::PoseGeometry | FeatureSet::PoseTrajectory) => 256,
            (_, FeatureSet::Multimodal | FeatureSet::MultimodalGeometry | FeatureSet::MultimodalTrajectory) => 96,
        };
        let d_input = features.dims();
        // Four heads must divide the width.
        let n_heads = if d_hidden % 4 == 0 { 4 } else { 1 };
        Self::new(arch, d_input, d_hidden).with_n_heads(n_heads)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The header's `model` as checkpoints store it: every field by name, in this order, and a
    /// file written before a defaulted field existed still reads.
    #[test]
    fn the_config_reads_and_writes_as_checkpoints_store_it() {
        let json = r#"{"arch":"gru","d_input":63,"d_hidden":256,"window_len":15,"d_ff":256,"n_heads":4,"dropout":0.1}"#;
        let cfg: TemporalConfig = serde_json::from_str(json).unwrap();
        assert_eq!(cfg, TemporalConfig::new(Arch::Gru, 63, 256));
        assert_eq!(serde_json::to_string(&cfg).unwrap(), json);
        let short: TemporalConfig = serde_json::from_str(r#"{"arch":"lstm","d_input":7,"d_hidden":16}"#).unwrap();
        assert_eq!(short, TemporalConfig::new(Arch::Lstm, 7, 16));
        assert!(serde_json::from_str::<TemporalConfig>(r#"{"arch":"rnn","d_input":7,"d_hidden":16}"#).is_err());
    }

    #[test]
    fn impossible_sizes_are_named() {
        let wide = TemporalConfig::new(Arch::Gru, 58, MAX_WIDTH + 1);
        assert!(wide.problem().unwrap().contains("d_hidden"));
        let heads = TemporalConfig::new(Arch::Transformer, 58, 30).with_n_heads(4);
        assert!(heads.problem().unwrap().contains("heads"));
        assert_eq!(TemporalConfig::paper(Arch::Transformer, FeatureSet::Multimodal).problem(), None);
    }
}
