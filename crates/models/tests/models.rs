//! Models as the rest of Beckon uses them: the GRU against PyTorch's equations, checkpoints that
//! round-trip and refuse the wrong layout, and streaming that equals window evaluation.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_features::{batch, windows, FeatureSet, Standardiser, TrackSequence};
use beckon_intent::Streamer;
use beckon_models::checkpoint::{self, CheckpointHeader};
use beckon_models::{predict, train, Arch, SplitMix64, TemporalConfig, TemporalInit, TrainConfig};
use burn::tensor::{Distribution, Tensor};

fn values<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    t.into_data().try_to_vec::<f32>().unwrap().into_iter().map(f64::from).collect()
}

/// PyTorch's GRU (torch.nn.GRU docs), written out in f64 from burn's weights, which burn stores
/// as `[d_in, d_out]` (x @ W):
/// r = s(x Wir + bir + h Whr + bhr), z = s(x Wiz + biz + h Whz + bhz),
/// n = tanh(x Win + bin + r * (h Whn + bhn)), h' = (1 - z) n + z h.
#[test]
fn burn_gru_follows_pytorch_equations() {
    let (d, h, t) = (5, 4, 6);
    let (model, x) = beckon_models::with_seed(3, |dev| {
        (TemporalConfig::new(Arch::Gru, d, h).init(dev), Tensor::<3>::random([1, t, d], Distribution::Normal(0.0, 1.0), dev))
    });
    let beckon_models::Backbone::Gru(gru) = &model.backbone else { panic!("a GRU model") };
    let ours = values(gru.forward(x.clone(), None));
    let xs = values(x);
    let lin = |l: &burn::nn::Linear| (values(l.weight.val()), values(l.bias.as_ref().unwrap().val()));
    let gates = [&gru.reset_gate, &gru.update_gate, &gru.new_gate].map(|g| (lin(&g.input_transform), lin(&g.hidden_transform)));
    let affine =
        |w: &(Vec<f64>, Vec<f64>), v: &[f64], j: usize, n_in: usize| w.1[j] + (0..n_in).map(|i| v[i] * w.0[i * h + j]).sum::<f64>();
    let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
    let mut state = vec![0.0; h];
    for step in 0..t {
        let xt = &xs[step * d..(step + 1) * d];
        let mut next = vec![0.0; h];
        for j in 0..h {
            let r = sig(affine(&gates[0].0, xt, j, d) + affine(&gates[0].1, &state, j, h));
            let z = sig(affine(&gates[1].0, xt, j, d) + affine(&gates[1].1, &state, j, h));
            let n = (affine(&gates[2].0, xt, j, d) + r * affine(&gates[2].1, &state, j, h)).tanh();
            next[j] = (1.0 - z) * n + z * state[j];
        }
        state = next;
        for j in 0..h {
            assert!((ours[step * h + j] - state[j]).abs() < 1e-5, "step {step} unit {j}: {} vs {}", ours[step * h + j], state[j]);
        }
    }
}

fn toy_sequences() -> Vec<TrackSequence> {
    let mut rng = SplitMix64::new(4);
    (0..6)
        .map(|s| {
            let labels: Vec<bool> = (0..30).map(|t| s % 2 == 1 && t >= 12).collect();
            let features = labels
                .iter()
                .map(|&l| std::array::from_fn(|i| rng.below(100) as f32 / 100.0 + if l && i == 3 { 1.0 } else { 0.0 }))
                .collect();
            TrackSequence::of_frames(&format!("s{s}"), 1, (0..30).collect(), features, labels)
        })
        .collect()
}

fn trained(arch: Arch) -> (beckon_models::TemporalModel, Standardiser, TemporalConfig) {
    let seqs = toy_sequences();
    let st = Standardiser::fit(seqs.iter().flat_map(|s| &s.features)).unwrap();
    let b = batch(&seqs, &windows(&seqs, 2), &st, FeatureSet::Multimodal);
    let cfg = TemporalConfig::paper(arch, FeatureSet::Multimodal).with_d_ff(64);
    let cfg = if arch == Arch::Transformer { TemporalConfig { d_hidden: 32, ..cfg } } else { cfg };
    let t = train(&cfg, &b, None, &TrainConfig { epochs: 3, ..TrainConfig::default() }, &mut |_| {}).unwrap();
    (t.model, st, cfg)
}

