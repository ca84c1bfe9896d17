#!/usr/bin/env python3
"""The test gate's check that no crate's files import each other in a circle (issue 53).

For every `crates/*/src`, a file's edges are the sibling modules its code names as
`crate::module` (in `use` lines, braces included, and in paths); comments and `#[cfg(test)]`
modules are left out, since tests may reach anywhere. Prints each circle found and exits 1 if
there is any.

Usage: scripts/file_cycles.py [CRATES_DIR]   (default: crates)
"""

import os
import re
import sys


def edges(src):
    graph = {}
    for name in sorted(os.listdir(src)):
        if not name.endswith(".rs"):
            continue
        module = name[:-3]
        with open(os.path.join(src, name), encoding="utf-8") as f:
            text = f.read().split("#[cfg(test)]")[0]
        code = "\n".join(line for line in text.split("\n") if not line.strip().startswith("//"))
        named = set(re.findall(r"crate::([a-z_0-9]+)", code))
        for group in re.findall(r"use crate::\{([^}]*)\}", code):
            named |= {part.strip().split("::")[0] for part in group.split(",") if part.strip()[:1].islower()}
        graph[module] = sorted(m for m in named if m not in (module, "lib") and os.path.exists(os.path.join(src, m + ".rs")))
    return graph


def circles(graph):
    found, state = [], {}

    def visit(node, path):
        state[node] = "open"
        path.append(node)
        for nxt in graph.get(node, []):
            if state.get(nxt) == "open":
                found.append(path[path.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, path)
        path.pop()
        state[node] = "done"

    for node in graph:
        if node not in state:
            visit(node, [])
    return found


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "crates"
    bad = 0
    for crate in sorted(os.listdir(root)):
        src = os.path.join(root, crate, "src")
        if not os.path.isdir(src):
            continue
        for c in circles(edges(src)):
            print(f"{src}: files import each other in a circle: {' -> '.join(c)}")
            bad += 1
    if bad:
        sys.exit(1)
    print("file_cycles: no crate's files import each other in a circle")


if __name__ == "__main__":
    main()
