#!/usr/bin/env python3
"""Issue 39's comparison side by side, and the rule of models/README.md ("The default at every
camera rate") applied.

    python3 scripts/rates_table.py DIR     (DIR as written by scripts/rates.sh)

Reads DIR/<config>/s<seed>/<protocol>/report.json and prints, per configuration and protocol, a
Markdown table of mean ± sd over the seeds found (each seed's value is the mean over its folds):
at the release's own rate and as cameras at 30, 15, 10 and 5 fps deliver it, frame AUROC, offline
trial accuracy, the median onset lag after the labelled onset (s), engagements at or before the
onset, flicker per interaction and false engagements a minute. Then the rule's scores, the
rules of "The rule's ranking for a robot" (clock-10 against clock-10-deployment) and
"Anticipation", that of "The model's clock" (clock-15 and clock-20 against
clock-10-deployment), and that of "A probability from the first step, and context in seconds"
(clock-10-first, clock-5-first, clock-2.8-first against clock-10-deployment; issue 52), and
that of "The rule at a declared operating point" (clock-10-op) and "The epoch kept" (clock-10-es),
each against clock-10-deployment (issue 52).
"""
import json
import math
import statistics
import sys
from pathlib import Path

RATES = ["camera-30fps", "camera-15fps", "camera-10fps", "camera-5fps"]
CANDIDATES = ["per-frame", "clock-10"]


def config(path):
    report = json.loads(path.read_text())
    (c,) = report["configs"].values()
    return c


def finite(xs):
    return [x for x in xs if x is not None and isinstance(x, (int, float)) and math.isfinite(x)]


def fold_mean(summary):
    v = finite(summary.get("folds", [])) if isinstance(summary, dict) else []
    return statistics.mean(v) if v else float("nan")


def clean_row(c):
    """Per split: AUROC, trial accuracy, lag after onset, at-or-before count, flicker, false/min."""
    t = c["trials"]
    return {
        "auroc": fold_mean(c["frame_auroc"]),
        "trials": t["sessions"]["accuracy"],
        "lag": t["sessions"]["lag"].get("after_onset_median_s"),
        "early": t["sessions"]["lag"].get("at_or_before_onset"),
        "flicker": t.get("flicker_per_interaction"),
        "false": t.get("false_engagements_per_min"),
        "coverage": fold_mean(c.get("frame_coverage", {})),
        # AUROC 1 s before the onset (reports since 2026-12-25; the offsets are -3, -2, -1, 0 s).
        "ahead": next((fold_mean(s) for o, s in c.get("anticipation_auroc", []) if o == -1.0), None),
    }


def stress_row(s):
    return {
        "auroc": fold_mean(s["frame_auroc"]),
        "trials": fold_mean(s["trial_accuracy"]),
        "lag": fold_mean(s.get("lag_after_onset_s", {})),
        "early": None,
        "flicker": fold_mean(s.get("flicker_per_interaction", {})),
        "false": fold_mean(s.get("false_engagements_per_min", {})),
        "coverage": None,
        "ahead": None,
    }


def collect(d):
    """{protocol: {rate: {metric: [per seed]}}}"""
    out = {}
    for seed_dir in sorted(d.glob("s*")):
        for proto_dir in sorted(seed_dir.iterdir()):
            f = proto_dir / "report.json"
            if not f.is_file():
                continue
            c = config(f)
            rows = {"release (28 fps)": clean_row(c)}
            for s in c.get("stress", []):
                name = s["stress"] if isinstance(s["stress"], str) else next(iter(s["stress"]))
                if isinstance(s["stress"], dict):
                    name = f"camera-{s['stress']['camera']['fps']}fps"
                rows[name] = stress_row(s)
            for rate, r in rows.items():
                for k, v in r.items():
                    out.setdefault(proto_dir.name, {}).setdefault(rate, {}).setdefault(k, []).append(v)
    return out


def cell(xs, digits=3, signed=False):
    """Mean ± sd (count) of the finite values; `signed`: a gain, its sign always shown."""
    v = finite(xs)
    if not v:
        return "—"
    m = statistics.mean(v)
    sd = statistics.stdev(v) if len(v) > 1 else 0.0
    return f"{m:{'+' if signed else ''}.{digits}f} ± {sd:.{digits}f} ({len(v)})"