#[test]
fn checkpoints_round_trip_and_refuse_the_wrong_layout() {
    let (model, st, cfg) = trained(Arch::Lstm);
    let dir = std::env::temp_dir().join(format!("beckon-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.bkn");
    let header = CheckpointHeader::new(cfg, FeatureSet::Multimodal, st, 0.42, serde_json::json!({"test": true}));
    checkpoint::save(&path, &header, &model).unwrap();
    let back = checkpoint::load(&path).unwrap();
    assert_eq!(back.header, header);
    let seqs = toy_sequences();
    let b = batch(&seqs, &windows(&seqs, 1), &header.standardiser, FeatureSet::Multimodal);
    assert_eq!(predict(&model, &b), predict(&back.model, &b), "reloaded weights give identical outputs");

    // Another feature layout, a truncated file, a foreign file: errors, never a guess.
    let bytes = std::fs::read(&path).unwrap();
    // Same length, so only the header's layout string changes.
    let mut other = bytes.clone();
    let at = other.windows(15).position(|w| w == b"beckon-frame-v4").unwrap();
    other[at + 14] = b'9';
    std::fs::write(dir.join("layout.bkn"), &other).unwrap();
    let e = checkpoint::load(&dir.join("layout.bkn")).unwrap_err().to_string();
    assert!(e.contains("feature layout"), "{e}");
    std::fs::write(dir.join("cut.bkn"), &bytes[..bytes.len() / 2]).unwrap();
    assert!(checkpoint::load(&dir.join("cut.bkn")).is_err());
    // A header whose sizes would exhaust memory, or whose rule cannot work: refused before any
    // allocation.
    let with_header = |edit: &dyn Fn(&mut serde_json::Value)| {
        let magic = b"BECKON-CHECKPOINT\n".len();
        let len = u64::from_le_bytes(bytes[magic + 4..magic + 12].try_into().unwrap()) as usize;
        let mut h: serde_json::Value = serde_json::from_slice(&bytes[magic + 12..magic + 12 + len]).unwrap();
        edit(&mut h);
        let json = serde_json::to_vec(&h).unwrap();
        let mut out = bytes[..magic + 4].to_vec();
        out.extend_from_slice(&(json.len() as u64).to_le_bytes());
        out.extend_from_slice(&json);
        out.extend_from_slice(&bytes[magic + 12 + len..]);
        out
    };
    std::fs::write(dir.join("huge.bkn"), with_header(&|h| h["model"]["d_hidden"] = serde_json::json!(1u64 << 40))).unwrap();
    let e = checkpoint::load(&dir.join("huge.bkn")).unwrap_err().to_string();
    assert!(e.contains("d_hidden") && e.contains("huge.bkn"), "{e}");
    let bad_rule = with_header(&|h| {
        h["engagement"] = serde_json::json!({"tau": 0.5, "release_tau": 0.5, "engage_s": 0.5, "window_s": 0.25, "release_s": 0.4})
    });
    std::fs::write(dir.join("rule.bkn"), bad_rule).unwrap();
    assert!(checkpoint::load(&dir.join("rule.bkn")).unwrap_err().to_string().contains("engagement rule"));
    std::fs::write(dir.join("x.bkn"), b"PK\x03\x04 not ours").unwrap();
    assert!(checkpoint::load(&dir.join("x.bkn")).unwrap_err().to_string().contains("bad magic"));
    // Cut in its weights: said in words, not in Rust's debug text.
    std::fs::write(dir.join("cut.bkn"), &bytes[..bytes.len() - 64]).unwrap();
    let e = checkpoint::load(&dir.join("cut.bkn")).unwrap_err().to_string();
    assert!(e.contains("truncated or damaged") && !e.contains("Io(") && !e.contains("\\\""), "{e}");
    // Values that cannot work: a threshold no probability crosses, a deviation of zero.
    std::fs::write(dir.join("tau.bkn"), with_header(&|h| h["threshold"] = serde_json::json!(2.0))).unwrap();
    let e = checkpoint::load(&dir.join("tau.bkn")).unwrap_err().to_string();
    assert!(e.contains("threshold 2") && e.contains("tau.bkn"), "{e}");
    std::fs::write(dir.join("sd.bkn"), with_header(&|h| h["standardiser"]["sd"] = serde_json::json!(vec![0.0; 34]))).unwrap();
    let e = checkpoint::load(&dir.join("sd.bkn")).unwrap_err().to_string();
    assert!(e.contains("deviation") && e.contains("sd.bkn"), "{e}");
    // Statistics that standardise real values to infinity (probe 4's 3e38 mean, 1e-45 deviation).
    for (field, value) in [("mean", 3e38f64), ("sd", 1e-45)] {
        let edited = with_header(&|h| h["standardiser"][field][0] = serde_json::json!(value));
        std::fs::write(dir.join("stat.bkn"), edited).unwrap();
        let e = checkpoint::load(&dir.join("stat.bkn")).unwrap_err().to_string();
        assert!(e.contains("standardiser coordinate 0") && e.contains("stat.bkn"), "{field}: {e}");
    }
    // NaN weights load as a model that scores every frame NaN (JSON's null, AUROC's perfect
    // 1.0): refused in one line. Probe 4 set the last 1 KiB of weights to NaN; here every f32
    // in the weights whose value is that of a weight of the model is replaced.
    let some_weight = {
        let mut v = Vec::new();
        use burn::module::Module;
        struct First<'a>(&'a mut Vec<f32>);
        impl burn::module::ModuleVisitor for First<'_> {
            fn visit_float<const D: usize>(&mut self, p: &burn::module::Param<burn::tensor::Tensor<D>>) {
                if self.0.is_empty() {
                    self.0.extend(p.val().into_data().iter::<f32>());
                }
            }
        }
        model.visit(&mut First(&mut v));
        v
    };
    let mut nan = bytes.clone();
    let mut replaced = 0;
    for w in &some_weight {
        let pattern = w.to_le_bytes();
        if let Some(at) = nan.windows(4).rposition(|b| b == pattern) {
            nan[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
            replaced += 1;
        }
    }
    assert!(replaced > 0);
    std::fs::write(dir.join("nan.bkn"), &nan).unwrap();
    let e = checkpoint::load(&dir.join("nan.bkn")).unwrap_err().to_string();
    assert!(e.contains("NaN or infinite") && e.contains("nan.bkn") && !e.contains('\n'), "{e}");
    // The magic is checked before the file is read whole: a pipe that sends zeros and never
    // ends is refused after its first bytes (reading it whole would wait forever).
    let fifo = dir.join("endless.bkn");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let writer = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            use std::io::Write;
            let mut w = std::fs::OpenOptions::new().write(true).open(&fifo).unwrap();
            // Until the reader goes away (a broken pipe), or a bound that a whole read would need.
            for _ in 0..4096 {
                if w.write_all(&[0u8; 4096]).is_err() {
                    return true;
                }
            }
            false
        })
    };
    let e = checkpoint::load(&fifo).unwrap_err().to_string();
    assert!(e.contains("bad magic"), "{e}");
    assert!(writer.join().unwrap(), "the reader kept reading a file that is not a checkpoint");
    std::fs::remove_dir_all(dir).unwrap();
}

