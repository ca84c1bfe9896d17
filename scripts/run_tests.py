#!/usr/bin/env python3
"""Runs the test binaries `cargo test --no-run --message-format=json` built, two at a time, each
in its package's folder as cargo runs it; each binary's output printed whole when it ends. Why:
cargo runs test binaries one after another, and the slowest (the ROS 2 camera's, the run
outputs', the browsers') mostly wait on sockets, subprocesses and timeouts — side by side on two
cores `scripts/test.sh` takes about a minute less (issue 43; docs/development.md).

    cargo test ... --no-run --message-format=json > BUILT.json
    python3 scripts/run_tests.py BUILT.json [--jobs N]

Exit status 1 when any binary fails (each failure named at the end), 2 when nothing was built.
"""
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path


def binaries(built):
    out = []
    for line in Path(built).read_text().splitlines():
        try:
            m = json.loads(line)
        except json.JSONDecodeError:
            continue  # cargo's own progress lines
        if m.get("reason") == "compiler-artifact" and m.get("executable") and m.get("profile", {}).get("test"):
            name = m["target"]["name"]
            kind = m["target"]["kind"][0]
            out.append((f"{m['package_id'].split('#')[0].rsplit('/', 1)[-1]} {kind} {name}", m["executable"], str(Path(m["manifest_path"]).parent)))
    return out


def run(item):
    label, exe, cwd = item
    started = time.monotonic()
    p = subprocess.run([exe], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, errors="replace")
    return label, p.returncode, p.stdout, time.monotonic() - started


def main():
    args = sys.argv[1:]
    jobs = 2
    if "--jobs" in args:
        i = args.index("--jobs")
        jobs = int(args[i + 1])
        del args[i : i + 2]
    items = binaries(args[0])
    if not items:
        print(f"run_tests: no test binary in {args[0]}", file=sys.stderr)
        return 2
    # The integration tests (slow, mostly waiting) first, so the short unit tests fill the gaps.
    items.sort(key=lambda it: (" test " not in it[0], it[0]))
    failed = []
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        for label, code, output, seconds in pool.map(run, items):
            print(f"     Running {label} ({seconds:.0f} s)\n{output}", flush=True)
            if code != 0:
                failed.append(label)
    if failed:
        print("run_tests: failed: " + "; ".join(failed), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
