#!/usr/bin/env python3
"""Compare two `beckon extract` runs of the same video, frame by frame (stdlib only).

    python3 scripts/compare_perception.py A_DIR B_DIR [SESSION]

Each frame's persons of A and B are matched greedily by box IoU (>= 0.5, best first). Prints one
JSON object: detections in each, matched, A's persons B missed (and B's extra), box IoU of the
matches, and the keypoint distance of the matches in pixels and as a share of A's box height,
over keypoints with visibility > 0.5 in both. A is the reference (e.g. `--yolo-input square`).
"""
import json
import statistics
import sys
from pathlib import Path


def frames(folder, session):
    path = Path(folder) / "sessions" / f"{session}.jsonl"
    out = {}
    with open(path) as f:
        for n, line in enumerate(f, 1):
            try:
                rec = json.loads(line)
                out[rec["frame"]] = rec["persons"]
            except (ValueError, KeyError) as e:
                sys.exit(f"compare_perception: {path}: line {n}: {e}")
    return out


def iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def match(pa, pb):
    """Greedy matching of two frames' persons by box IoU (>= 0.5, best first): (iou, i, j)."""
    pairs = sorted(((iou(x["box"], y["box"]), i, j) for i, x in enumerate(pa) for j, y in enumerate(pb)), reverse=True)
    used_a, used_b, out = set(), set(), []
    for o, i, j in pairs:
        if o < 0.5 or i in used_a or j in used_b:
            continue
        used_a.add(i)
        used_b.add(j)
        out.append((o, i, j))
    return out


def quantile(v, q):
    if not v:
        return None
    s = sorted(v)
    return s[round((len(s) - 1) * q)]


def main():
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__.strip().splitlines()[2].strip())
    a_dir, b_dir = sys.argv[1], sys.argv[2]
    session = sys.argv[3] if len(sys.argv) == 4 else None
    if session is None:
        names = sorted(p.stem for p in (Path(a_dir) / "sessions").glob("*.jsonl"))
        if len(names) != 1:
            sys.exit(f"compare_perception: {a_dir}: {len(names)} sessions; name one")
        session = names[0]
    a, b = frames(a_dir, session), frames(b_dir, session)
    common = sorted(set(a) & set(b))
    n_a = n_b = matched = 0
    ious, px, rel, missed_scores = [], [], [], []
    for f in common:
        pa, pb = a[f], b[f]
        n_a, n_b = n_a + len(pa), n_b + len(pb)
        pairs = match(pa, pb)
        used_a = {i for _, i, _ in pairs}
        for o, i, j in pairs:
            matched += 1
            ious.append(o)
            h = max(1.0, pa[i]["box"][3] - pa[i]["box"][1])
            for ka, kb in zip(pa[i]["keypoints"], pb[j]["keypoints"]):
                if ka[2] > 0.5 and kb[2] > 0.5:
                    d = ((ka[0] - kb[0]) ** 2 + (ka[1] - kb[1]) ** 2) ** 0.5
                    px.append(d)
                    rel.append(d / h)
        missed_scores += [pa[i]["score"] for i in range(len(pa)) if i not in used_a]
    report = {
        "session": session,
        "frames": len(common),
        "frames_with_a_person": {"a": sum(1 for f in common if a[f]), "b": sum(1 for f in common if b[f])},
        "detections": {"a": n_a, "b": n_b},
        "matched": matched,
        "a_missed_by_b": n_a - matched,
        "b_extra": n_b - matched,
        "missed_score_median": quantile(missed_scores, 0.5),
        "box_iou": {"median": quantile(ious, 0.5), "p05": quantile(ious, 0.05)},
        "keypoint_px": {"n": len(px), "median": quantile(px, 0.5), "p95": quantile(px, 0.95), "mean": statistics.fmean(px) if px else None},
        "keypoint_share_of_box_height": {"median": quantile(rel, 0.5), "p95": quantile(rel, 0.95)},
    }
    print(json.dumps(report))


if __name__ == "__main__":
    main()
