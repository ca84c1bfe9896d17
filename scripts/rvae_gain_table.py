#!/usr/bin/env python3
"""Issue 42, item 3, from scripts/rvae_gain.sh's runs: per direction, frame AUROC and offline
trial accuracy of each model (mean ± sd over the seeds found), and each MINT-RVAE variant's gain
over no rebalancing (per seed, the same split; mean ± sd of the gains).

    python3 scripts/rvae_gain_table.py DIR [DIR ...]   (runs of one seed and direction in several
                                                     DIRs, e.g. models added later, are merged)
"""
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from rates_table import cell  # noqa: E402  (mean ± sd (count), one format for both tables)


def main():
    roots = [Path(a) for a in sys.argv[1:]] or [Path("results/rvae-gain")]
    runs = {}
    for f in sorted(f for root in roots for f in root.glob("s*/*/report.json")):
        direction = f.parent.name
        r = json.loads(f.read_text())
        for key, c in r["configs"].items():
            variant = "rvae-drawn" if key.endswith("+rvae-drawn") else "rvae" if key.endswith("+rvae") else "none"
            step = ((c["settings"].get("augment") or {}).get("model") or {}).get("d_step_latent", 0)
            adversarial = (((c["settings"].get("augment") or {}).get("train") or {}).get("adversarial") or {}).get("weight")
            if variant != "none" and step:
                variant += f" (step latent {step})"  # the decoder with a latent per step
            if variant != "none" and adversarial:
                variant += f" (adversarial {adversarial})"  # trained against a window critic
            folds = c["frame_auroc"]["folds"]
            runs.setdefault(direction, {}).setdefault(f.parent.parent.name, {})[variant] = {
                "auroc": statistics.mean(folds),
                "trials": c["trials"]["sessions"]["accuracy"],
            }
    for direction, seeds in runs.items():
        print(f"\n### {direction}\n")
        print("| model | frame AUROC | trial accuracy | AUROC gain over none | trial gain over none |")
        print("|---|---|---|---|---|")
        found = sorted({v for s in seeds.values() for v in s if v not in ("none", "rvae", "rvae-drawn")})
        for v in ["none", "rvae", "rvae-drawn", *found]:
            have = [s for s in seeds.values() if v in s]
            au = [s[v]["auroc"] for s in have]
            tr = [s[v]["trials"] for s in have]
            both = [s for s in have if "none" in s]
            ga = [s[v]["auroc"] - s["none"]["auroc"] for s in both]
            gt = [s[v]["trials"] - s["none"]["trials"] for s in both]
            gains = ("—", "—") if v == "none" else (cell(ga, signed=True), cell(gt, signed=True))
            print(f"| {v} | {cell(au)} | {cell(tr)} | {gains[0]} | {gains[1]} |")


if __name__ == "__main__":
    main()
