#!/usr/bin/env python3
"""Opens the shipped models with the `safetensors` Python package (as a
PyTorch or NumPy user would), checks the metadata contract the README describes
and runs the network in NumPy on one state (every member of an ensemble,
summed) to show the layout is usable outside swarmgate. Run by .ci/run;
exits non-zero on any problem."""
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
        members = int(meta.get("members", "1"))
        prefixes = [""] + [f"members.{k}." for k in range(1, members)]
        nets = []
        for pre in prefixes:
            layers = sorted({k.split(".")[-2] for k in f.keys() if k.startswith(pre + "layers.")}, key=int)
            nets.append([(f.get_tensor(f"{pre}layers.{l}.weight"), f.get_tensor(f"{pre}layers.{l}.bias"))
                         for l in layers])
        assert sum(2 * len(n) for n in nets) == len(f.keys()), f"{path}: tensors beyond {members} member(s)"
    n_in = nets[0][0][0].shape[1]
    extra = 5 if meta["head"] == "single" else 0
    assert n_in == len(layout) + extra, f"{path}: input {n_in} vs layout {len(layout)} + {extra}"
    x0 = np.zeros((5, n_in), dtype=np.float32) if extra else np.zeros((1, n_in), dtype=np.float32)
    if extra:
        x0[:, len(layout):] = np.eye(5, dtype=np.float32)
    x = 0
    for layers in nets:
        assert [w.shape for w, _ in layers] == [w.shape for w, _ in nets[0]], f"{path}: members differ in shape"
        y = x0
        for i, (w, b) in enumerate(layers):
            y = y @ w.T + b
            if i + 1 < len(layers):
                y = np.maximum(y, 0)
        x = x + y
    q = x.reshape(-1)
    assert q.shape == (5,) and np.all(np.isfinite(q)), q
    print(f"{path}: {meta['preset']} preset, {sensor}, {len(layout)} inputs, hidden {meta['hidden']}, "
          f"{members} member(s), Q(0) = {np.round(q, 3)}")


for p, s in [("models/localization.safetensors", "localization"), ("models/landmarks.safetensors", "landmarks"),
             ("models/paper-localization.safetensors", "localization"), ("models/paper-landmarks.safetensors", "landmarks"),
             ("models/paper-relative-localization.safetensors", "localization"),
             ("models/paper-relative-landmarks.safetensors", "landmarks"),
             ("models/light-localization.safetensors", "localization"),
             ("models/light-landmarks.safetensors", "landmarks")]:
    check(p, s)
print("model files OK")
sys.exit(0)
