#!/usr/bin/env python3
"""Tracked people per frame from `beckon run --frames` records: frames with nobody tracked,
tracked people per frame, and the smallest tracked heights (px). Usage:
python3 scripts/tracked_frames.py FRAMES.jsonl [FRAMES2.jsonl ...]"""
import json
import sys

for path in sys.argv[1:]:
    frames = [json.loads(line) for line in open(path)]
    heights = sorted(t["box"][3] - t["box"][1] for f in frames for t in f["tracks"])
    empty = sum(1 for f in frames if not f["tracks"])
    per = sum(len(f["tracks"]) for f in frames) / max(1, len(frames))
    p5 = heights[len(heights) // 20] if heights else float("nan")
    low = heights[0] if heights else float("nan")
    print(f"{path}: {len(frames)} frames, {empty} without a tracked person, {per:.2f} tracked a frame, smallest {low:.0f} px, p5 {p5:.0f} px")
