#!/usr/bin/env python3
"""Compare the intent of two `beckon run --frames` records of the same video (stdlib only).

    python3 scripts/compare_frames.py A.jsonl B.jsonl [A_EVENTS.jsonl B_EVENTS.jsonl]

Each frame's tracks of A and B are matched greedily by box IoU (>= 0.5, best first). Prints one
JSON object: track-frames in each, matched, the |probability difference| of matched track-frames
that both scored (median, p95, max), the share of matched track-frames whose engaged state
agrees, and with the events files the engage / disengage counts of each. A is the reference
(e.g. every frame whole).
"""
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare_perception import match, quantile  # noqa: E402  (the same matching for both scripts)


def lines(path):
    out = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            try:
                out.append(json.loads(line))
            except ValueError as e:
                sys.exit(f"compare_frames: {path}: line {n}: {e}")
    return out


def main():
    if len(sys.argv) not in (3, 5):
        sys.exit(__doc__)
    try:
        a = {r["frame"]: r["tracks"] for r in lines(sys.argv[1])}
        b = {r["frame"]: r["tracks"] for r in lines(sys.argv[2])}
    except (KeyError, TypeError) as e:
        sys.exit(f"compare_frames: a record without {e}")
    n_a = sum(len(t) for t in a.values())
    n_b = sum(len(t) for t in b.values())
    matched, diffs, agree = 0, [], 0
    for frame, ta in a.items():
        tb = b.get(frame, [])
        for _, i, j in match(ta, tb):
            matched += 1
            pa, pb = ta[i].get("probability"), tb[j].get("probability")
            if pa is not None and pb is not None:
                diffs.append(abs(pa - pb))
            agree += ta[i].get("engaged") == tb[j].get("engaged")
    out = {
        "frames": len(a),
        "track_frames": [n_a, n_b],
        "matched": matched,
        "probability_diff": {
            "n": len(diffs),
            "median": statistics.median(diffs) if diffs else None,
            "p95": quantile(diffs, 0.95),
            "max": max(diffs) if diffs else None,
        },
        "engaged_agree": agree / matched if matched else None,
    }
    if len(sys.argv) == 5:
        count = lambda p, kind: sum(e.get("event") == kind for e in lines(p))
        out["events"] = {k: [count(sys.argv[3], k), count(sys.argv[4], k)] for k in ("engage", "disengage")}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