/// The default model of earlier releases (`tests/fixtures/transformer-v1.bkn`, the weights that
/// were `models/default.bkn`) was written in container version 1 (three optional backbones): it
/// still loads, and written again as version 2 (one `Backbone`) it gives bit-identical outputs.
#[test]
fn version_1_checkpoints_load_and_resave_as_version_2_with_the_same_weights() {
    let v1 = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/transformer-v1.bkn");
    let bytes = std::fs::read(v1).unwrap();
    let version_at = b"BECKON-CHECKPOINT\n".len();
    assert_eq!(&bytes[version_at..version_at + 4], &1u32.to_le_bytes(), "the fixture is a version-1 file");
    let old = checkpoint::load(std::path::Path::new(v1)).unwrap();
    let dir = std::env::temp_dir().join(format!("beckon-v2-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("v2.bkn");
    checkpoint::save(&path, &old.header, &old.model).unwrap();
    let written = std::fs::read(&path).unwrap();
    assert_eq!(&written[version_at..version_at + 4], &checkpoint::CHECKPOINT_VERSION.to_le_bytes());
    let new = checkpoint::load(&path).unwrap();
    assert_eq!(new.header, old.header);
    let seqs = toy_sequences();
    let b = batch(&seqs, &windows(&seqs, 1), &old.header.standardiser, old.header.features);
    let (p_old, p_new) = (predict(&old.model, &b), predict(&new.model, &b));
    assert!(!p_old.is_empty());
    assert_eq!(p_old.iter().map(|p| p.to_bits()).collect::<Vec<_>>(), p_new.iter().map(|p| p.to_bits()).collect::<Vec<_>>());
    // A version this build does not know is refused by number.
    let mut future = written;
    future[version_at..version_at + 4].copy_from_slice(&9u32.to_le_bytes());
    std::fs::write(dir.join("v9.bkn"), &future).unwrap();
    let e = checkpoint::load(&dir.join("v9.bkn")).unwrap_err().to_string();
    assert!(e.contains("container version 9"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn streaming_gives_the_evaluated_probability_of_every_frame() {
    for arch in [Arch::Gru, Arch::Lstm, Arch::Transformer] {
        let (model, st, cfg) = trained(arch);
        let header = CheckpointHeader::new(cfg, FeatureSet::Multimodal, st.clone(), 0.5, serde_json::Value::Null);
        let ckpt = beckon_models::Checkpoint { header, model };
        let seqs = toy_sequences();
        let seq = &seqs[1..2];
        let w = windows(seq, 1);
        let p = predict(&ckpt.model, &batch(seq, &w, &st, FeatureSet::Multimodal));
        let live = beckon_models::live(&ckpt).unwrap();
        let mut s = Streamer::new(&live);
        let streamed: Vec<Option<f32>> = seq[0].features.iter().map(|v| s.push(v)).collect();
        assert!(streamed[..14].iter().all(Option::is_none), "{arch:?}: no probability before a full window");
        for (i, got) in streamed[14..].iter().enumerate() {
            let want = p[i * 15 + 14];
            assert!((got.unwrap() - want).abs() < 1e-6, "{arch:?} frame {}: {got:?} vs {want}", i + 14);
        }
    }
}

/// With `first-step`, a recurrent model's first 14 steps get the outputs of the window that
/// starts at the track's first step (each output sees only the steps before it), and every later
/// step the full window's, as before. A Transformer checkpoint that declares it is refused.
#[test]
fn first_step_streaming_gives_the_outputs_of_the_tracks_first_window() {
    use beckon_models::FirstProbability;
    for arch in [Arch::Gru, Arch::Lstm] {
        let (model, st, cfg) = trained(arch);
        let header = CheckpointHeader {
            first_probability: FirstProbability::FirstStep,
            ..CheckpointHeader::new(cfg, FeatureSet::Multimodal, st.clone(), 0.5, serde_json::Value::Null)
        };
        let ckpt = beckon_models::Checkpoint { header, model };
        let seqs = toy_sequences();
        let seq = &seqs[1..2];
        let p = predict(&ckpt.model, &batch(seq, &windows(seq, 1), &st, FeatureSet::Multimodal));
        let live = beckon_models::live(&ckpt).unwrap();
        let mut s = Streamer::new(&live);
        let streamed: Vec<f32> = seq[0].features.iter().map(|v| s.push(v).expect("a probability at every step")).collect();
        for (t, got) in streamed.iter().enumerate() {
            let want = if t < 14 { p[t] } else { p[(t - 14) * 15 + 14] };
            assert!((got - want).abs() < 1e-6, "{arch:?} step {t}: {got} vs {want}");
        }
        // A track shorter than a window gets a probability at each of its steps too.
        let mut short = Streamer::new(&live);
        assert!(seq[0].features[..3].iter().all(|v| short.push(v).is_some()));
    }
    let (model, st, cfg) = trained(Arch::Transformer);
    let header = CheckpointHeader {
        first_probability: FirstProbability::FirstStep,
        ..CheckpointHeader::new(cfg, FeatureSet::Multimodal, st, 0.5, serde_json::Value::Null)
    };
    let dir = std::env::temp_dir().join(format!("beckon-first-step-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("t.bkn");
    checkpoint::save(&path, &header, &model).unwrap();
    let e = checkpoint::load(&path).unwrap_err().to_string();
    assert!(e.contains("first_probability first-step") && e.contains("transformer"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

/// A checkpoint's temperature scales what the streamer emits, and only that: the same frames
/// give sigmoid(logit(p) / T) of the uncalibrated probabilities.
#[test]
fn a_checkpoint_temperature_calibrates_streamed_probabilities() {
    let (model, st, cfg) = trained(Arch::Gru);
    let header = CheckpointHeader::new(cfg, FeatureSet::Multimodal, st, 0.5, serde_json::Value::Null);
    let plain = beckon_models::Checkpoint { header: header.clone(), model: model.clone() };
    let hot = beckon_models::Checkpoint { header: CheckpointHeader { temperature: Some(2.0), ..header }, model };
    let seqs = toy_sequences();
    let (plain, hot) = (beckon_models::live(&plain).unwrap(), beckon_models::live(&hot).unwrap());
    let (mut a, mut b) = (Streamer::new(&plain), Streamer::new(&hot));
    let mut checked = 0;
    for v in &seqs[1].features {
        if let (Some(p), Some(q)) = (a.push(v), b.push(v)) {
            assert_eq!(q, beckon_models::temperature_scaled(p, 2.0));
            // T > 1 pulls probabilities toward one half.
            assert!((q - 0.5).abs() <= (p - 0.5).abs() + 1e-6);
            checked += 1;
        }
    }
    assert!(checked > 0);
}

#[test]
fn same_seed_same_weights() {
    let a = trained(Arch::Gru).0;
    let b = trained(Arch::Gru).0;
    let seqs = toy_sequences();
    let st = Standardiser::fit(seqs.iter().flat_map(|s| &s.features)).unwrap();
    let bt = batch(&seqs, &windows(&seqs, 1), &st, FeatureSet::Multimodal);
    assert_eq!(predict(&a, &bt), predict(&b, &bt));
}

/// A checkpoint's stored curve: `rule_at` gives the rule of least lag within a false-engagement
/// budget, says why there is none, and round-trips through the file; a point with a negative
/// rate is refused at load.
#[test]
fn a_stored_operating_curve_gives_the_least_lag_rule_within_a_budget() {
    use beckon_models::{EngagementConfig, OperatingPoint};
    let (model, st, cfg) = trained(Arch::Gru);
    let point = |tau: f32, fe: f64, lag: Option<f64>| OperatingPoint {
        rule: EngagementConfig::paper(tau),
        false_engagements_per_min: fe,
        lag_s: lag,
        flicker_per_interaction: 0.0,
        trial_accuracy: 0.9,
    };
    let front = vec![point(0.9, 0.1, Some(2.0)), point(0.7, 0.4, Some(1.2)), point(0.5, 1.5, Some(0.6))];
    let header = CheckpointHeader {
        operating_points: front.clone(),
        operating_point: Some(front[1]),
        engagement: Some(front[1].rule),
        ..CheckpointHeader::new(cfg.clone(), FeatureSet::Multimodal, st.clone(), 0.5, serde_json::Value::Null)
    };
    assert_eq!(header.rule_at(0.3).unwrap(), front[0]);
    assert_eq!(header.rule_at(0.4).unwrap(), front[1]);
    assert_eq!(header.rule_at(10.0).unwrap(), front[2]);
    let e = header.rule_at(0.05).unwrap_err();
    assert!(e.contains("at most 0.05") && e.contains("fewest is 0.10"), "{e}");
    let bare = CheckpointHeader::new(cfg, FeatureSet::Multimodal, st, 0.5, serde_json::Value::Null);
    assert!(bare.rule_at(1.0).unwrap_err().contains("no operating points"));
    let card: std::collections::BTreeMap<_, _> = header.card().into_iter().collect();
    assert_eq!(card["operating points"], "0.10/min 2.00 s; 0.40/min 1.20 s; 1.50/min 0.60 s");
    assert!(
        card["operating point"].starts_with("on its validation sessions 0.40 false engagements a minute, median lag after onset 1.20 s")
    );

    let dir = std::env::temp_dir().join(format!("beckon-curve-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("c.bkn");
    checkpoint::save(&path, &header, &model).unwrap();
    assert_eq!(checkpoint::load(&path).unwrap().header, header);
    let bad = CheckpointHeader { operating_points: vec![point(0.5, -1.0, None)], ..header };
    checkpoint::save(&path, &bad, &model).unwrap();
    let e = checkpoint::load(&path).unwrap_err().to_string();
    assert!(e.contains("operating point") && e.contains("c.bkn"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}
