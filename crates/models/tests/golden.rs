//! Golden tests: Beckon's LSTM and Transformer models, with weights copied from PyTorch modules,
//! give PyTorch's literal outputs (`fixtures/golden_torch.json`, written by
//! `scripts/golden_torch.py` with torch 2.15: nn.LSTM, nn.TransformerEncoderLayer with GELU and
//! post-norm, nn.LayerNorm, nn.Linear). As burn's `test_gru_against_pytorch` pins nn.GRU.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::collections::BTreeMap;

use beckon_models::{Arch, Backbone, TemporalConfig, TemporalInit, TemporalModel};
use burn::module::Param;
use burn::nn::{LayerNorm, Linear};
use burn::tensor::{Device, Tensor, TensorData};
use serde::Deserialize;

#[derive(Deserialize)]
struct Flat {
    shape: Vec<usize>,
    values: Vec<f32>,
}

#[derive(Deserialize)]
struct Case {
    parameters: BTreeMap<String, Flat>,
    input: Flat,
    logits: Flat,
    probabilities: Flat,
}

#[derive(Deserialize)]
struct Golden {
    cases: BTreeMap<String, Case>,
}

fn golden() -> Golden {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/golden_torch.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn tensor<const D: usize>(values: Vec<f32>, shape: [usize; D]) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values, shape), &Device::flex())
}

/// Rows `rows` of a PyTorch `[out, in]` weight, as burn's `[in, out]`.
fn transposed(w: &Flat, rows: std::ops::Range<usize>) -> Tensor<2> {
    let cols = w.shape[1];
    let mut out = vec![0f32; rows.len() * cols];
    for (r, row) in rows.clone().enumerate() {
        for c in 0..cols {
            out[c * rows.len() + r] = w.values[row * cols + c];
        }
    }
    tensor(out, [cols, rows.len()])
}

fn set_linear(l: &mut Linear, w: &Flat, b: &Flat, rows: std::ops::Range<usize>) {
    l.weight = Param::from_tensor(transposed(w, rows.clone()));
    l.bias = Some(Param::from_tensor(tensor(b.values[rows.clone()].to_vec(), [rows.len()])));
}

fn set_norm(n: &mut LayerNorm, w: &Flat, b: &Flat) {
    n.gamma = Param::from_tensor(tensor(w.values.clone(), [w.values.len()]));
    n.beta = Some(Param::from_tensor(tensor(b.values.clone(), [b.values.len()])));
}

fn input(case: &Case) -> Tensor<3> {
    let s = &case.input.shape;
    tensor(case.input.values.clone(), [s[0], s[1], s[2]])
}

fn assert_close(ours: Tensor<3>, want: &Flat, what: &str) {
    assert_eq!(ours.dims().to_vec(), want.shape, "{what}: shape");
    let ours: Vec<f32> = ours.into_data().try_to_vec::<f32>().unwrap();
    let worst = ours.iter().zip(&want.values).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(worst < 2e-5, "{what}: largest difference {worst} from PyTorch\nours  {ours:?}\ntorch {:?}", want.values);
}

fn probabilities_close(model: &TemporalModel, case: &Case, what: &str) {
    let p = model.probabilities(input(case)).unsqueeze_dim::<3>(2);
    let mut want_shape = case.probabilities.shape.clone();
    want_shape.push(1);
    assert_close(p, &Flat { shape: want_shape, values: case.probabilities.values.clone() }, what);
}

