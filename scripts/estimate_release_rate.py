#!/usr/bin/env python3
"""Estimates the frame rate of recordings that carry no timestamps (the MINT-RVAE release) from
how people walk in them: the distance between the two ankles, over the box height, peaks once
per step, so its period in frames over a typical walking cadence in steps per second is the
frame rate.

    beckon data export ../shared/data/mint-rvae/Env1_2 --out /tmp/release.csv
    python3 scripts/estimate_release_rate.py /tmp/release.csv

Per track: runs of consecutive frames with both ankles seen (confidence >= 0.3), at least
MIN_RUN frames long, whose box moves (a walker, not someone standing); the signal's
autocorrelation; its first peak after the first dip below zero, between 3 and 30 frames, is the
step period when the peak is at least MIN_PEAK (clearly periodic). A session's period is the
median of its tracks'. The frame rate is period x cadence, with cadence 1.7-2.0 steps/s (free
walking of adults is about 100-120 steps a minute; the issue states this range), 1.85 as the
midpoint. Pure Python: no numpy.
"""
import csv
import statistics
import sys
from collections import defaultdict

MIN_RUN = 24
MIN_PEAK = 0.3
CONF = 0.3
CADENCE = (1.7, 1.85, 2.0)


def autocorrelation(x, lag):
    n = len(x) - lag
    return sum(x[i] * x[i + lag] for i in range(n)) / n


def step_period(signal):
    """The signal's step period in frames, or None when it is not clearly periodic."""
    m = statistics.fmean(signal)
    x = [v - m for v in signal]
    var = autocorrelation(x, 0)
    if var <= 1e-9:
        return None
    r = [autocorrelation(x, lag) / var for lag in range(0, min(31, len(x) // 2))]
    below = next((i for i in range(1, len(r)) if r[i] < 0), None)
    if below is None:
        return None
    best = max(range(below, len(r)), key=lambda i: r[i], default=None)
    if best is None or best < 3 or r[best] < MIN_PEAK or best == len(r) - 1:
        return None
    # Parabolic interpolation around the peak for a sub-frame period.
    a, b, c = r[best - 1], r[best], r[best + 1]
    d = a - 2 * b + c
    return best + (0.5 * (a - c) / d if d < 0 else 0.0)


def main():
    rows = defaultdict(list)
    with open(sys.argv[1]) as f:
        for row in csv.DictReader(f):
            if row["track"]:
                rows[(row["session"], row["track"])].append(row)
    periods = defaultdict(list)
    for (session, _), track in rows.items():
        track.sort(key=lambda r: int(r["frame"]))
        run, last = [], None
        for r in track + [None]:
            ok = r is not None and min(float(r["left_ankle_conf"]), float(r["right_ankle_conf"])) >= CONF
            if ok and last is not None and int(r["frame"]) == last + 1:
                run.append(r)
            else:
                if len(run) >= MIN_RUN:
                    h = [float(q["box_y2"]) - float(q["box_y1"]) for q in run]
                    cx = [(float(q["box_x1"]) + float(q["box_x2"])) / 2 for q in run]
                    moved = (max(cx) - min(cx)) / statistics.fmean(h) > 0.3 or max(h) / min(h) > 1.2
                    sep = [
                        ((float(q["left_ankle_x"]) - float(q["right_ankle_x"])) ** 2 + (float(q["left_ankle_y"]) - float(q["right_ankle_y"])) ** 2) ** 0.5
                        / hh
                        for q, hh in zip(run, h)
                    ]
                    p = step_period(sep) if moved else None
                    if p is not None:
                        periods[session].append(p)
                run = [r] if ok else []
            last = int(r["frame"]) if r is not None else None
    sessions = {s: statistics.median(p) for s, p in periods.items()}
    if not sessions:
        print("no walking track found")
        return
    values = sorted(sessions.values())
    q = statistics.quantiles(values, n=4) if len(values) >= 4 else [values[0], statistics.median(values), values[-1]]
    tracks = sum(len(p) for p in periods.values())
    print(f"walking tracks: {tracks} in {len(sessions)} of {len({s for s, _ in rows})} sessions")
    print(f"step period, frames: median {statistics.median(values):.2f}, quartiles {q[0]:.2f}-{q[2]:.2f}, range {values[0]:.2f}-{values[-1]:.2f}")
    for scene_prefix, name in (("20250730", "env2"), ("", "all")):
        v = [p for s, p in sessions.items() if s.startswith(scene_prefix)] if scene_prefix else values
        if name == "env2":
            v1 = [p for s, p in sessions.items() if not s.startswith("20250730")]
            if v1:
                print(f"  env1: median {statistics.median(v1):.2f} frames over {len(v1)} sessions")
            if v:
                print(f"  env2: median {statistics.median(v):.2f} frames over {len(v)} sessions")
    lo, mid, hi = (statistics.median(values) * c for c in CADENCE)
    qlo, qhi = q[0] * CADENCE[1], q[2] * CADENCE[1]
    print(f"frame rate at {CADENCE[1]} steps/s: {mid:.1f} fps (sessions' quartiles {qlo:.1f}-{qhi:.1f}); at 1.7-2.0 steps/s: {lo:.1f}-{hi:.1f} fps")


if __name__ == "__main__":
    main()
