"""Writes crates/formats/tests/fixtures/small.h5 with h5py (PyPI `h5py`), the library Keras
files come from, in the layout Keras 2 uses: libver "earliest" (superblock 0, v1 object
headers, symbol-table groups), nested groups, contiguous f32/f64/i16 datasets, a big-endian
dataset, a 2-D i32 dataset, fixed-length and variable-length string attributes, and enough
members in one group to split its B-tree. Invented numbers, nothing from any release.

Usage: python3 -m pip install h5py numpy && python3 scripts/make_hdf5_fixture.py
"""
import json
import os

import h5py
import numpy as np

out = os.path.join(os.path.dirname(__file__), "..", "crates", "formats", "tests", "fixtures", "small.h5")
with h5py.File(out, "w", libver="earliest") as f:
    f.attrs["model_config"] = json.dumps({"class_name": "Model", "layers": [{"name": "dense", "units": 3}]})
    f.attrs["keras_version"] = np.bytes_(b"2.0.5")
    w = f.create_group("model_weights")
    w.attrs["layer_names"] = np.array([b"dense", b"many"], dtype="S5")
    d = w.create_group("dense").create_group("dense_1")
    w["dense"].attrs["weight_names"] = np.array([b"dense_1/kernel:0", b"dense_1/bias:0"])
    d.create_dataset("kernel:0", data=np.arange(6, dtype="<f4").reshape(2, 3) / 4)
    d.create_dataset("bias:0", data=np.array([-1.5, 0.25, 3.0], dtype="<f8"))
    many = w.create_group("many")
    for i in range(40):
        many.create_dataset(f"v{i:02d}", data=np.array([i], dtype="<i2"))
    f.create_dataset("big_endian", data=np.array([1.0, -2.0], dtype=">f4"))
    f.create_dataset("ints", data=np.array([[7, -8, 9]], dtype="<i4"))
print("wrote", os.path.normpath(out), os.path.getsize(out), "bytes")