def main():
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "results/rates")
    scores = {}
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        data = collect(d)
        for proto, rates in data.items():
            print(f"\n### {d.name}, {proto}\n")
            print("| camera | frame AUROC | coverage | AUROC 1 s before onset | trial accuracy | lag after onset (s) | at/before onset | flicker / interaction | false eng. / min |")
            print("|---|---|---|---|---|---|---|---|---|")
            for rate in ["release (28 fps)"] + RATES:
                r = rates.get(rate)
                if not r:
                    continue
                print(f"| {rate} | {cell(r['auroc'])} | {cell(r['coverage'])} | {cell(r['ahead'])} | {cell(r['trials'])} | {cell(r['lag'], 2)} | {cell(r['early'], 1)} | {cell(r['flicker'])} | {cell(r['false'], 2)} |")
            if proto == "cross-subject" and d.name in CANDIDATES and all(rate in rates for rate in RATES):
                own = statistics.mean(finite(rates["release (28 fps)"]["auroc"]))
                au = [statistics.mean(finite(rates[r]["auroc"])) for r in RATES]
                tr = [statistics.mean(finite(rates[r]["trials"])) for r in RATES]
                own_tr = statistics.mean(finite(rates["release (28 fps)"]["trials"]))
                eligible = all(abs(a - own) <= 0.02 for a in au)
                score = statistics.mean((a + t) / 2 for a, t in zip(au, tr))
                scores[d.name] = (eligible, score, max(own_tr - t for t in tr))
    ranking_rule(root)
    clock_rule(root)
    clock_rule(
        root,
        "A probability from the first step, and context in seconds (models/README.md, issue 52)",
        ["clock-10-first", "clock-5-first", "clock-2.8-first"],
        min_coverage=0.95,
    )
    operating_point_rule(root)
    clock_rule(root, "The epoch kept: early stopping on validation loss (models/README.md, issue 52)", ["clock-10-es"])
    clock_rule(root, "Regularisation: a smaller GRU or stronger weight decay (models/README.md, issue 52)", ["clock-10-h64", "clock-10-wd"])
    clock_rule(root, "The approach gate against passers-by (models/README.md, issue 52)", ["clock-10-gate", "clock-10-wd-gate"])
    clock_rule(root, "Left-right mirroring (models/README.md, issue 52)", ["clock-10-mirror", "clock-10-wd-gate-mirror"])
    if scores:
        print("\n### The rule (models/README.md, issue 39)\n")
        print("| candidate | eligible (AUROC within 0.02 at every rate) | score | worst-rate trial loss |")
        print("|---|---|---|---|")
        for k, (e, s, w) in scores.items():
            print(f"| {k} | {'yes' if e else 'no'} | {s:.4f} | {w:.3f} |")
        ranked = sorted(
            (k for k in scores if scores[k][0]),
            key=lambda k: (-scores[k][1], CANDIDATES.index(k)),
        )
        if ranked:
            best = ranked[0]
            for k in ranked[1:]:
                if scores[best][1] - scores[k][1] <= 0.005 and (scores[k][2], CANDIDATES.index(k)) < (scores[best][2], CANDIDATES.index(best)):
                    best = k
            print(f"\nThe rule picks **{best}**.")


GOALS = {"lag": 0.5, "flicker": 0.05, "false": 0.3}


def cost(r):
    """The deployment cost of a rate's row: each goal's metric over its goal, summed."""
    total = 0.0
    for k, goal in GOALS.items():
        v = finite(r[k])
        total += (statistics.mean(v) if v else 0.0) / goal
    return total


def ranking_rule(root):
    """models/README.md, "The rule's ranking for a robot" and "Anticipation": cross-subject,
    per camera rate, each candidate against its base."""
    rules = [
        ("The rule's ranking", "clock-10", "clock-10-deployment", False, ("trials", "deployment")),
        ("Anticipation", "clock-10-deployment", "clock-10-lead", True, ("no lead", "lead 0.5 s")),
    ]
    for title, base, alt, auroc_bound, (na, nb) in rules:
        if not ((root / base).is_dir() and (root / alt).is_dir()):
            continue
        a, b = collect(root / base).get("cross-subject", {}), collect(root / alt).get("cross-subject", {})
        if not all(r in a and r in b for r in RATES):
            continue
        print(f"\n### {title} (models/README.md, issue 39): {base} / {alt}\n")
        print("| camera | trial accuracy | deployment cost | frame AUROC | lag after onset (s) |")
        print("|---|---|---|---|---|")
        ok = True
        for r in RATES:
            m = lambda d, k: statistics.mean(finite(d[r][k])) if finite(d[r][k]) else float("nan")
            ta, tb = m(a, "trials"), m(b, "trials")
            ca, cb = cost(a[r]), cost(b[r])
            aa, ab = m(a, "auroc"), m(b, "auroc")
            ok = ok and tb >= ta - 0.01 and cb < ca and (not auroc_bound or ab >= aa - 0.01)
            print(f"| {r} | {ta:.3f} / {tb:.3f} | {ca:.2f} / {cb:.2f} | {aa:.3f} / {ab:.3f} | {m(a, 'lag'):.2f} / {m(b, 'lag'):.2f} |")
        print(f"\nThe rule picks **{nb if ok else na}**.")


BASE = "clock-10-deployment"
PROTOS = ["cross-subject", "env1-env2", "env2-env1"]


def mean_of(d, r, k):
    return statistics.mean(finite(d[r][k])) if finite(d[r][k]) else float("nan")


