#!/usr/bin/env python3
"""Opens the shipped models with the `safetensors` Python package (as a
PyTorch or NumPy user would), checks the metadata contract the README describes
and runs the network in NumPy on one state to show the layout is
usable outside swarmgate. Run by .ci/run; exits non-zero on any problem."""
import json
import sys

import numpy as np
from safetensors import safe_open

REQUIRED = ["format", "preset", "sensor", "head", "hidden", "actions", "obs_layout", "obs_spec",
            "normalisation", "dt", "a_max", "dqn_config", "training_command", "seed", "episodes"]


def check(path, sensor):
    with safe_open(path, framework="np") as f:
        meta = f.metadata()
        missing = [k for k in REQUIRED if k not in meta]
        assert not missing, f"{path}: metadata lacks {missing}"
        assert meta["sensor"] == sensor, (path, meta["sensor"])
        layout = meta["obs_layout"].split(",")
        spec = json.loads(meta["obs_spec"])
        assert spec["sensor"] == sensor
        layers = sorted({k.split(".")[1] for k in f.keys()}, key=int)
        ws = [f.get_tensor(f"layers.{l}.weight") for l in layers]
        bs = [f.get_tensor(f"layers.{l}.bias") for l in layers]
    n_in = ws[0].shape[1]
    extra = 5 if meta["head"] == "single" else 0
    assert n_in == len(layout) + extra, f"{path}: input {n_in} vs layout {len(layout)} + {extra}"
    x = np.zeros((5, n_in), dtype=np.float32) if extra else np.zeros((1, n_in), dtype=np.float32)
    if extra:
        x[:, len(layout):] = np.eye(5, dtype=np.float32)
    for i, (w, b) in enumerate(zip(ws, bs)):
        x = x @ w.T + b
        if i + 1 < len(ws):
            x = np.maximum(x, 0)
    q = x.reshape(-1)
    assert q.shape == (5,) and np.all(np.isfinite(q)), q
    print(f"{path}: {meta['preset']} preset, {sensor}, {len(layout)} inputs, hidden {meta['hidden']}, Q(0) = {np.round(q, 3)}")


for p, s in [("models/localization.safetensors", "localization"), ("models/landmarks.safetensors", "landmarks"),
             ("models/paper-localization.safetensors", "localization"), ("models/paper-landmarks.safetensors", "landmarks"),
             ("models/paper-relative-localization.safetensors", "localization"),
             ("models/paper-relative-landmarks.safetensors", "landmarks")]:
    check(p, s)
print("model files OK")
sys.exit(0)
