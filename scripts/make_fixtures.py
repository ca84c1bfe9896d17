#!/usr/bin/env python3
"""Writes the small test fixtures of crates/dataset/tests/fixtures with real numpy.

The files mimic the layout of the MINT-RVAE release (an object array of frames, each a list of
per-person dicts) with made-up people, so numpy itself is the independent writer our reader is
tested against. `expected.json` holds what numpy and plain Python say the files contain.
Nothing of the release is copied. Run: python3 scripts/make_fixtures.py (needs numpy).
"""
import io
import json
import os
import pickle
import zipfile

import numpy as np

OUT = os.path.join(os.path.dirname(__file__), "..", "crates", "dataset", "tests", "fixtures")
EMOTIONS = ["angry", "disgust", "fear", "happy", "sad", "surprise", "neutral"]


def person(rng, x1, y1, w, h, label, face=True):
    box = np.array([x1, y1, x1 + w, y1 + h], dtype=np.int32)
    kx = x1 + rng.uniform(0.1, 0.9, 17) * w
    ky = y1 + rng.uniform(0.05, 0.95, 17) * h
    conf = rng.uniform(0.3, 1.0, 17)
    pose = np.stack([kx, ky, conf], axis=1).astype(np.float32)
    if face:
        e = rng.uniform(0.0, 1.0, 7)
        feature_emotion = (e / e.sum() * 100.0).astype(np.float64)
        emotion = EMOTIONS[int(np.argmax(feature_emotion))]
        region = (np.int32(x1 + w // 3), np.int32(y1), np.int32(w // 3), np.int32(h // 6))
        # Face-mesh points are kept on a few faces only, to keep the fixtures small.
        landmarks = rng.uniform(0, 1, (468, 2)) if rng.uniform() < 0.1 else None
    else:
        feature_emotion = np.zeros(7, dtype=np.float64)
        emotion, region, landmarks = "unknown", None, None
    return {
        "box": box,
        "pose": pose,
        "emotion": emotion,
        "feature_emotion": feature_emotion,
        "region": region,
        "label": "interaction" if label else "no_interaction",
        "landmarks": landmarks,
        "gaze_stability": "High" if face else "None",
    }


def object_array(frames):
    arr = np.empty(len(frames), dtype=object)
    for i, f in enumerate(frames):
        arr[i] = f
    return arr


def walker_session(seed, n_frames, onset, empty=(0, 1), no_face=(), duplicate=(), second=()):
    """One person walking right and growing; labels turn positive at `onset`."""
    rng = np.random.RandomState(seed)
    frames = []
    for i in range(n_frames):
        if i in empty:
            frames.append([])
            continue
        x1, y1, w, h = 100 + 6 * i, 80 + i, 120 + 2 * i, 300 + 3 * i
        people = [person(rng, x1, y1, w, h, i >= onset, face=i not in no_face)]
        if i in duplicate:  # a near-identical second box, as the detector sometimes emits
            people.append(person(rng, x1 + 3, y1 + 2, w - 4, h - 5, i >= onset))
        if i in second:  # a different person far to the right
            people.append(person(rng, 500, 100, 100, 250, False))
        frames.append(people)
    return frames


def summary(frames):
    persons = [p for f in frames for p in f]
    by = {}
    for f in frames:
        by[str(len(f))] = by.get(str(len(f)), 0) + 1
    return {
        "frames": len(frames),
        "detections": len(persons),
        "intent_detections": sum(p["label"] == "interaction" for p in persons),
        "frames_by_persons": by,
        "no_face": sum(not np.any(p["feature_emotion"]) for p in persons),
    }


def save(name, frames, compressed=False, as_2d=False):
    path = os.path.join(OUT, name)
    # np.array over frames that all hold one person makes a [frames, 1] array of dicts, as in
    # 31 of the release's files; object_array keeps the 1-D list-per-frame layout.
    data = np.array(frames, dtype=object) if as_2d else object_array(frames)
    (np.savez_compressed if compressed else np.savez)(path, dataset=data)
    return path


def main():
    os.makedirs(OUT, exist_ok=True)
    expected = {"sessions": {}}

    sessions = {
        # Env1 date; onset at frame 12; a duplicate detection at 8; a face lost at 5 and 6.
        "feature_session_20250507_120000.npz": walker_session(1, 30, 12, no_face=(5, 6), duplicate=(8,)),
        # Env1 date, stored compressed (deflate), never positive, one person in every frame:
        # saved as a [20, 1] array.
        "feature_session_20250723_093000.npz": walker_session(2, 20, 99, empty=()),
        # Env2 date; a second, distinct person for frames 4..9.
        "feature_session_20250730_170000.npz": walker_session(3, 25, 5, empty=(), second=range(4, 10)),
    }
    for i, (name, frames) in enumerate(sessions.items()):
        save(name, frames, compressed=(i == 1), as_2d=(i == 1))
        assert (i == 1) == (np.load(os.path.join(OUT, name), allow_pickle=True)["dataset"].ndim == 2)
        s = summary(frames)
        first = next(p for f in frames for p in f)
        s["first_box"] = first["box"].tolist()
        s["first_pose"] = first["pose"].astype(float).tolist()
        s["first_feature_emotion"] = first["feature_emotion"].tolist()
        expected["sessions"][name] = s
    total = {k: sum(s[k] for s in expected["sessions"].values()) for k in ["frames", "detections", "intent_detections", "no_face"]}
    by = {}
    for s in expected["sessions"].values():
        for k, v in s["frames_by_persons"].items():
            by[k] = by.get(k, 0) + v
    total["frames_by_persons"] = by
    total["sessions"] = len(sessions)
    expected["total"] = total

    # Bad inputs, each in its own folder so a directory scan meets exactly one problem.
    bad = os.path.join(OUT, "bad")
    os.makedirs(bad, exist_ok=True)
    good = open(os.path.join(OUT, "feature_session_20250507_120000.npz"), "rb").read()
    open(os.path.join(bad, "truncated.npz"), "wb").write(good[: len(good) // 2])
    flipped = bytearray(good)
    flipped[len(good) // 3] ^= 0xFF
    open(os.path.join(bad, "corrupt.npz"), "wb").write(bytes(flipped))
    np.savez(os.path.join(bad, "not_release.npz"), weights=np.arange(6, dtype=np.float32).reshape(2, 3))
    f = walker_session(4, 6, 99, empty=())
    f[3][0]["pose"][5, 1] = np.nan
    save(os.path.join("bad", "nan_pose.npz"), f)
    f = walker_session(5, 6, 99, empty=())
    f[2][0]["pose"] = f[2][0]["pose"][:16]
    save(os.path.join("bad", "short_pose.npz"), f)
    f = walker_session(6, 6, 99, empty=())
    f[4][0]["label"] = "maybe"
    save(os.path.join("bad", "bad_label.npz"), f)
    save(os.path.join("bad", "empty_session.npz"), [])

    class Evil:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    payload = pickle.dumps(Evil(), protocol=3)
    npy = io.BytesIO()
    header = "{'descr': '|O', 'fortran_order': False, 'shape': (1,), }"
    header += " " * (63 - len(header) % 64) + "\n"
    npy.write(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode() + payload)
    with zipfile.ZipFile(os.path.join(bad, "evil.npz"), "w") as z:
        z.writestr("dataset.npy", npy.getvalue())

    # The same small structure under every pickle protocol our reader claims (2-5).
    frames = walker_session(7, 3, 1, empty=())
    arr = object_array(frames)
    for proto in (2, 3, 4, 5):
        open(os.path.join(OUT, f"frames_protocol{proto}.pkl"), "wb").write(pickle.dumps(arr, protocol=proto))
    expected["pickle"] = {
        "frames": len(frames),
        "first_pose": frames[0][0]["pose"].astype(float).tolist(),
        "first_box": frames[0][0]["box"].tolist(),
        "region": [int(v) for v in frames[0][0]["region"]],
        "labels": [p["label"] for f in frames for p in f],
    }

    with open(os.path.join(OUT, "expected.json"), "w") as fh:
        json.dump(expected, fh, indent=1, sort_keys=True)
        fh.write("\n")
    print("wrote fixtures to", os.path.normpath(OUT))


if __name__ == "__main__":
    main()
