#!/usr/bin/env python3
"""Chooses `beckon data suggest`'s parameters on one scene of a labelled dataset and reports
them on the other (and all on all): the grid of docs/history.md, "Suggested labels".

    python3 scripts/suggest_grid.py [BECKON] [DATA]

Ranking, on the choosing scene: most sessions agreeing, then the smallest median onset error.
"""
import itertools
import re
import subprocess
import sys

BECKON = sys.argv[1] if len(sys.argv) > 1 else "target/release/beckon"
DATA = sys.argv[2] if len(sys.argv) > 2 else "../shared/data/mint-rvae/Env1_2"
LINE = re.compile(r"^(.+?): sessions agreeing (\d+) of (\d+) ")
ONSET = re.compile(r"median (\d+) frames .* p90 (\d+) frames")


def run(h, t, lat):
    out = subprocess.run(
        [BECKON, "data", "suggest", DATA, "--min-height-share", str(h), "--min-time-s", str(t), "--max-lateral-speed", str(lat)],
        check=True, capture_output=True, text=True).stdout
    res = {}
    for line in out.splitlines():
        m, o = LINE.match(line), ONSET.search(line)
        if m:
            med, p90 = (int(o.group(1)), int(o.group(2))) if o else (10**6, 10**6)
            res[m.group(1)] = (int(m.group(2)), int(m.group(3)), med, p90)
    return res


grid = list(itertools.product([0.55, 0.6, 0.65, 0.7, 0.75, 0.8], [0.1, 0.5, 1.0, 2.0, 3.0], [0.1, 0.2, 0.3, 0.5, 10.0]))
results = {p: run(*p) for p in grid}
for choose, test in (("scene env1", "scene env2"), ("scene env2", "scene env1"), ("all", "all")):
    best = max(grid, key=lambda p: (results[p][choose][0], -results[p][choose][2]))
    a, n, med, p90 = results[best][test]
    print(f"chosen on {choose}: height {best[0]}, {best[1]} s, lateral {best[2]} -> {test}: {a} of {n} sessions ({a / n:.3f}), "
          f"onset |error| median {med} frames, p90 {p90}")
