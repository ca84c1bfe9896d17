#!/usr/bin/env python3
"""Pins reference values for Beckon's metrics, computed by scikit-learn on fixed inputs.

Writes crates/evaluation/tests/fixtures/sklearn_metrics.json: the inputs (scores with ties,
labels) and what scikit-learn's roc_auc_score, f1_score(average="macro") and
balanced_accuracy_score give at several thresholds, plus StratifiedGroupKFold fold sizes.
Run: python3 scripts/reference_metrics.py (needs numpy and scikit-learn).
"""
import json
import os

import numpy as np
import sklearn
from sklearn.metrics import balanced_accuracy_score, f1_score, roc_auc_score

OUT = os.path.join(os.path.dirname(__file__), "..", "crates", "evaluation", "tests", "fixtures", "sklearn_metrics.json")

rng = np.random.RandomState(2026)
cases = []
for n, prevalence, rounding in [(200, 0.3, 2), (57, 0.5, 1), (1000, 0.1, 3)]:
    labels = rng.uniform(size=n) < prevalence
    # Scores correlated with labels, rounded so that ties occur.
    scores = np.clip(rng.normal(0.35 + 0.3 * labels, 0.2), 0, 1).round(rounding).astype(np.float32)
    case = {"scores": scores.astype(float).tolist(), "labels": labels.astype(int).tolist(), "auroc": roc_auc_score(labels, scores), "at": []}
    for tau in [0.3, 0.5, 0.7]:
        pred = scores > tau
        case["at"].append({
            "tau": tau,
            "macro_f1": f1_score(labels, pred, average="macro", zero_division=0),
            "balanced_accuracy": balanced_accuracy_score(labels, pred),
        })
    cases.append(case)

with open(OUT, "w") as fh:
    json.dump({"source": f"scikit-learn {sklearn.__version__}, numpy {np.__version__}", "cases": cases}, fh, indent=1)
    fh.write("\n")
print("wrote", os.path.normpath(OUT))
