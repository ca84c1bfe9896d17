#!/usr/bin/env python3
"""Issue 52, item 5: how often the offline trials engage negative tracks that come close.

Reads `beckon data export` of the release (one row per person-frame, boxes in pixels) and the
cross-subject reports of `scripts/rates.sh DIR`; a negative track is "close" when its box reaches
SHARE of the image's height (480 px, the release's) at some frame. Prints, per configuration and
seed, engaged / tracks for intent tracks, close negatives and far negatives (the test folds' track
trials: every track scored by a model that never trained on its session).

  beckon data export ../shared/data/mint-rvae/Env1_2 --out release.csv
  python3 scripts/passersby.py release.csv DIR [CONFIG ...] [--share 0.4]
"""
import argparse
import collections
import csv
import json
import pathlib

IMAGE_HEIGHT = 480.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("export")
    ap.add_argument("rates")
    ap.add_argument("configs", nargs="*", default=["clock-10-deployment"])
    ap.add_argument("--share", type=float, default=0.4)
    a = ap.parse_args()
    tallest = collections.defaultdict(float)
    with open(a.export) as f:
        for r in csv.DictReader(f):
            if r["track"]:
                k = (r["session"], int(r["track"]))
                tallest[k] = max(tallest[k], (float(r["box_y2"]) - float(r["box_y1"])) / IMAGE_HEIGHT)
    print(f"| configuration | seed | intent tracks engaged | close negatives (box >= {a.share} of the image) engaged | far negatives engaged |")
    print("|---|---|---|---|---|")
    for cfg in a.configs:
        totals = collections.defaultdict(lambda: [0, 0])
        for rep in sorted(pathlib.Path(a.rates, cfg).glob("s*/cross-subject/report.json")):
            report = json.loads(rep.read_text())
            tracks = next(iter(report["configs"].values()))["trials"]["track_trials"]
            kinds = collections.defaultdict(lambda: [0, 0])
            for t in tracks:
                key = (t["session"], t["track"])
                if key not in tallest:
                    raise SystemExit(f"{rep}: track {key} is not in {a.export}")
                kind = "intent" if t["intent"] else ("close" if tallest[key] >= a.share else "far")
                kinds[kind][0] += 1
                kinds[kind][1] += int(t["engaged"])
            for k, v in kinds.items():
                totals[k][0] += v[0]
                totals[k][1] += v[1]
            cell = lambda k: f"{kinds[k][1]} / {kinds[k][0]}"
            print(f"| {cfg} | {rep.parts[-3]} | {cell('intent')} | {cell('close')} | {cell('far')} |")
        share = lambda k: f"{totals[k][1]} / {totals[k][0]} ({totals[k][1] / max(totals[k][0], 1):.1%})"
        print(f"| {cfg} | all | {share('intent')} | {share('close')} | {share('far')} |")


if __name__ == "__main__":
    main()
