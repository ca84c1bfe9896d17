//! Beckon's metrics against values scikit-learn computed on the same inputs
//! (`scripts/reference_metrics.py`, pinned in `fixtures/sklearn_metrics.json`).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_evaluation::metrics::{auroc, Confusion};
use serde_json::Value;

#[test]
fn metrics_match_scikit_learn() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/sklearn_metrics.json");
    let fixture: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let cases = fixture["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 3);
    for (i, case) in cases.iter().enumerate() {
        let scores: Vec<f32> = case["scores"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
        let labels: Vec<bool> = case["labels"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap() == 1).collect();
        let a = auroc(&scores, &labels).unwrap();
        assert!((a - case["auroc"].as_f64().unwrap()).abs() < 1e-12, "case {i}: auroc {a}");
        for at in case["at"].as_array().unwrap() {
            let tau = at["tau"].as_f64().unwrap();
            // numpy 2 compares a float32 array with a Python float in float32 (NEP 50), as we do.
            let c = Confusion::of(scores.iter().map(|&s| s > tau as f32), labels.iter().copied());
            assert!((c.macro_f1() - at["macro_f1"].as_f64().unwrap()).abs() < 1e-12, "case {i} tau {tau}: macro-F1");
            assert!(
                (c.balanced_accuracy() - at["balanced_accuracy"].as_f64().unwrap()).abs() < 1e-12,
                "case {i} tau {tau}: balanced accuracy"
            );
        }
    }
}