#[test]
fn lstm_model_against_pytorch() {
    let g = golden();
    let case = &g.cases["lstm"];
    let p = &case.parameters;
    let h = p["lstm.weight_hh_l0"].shape[1];
    let d = p["lstm.weight_ih_l0"].shape[1];
    let mut model = TemporalConfig::new(Arch::Lstm, d, h).init(&Device::flex());
    let Backbone::Lstm(lstm) = &mut model.backbone else { panic!("an LSTM model") };
    // PyTorch stacks the gates as (input, forget, cell, output), each h rows.
    let forget = lstm.forget_gate.as_mut().unwrap();
    for (gate, k) in [(&mut lstm.input_gate, 0), (forget, 1), (&mut lstm.cell_gate, 2), (&mut lstm.output_gate, 3)] {
        set_linear(&mut gate.input_transform, &p["lstm.weight_ih_l0"], &p["lstm.bias_ih_l0"], k * h..(k + 1) * h);
        set_linear(&mut gate.hidden_transform, &p["lstm.weight_hh_l0"], &p["lstm.bias_hh_l0"], k * h..(k + 1) * h);
    }
    set_linear(&mut model.head, &p["head.weight"], &p["head.bias"], 0..2);
    assert_close(model.forward(input(case)), &case.logits, "LSTM logits");
    probabilities_close(&model, case, "LSTM probabilities");
    // The live path's hand-written LSTM step on the same weights, read back from the bytes a
    // checkpoint holds: each frame's probability after the frames before it, as PyTorch's.
    let live = beckon_models::live_model(&model, &TemporalConfig::new(Arch::Lstm, d, h)).unwrap();
    let [sequences, steps, _] = case.input.shape[..] else { panic!("[batch, seq, d] input") };
    for s in 0..sequences {
        let frames = &case.input.values[s * steps * d..(s + 1) * steps * d];
        let ours: Vec<f32> = live.window_probabilities(frames).into_iter().map(|p| p.unwrap()).collect();
        let want = &case.probabilities.values[s * steps..(s + 1) * steps];
        let worst = ours.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(worst < 2e-5, "live LSTM, sequence {s}: largest difference {worst} from PyTorch\nours  {ours:?}\ntorch {want:?}");
    }
}

#[test]
fn transformer_model_against_pytorch() {
    let g = golden();
    let case = &g.cases["transformer"];
    let p = &case.parameters;
    let (m, d) = (p["embed.weight"].shape[0], p["embed.weight"].shape[1]);
    let (ff, window) = (p["encoder.linear1.weight"].shape[0], p["positions"].shape[0]);
    let cfg = TemporalConfig::new(Arch::Transformer, d, m).with_d_ff(ff).with_n_heads(2).with_window_len(window).with_dropout(0.0);
    let mut model = cfg.init(&Device::flex());
    let Backbone::Transformer(t) = &mut model.backbone else { panic!("a Transformer model") };
    set_linear(&mut t.embed, &p["embed.weight"], &p["embed.bias"], 0..m);
    t.positions = Param::from_tensor(tensor(p["positions"].values.clone(), [window, m]));
    let layer = &mut t.encoder.layers[0];
    // PyTorch's in_proj stacks query, key and value, m rows each.
    let (w, b) = (&p["encoder.self_attn.in_proj_weight"], &p["encoder.self_attn.in_proj_bias"]);
    set_linear(&mut layer.mha.query, w, b, 0..m);
    set_linear(&mut layer.mha.key, w, b, m..2 * m);
    set_linear(&mut layer.mha.value, w, b, 2 * m..3 * m);
    set_linear(&mut layer.mha.output, &p["encoder.self_attn.out_proj.weight"], &p["encoder.self_attn.out_proj.bias"], 0..m);
    set_linear(&mut layer.pwff.linear_inner, &p["encoder.linear1.weight"], &p["encoder.linear1.bias"], 0..ff);
    set_linear(&mut layer.pwff.linear_outer, &p["encoder.linear2.weight"], &p["encoder.linear2.bias"], 0..m);
    // Post-norm: burn's norm_1 follows attention (PyTorch's norm1), norm_2 the feed-forward.
    set_norm(&mut layer.norm_1, &p["encoder.norm1.weight"], &p["encoder.norm1.bias"]);
    set_norm(&mut layer.norm_2, &p["encoder.norm2.weight"], &p["encoder.norm2.bias"]);
    set_norm(&mut t.norm, &p["norm.weight"], &p["norm.bias"]);
    set_linear(&mut model.head, &p["head.weight"], &p["head.bias"], 0..2);
    assert_close(model.forward(input(case)), &case.logits, "Transformer logits");
    probabilities_close(&model, case, "Transformer probabilities");
}
