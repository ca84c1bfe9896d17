#!/usr/bin/env python3
"""The default model's candidates side by side, and the rule of models/README.md applied.

    python3 scripts/candidates_table.py DIR     (DIR as written by scripts/candidates.sh)

Reads DIR/<candidate>/s<seed>/{cross-subject,env1-env2,env2-env1}/report.json and prints a
Markdown table of mean ± sd over seeds, then the candidate the rule picks.
"""
import json
import statistics
import sys
from pathlib import Path

SEEDS = ["s42", "s1", "s2"]
# The rule of models/README.md, "The next default" (issue 31): fewer inputs first, then the GRU.
FEATURE_ORDER = ["pose-geometry", "pose-trajectory", "multimodal-geometry", "multimodal-trajectory"]
TIE_ORDER = [f"{arch}-{f}" for f in FEATURE_ORDER for arch in ("gru", "transformer")]
# The declared candidates; anything else in DIR (gru-pose, today's default) is shown, not ranked.
# `BEST+gate` (the approach gate, declared 2026-12-20) runs cross-subject only: the same seeds
# train the same models, so its cross-scene AUROCs are BEST's; it ranks after BEST on a tie.
CANDIDATES = set(TIE_ORDER) | {f"{c}+gate" for c in TIE_ORDER}
TIE_ORDER = [x for c in TIE_ORDER for x in (c, f"{c}+gate")]
# Each false engagement per minute costs this much of the score.
FALSE_ENGAGEMENT_COST = 0.02


def one(path):
    report = json.loads(path.read_text())
    (config,) = report["configs"].values()
    return config


def metrics(cand_dir):
    rows = {}
    for seed in SEEDS:
        d = cand_dir / seed
        base = cand_dir.parent / cand_dir.name.removesuffix("+gate") / seed
        try:
            cs = one(d / "cross-subject" / "report.json")
            a, b = (one((d if (d / p).is_dir() else base) / p / "report.json") for p in ("env1-env2", "env2-env1"))
        except FileNotFoundError:
            continue
        stress = {s["stress"]: s["frame_auroc_lost"]["mean"] for s in cs["stress"]}
        t = cs["trials"]
        row = {
            "cross-subject AUROC": cs["frame_auroc"]["mean"],
            "env1->env2 AUROC": a["frame_auroc"]["mean"],
            "env2->env1 AUROC": b["frame_auroc"]["mean"],
            "trial accuracy": t["sessions"]["accuracy"],
            "trial precision": t["sessions"]["precision"],
            "trial recall": t["sessions"]["recall"],
            "false eng./min": t["false_engagements_per_min"],
            "ECE": cs["frame_ece"]["mean"],
            "emotion-marginal lost": stress.get("emotion-marginal", float("nan")),
            "emotion-permuted lost": stress.get("emotion-permuted", float("nan")),
            "confidence-warp lost": stress.get("confidence-warp", float("nan")),
            "keypoint-jitter lost": stress.get("keypoint-jitter", float("nan")),
        }
        for k, v in row.items():
            rows.setdefault(k, []).append(v)
    return rows


def cell(values):
    values = [v for v in values if v == v]  # a stress not run is NaN: not a value
    if not values:
        return "—"
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{statistics.mean(values):.3f} ± {sd:.3f} (n={len(values)})"


def main():
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "results/candidates")
    cands = {c.name: metrics(c) for c in sorted(root.iterdir()) if c.is_dir()}
    keys = next((list(m) for m in cands.values() if m), [])
    print("| metric | " + " | ".join(cands) + " |")
    print("|---|" + "---|" * len(cands))
    for k in keys:
        print(f"| {k} | " + " | ".join(cell(m.get(k, [])) for m in cands.values()) + " |")
    scores = {}
    for name, m in cands.items():
        parts = ["cross-subject AUROC", "env1->env2 AUROC", "env2->env1 AUROC", "trial accuracy"]
        if name not in CANDIDATES:
            print(f"\n{name}: an ablation, not a candidate of this round's rule")
            continue
        if not m or any(len(m[p]) < 3 for p in parts):
            print(f"\n{name}: fewer than 3 seeds, not ranked")
            continue
        lost = m["emotion-marginal lost"]
        mean_lost = statistics.mean(lost) if "multimodal" in name else 0.0
        if mean_lost > 0.02:
            print(f"\n{name}: not eligible (emotion-marginal costs {mean_lost:.3f} > 0.02)")
            continue
        penalty = FALSE_ENGAGEMENT_COST * statistics.mean(m["false eng./min"])
        scores[name] = statistics.mean(statistics.mean(m[p]) for p in parts) - penalty
    if not scores:
        return
    print("\n| candidate | score |\n|---|---|")
    for name, s in sorted(scores.items(), key=lambda kv: -kv[1]):
        print(f"| {name} | {s:.4f} |")
    best = max(scores.values())
    near = [n for n in scores if scores[n] >= best - 0.005]
    winner = min(near, key=lambda n: TIE_ORDER.index(n) if n in TIE_ORDER else len(TIE_ORDER))
    print(f"\nchosen by the rule: {winner} (best score {best:.4f}; within 0.005: {', '.join(near)})")


if __name__ == "__main__":
    main()