def against_base(root, title, candidates, columns, judge):
    """One declared rule's table: each candidate that has run every protocol and rate against
    BASE, `judge(c, d, b)` printing its rows and returning (eligible, score); the eligible
    candidate of lowest score wins."""
    if not (root / BASE).is_dir() or not any((root / c).is_dir() for c in candidates):
        return
    b = collect(root / BASE)
    print(f"\n### {title}: against {BASE}\n")
    print("| candidate | camera | " + " | ".join(columns) + " |")
    print("|---|---|" + "---|" * len(columns))
    eligible, pending = {}, []
    for c in candidates:
        if not (root / c).is_dir():
            pending.append(c)
            continue
        d = collect(root / c)
        if not all(p in d and p in b and all(r in d[p] and r in b[p] for r in RATES) for p in PROTOS):
            print(f"| {c} | (not every protocol and rate has run) |" + " |" * len(columns))
            pending.append(c)
            continue
        ok, score = judge(c, d, b)
        if ok:
            eligible[c] = score
    if pending:
        print(f"\nEach cell: the candidate / {BASE}. Not decided: {', '.join(pending)} still to run.")
        return
    pick = min(eligible, key=eligible.get) if eligible else f"{BASE} (none eligible)"
    print(f"\nEach cell: the candidate / {BASE}. Eligible: {', '.join(eligible) or 'none'}. The rule picks **{pick}**.")


def scene_trials(d, b, r):
    return [(mean_of(d[p], r, "trials"), mean_of(b[p], r, "trials")) for p in PROTOS[1:]]


def clock_rule(root, title="The model's clock (models/README.md, issue 39)", candidates=("clock-15", "clock-20"), min_coverage=None):
    """models/README.md, "The model's clock" (and, with `min_coverage`, "A probability from the
    first step"): each candidate eligible when, at every camera rate, cross-subject, its mean
    trial accuracy and frame AUROC are at most 0.01 below the base's and its deployment cost
    lower, and in each cross-scene direction its mean trial accuracy at most 0.02 below (and
    its mean cross-subject coverage at least `min_coverage`); the eligible one of lowest mean
    cross-subject cost over the rates wins."""

    def judge(c, d, b):
        ok, costs = True, []
        if min_coverage is not None:
            coverage = mean_of(d["cross-subject"], "release (28 fps)", "coverage")
            ok = coverage >= min_coverage
            print(f"| {c} | coverage | {coverage:.3f} / {mean_of(b['cross-subject'], 'release (28 fps)', 'coverage'):.3f} | | | | |")
        for r in RATES:
            x, y = d["cross-subject"], b["cross-subject"]
            tr, au, co = (mean_of(x, r, "trials"), mean_of(y, r, "trials")), (mean_of(x, r, "auroc"), mean_of(y, r, "auroc")), (cost(x[r]), cost(y[r]))
            scenes = scene_trials(d, b, r)
            ok = ok and tr[0] >= tr[1] - 0.01 and au[0] >= au[1] - 0.01 and co[0] < co[1] and all(t >= u - 0.02 for t, u in scenes)
            costs.append(co[0])
            cells = [f"{p:.3f} / {q:.3f}" for p, q in [tr, au]] + [f"{co[0]:.2f} / {co[1]:.2f}"] + [f"{p:.3f} / {q:.3f}" for p, q in scenes]
            print(f"| {c} | {r} | " + " | ".join(cells) + " |")
        return ok, statistics.mean(costs)

    columns = ["trials, cross-subject", "frame AUROC", "deployment cost", "trials env1-env2", "trials env2-env1"]
    against_base(root, title, candidates, columns, judge)


def operating_point_rule(root, candidates=("clock-10-op",)):
    """models/README.md, "The rule at a declared operating point": each candidate eligible when,
    at every camera rate, cross-subject, its mean trial accuracy is at most 0.01 below the
    base's and its mean false engagements a minute fewer, and in each cross-scene direction its
    mean trial accuracy at most 0.02 below; the eligible one of fewest mean cross-subject false
    engagements a minute over the rates wins (one candidate: eligible, it enters)."""

    def judge(c, d, b):
        ok, fes = True, []
        for r in RATES:
            x, y = d["cross-subject"], b["cross-subject"]
            pair = lambda k: (mean_of(x, r, k), mean_of(y, r, k))
            tr, fe, lag, fl = pair("trials"), pair("false"), pair("lag"), pair("flicker")
            scenes = scene_trials(d, b, r)
            ok = ok and tr[0] >= tr[1] - 0.01 and fe[0] < fe[1] and all(t >= u - 0.02 for t, u in scenes)
            fes.append(fe[0])
            cells = [f"{tr[0]:.3f} / {tr[1]:.3f}", f"{fe[0]:.2f} / {fe[1]:.2f}", f"{lag[0]:.2f} / {lag[1]:.2f}", f"{fl[0]:.3f} / {fl[1]:.3f}"]
            cells += [f"{p:.3f} / {q:.3f}" for p, q in scenes]
            print(f"| {c} | {r} | " + " | ".join(cells) + " |")
        return ok, statistics.mean(fes)

    columns = ["trials, cross-subject", "false eng. / min", "lag after onset (s)", "flicker", "trials env1-env2", "trials env2-env1"]
    against_base(root, "The rule at a declared operating point (models/README.md, issue 52)", candidates, columns, judge)


if __name__ == "__main__":
    main()
