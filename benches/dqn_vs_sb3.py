#!/usr/bin/env python3
"""Our Rust DQN against stable-baselines3's DQN on the same environment and
the same budget of vehicle-steps, side by side in one run: wall time, and S
on F_test from `swarmgate eval` (10 episodes, the same oracle).

- Rust: `swarmgate train` with the `tuned` preset minus the oracle's
  demonstrations (they are extra data SB3 does not get) and with epsilon
  decayed over the first tenth of the episodes, as SB3's default
  `exploration_fraction` does; `--episodes` sets the budget.
- SB3: `DQN("MlpPolicy")` with its default hyper-parameters (learning
  starts and exploration matched) for exactly as many env-steps as the Rust
  run took vehicle-steps, on the same formations (generator seed 1000) and
  randomisation, on the same state (the tuned layout), one torch thread;
  exported with `swarmgate.save_policy`.

    pip install ./python stable-baselines3    # in a virtualenv
    python benches/dqn_vs_sb3.py [--episodes 100] [--sensor localization]

It builds the release binary first (cargo), unless SWARMGATE_BIN names one.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium
import torch
from safetensors import safe_open
from stable_baselines3 import DQN

import swarmgate

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.environ.get("SWARMGATE_BIN", os.path.join(ROOT, "target", "release", "swarmgate"))
TRAIN = ["--set", "gen:all:1000:100", "--randomise-shift", "100", "--randomise-turns"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--sensor", default="localization", choices=["localization", "landmarks"])
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(1)
    if "SWARMGATE_BIN" not in os.environ:
        # The binary this checkout builds, so the script runs on its own.
        subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)
    out = tempfile.mkdtemp(prefix="dqn-vs-sb3-")
    with safe_open(os.path.join(ROOT, "models", f"{a.sensor}.safetensors"), "np") as f:
        preset = json.loads(f.metadata()["dqn_config"])
    preset["name"] = "tuned-no-demo"
    preset["dqn"].pop("demo", None)
    preset["dqn"]["epsilon"]["decay_episodes"] = max(1, a.episodes // 10)
    pfile = os.path.join(out, "preset.json")
    json.dump(preset, open(pfile, "w"))
    rust = os.path.join(out, "rust.safetensors")
    t0 = time.perf_counter()
    subprocess.run([BIN, "train", "--preset", pfile, "--sensor", a.sensor, "--episodes", str(a.episodes),
                    "--seed", str(a.seed), "--validation-set", "gen:all:2000:20", "--jobs", "1", "--out", rust]
                   + TRAIN, check=True, capture_output=True)
    rust_s = time.perf_counter() - t0
    steps = json.load(open(os.path.join(out, "rust.json")))["transitions"]  # vehicle-steps

    env = gymnasium.make("swarmgate/Formation-v0", formation="gen:all:1000:100", sensor=a.sensor,
                         randomise_shift=100.0, randomise_turns=True)
    d = preset["dqn"]
    common = dict(learning_starts=d["learn_start"], exploration_fraction=0.1, exploration_final_eps=0.05,
                  seed=a.seed, verbose=0)
    runs = {
        # SB3's own defaults.
        "sb3-defaults": dict(common),
        # The Rust learner's hyper-parameters where SB3 has them (network,
        # learning rate, discount, batch, target sync, updates per step;
        # SB3's DQN has no double-DQN, n-step return or weight average).
        "sb3-matched": dict(common, learning_rate=d["optim"]["lr"], gamma=d["gamma"], batch_size=d["batch"],
                            target_update_interval=d["target_sync"], train_freq=4,
                            policy_kwargs={"net_arch": list(d["hidden"])}),
    }
    walls, files = {}, []
    for name, kw in runs.items():
        model = DQN("MlpPolicy", env, **kw)
        t0 = time.perf_counter()
        model.learn(total_timesteps=steps)
        walls[name] = time.perf_counter() - t0
        f = os.path.join(out, f"{name}.safetensors")
        swarmgate.save_policy(f, model, env, training_command=f"benches/dqn_vs_sb3.py ({name})", seed=a.seed)
        files.append(f)

    subprocess.run([BIN, "eval", "--set", "test", "--sensor", a.sensor, "--seeds", "10", "--no-plots",
                    "--policy", ",".join(["random", "classical"] + [f"{m}@greedy" for m in [rust] + files] + ["oracle"]), "--oracle-cache",
                    os.path.join(ROOT, "target", "oracle-cache"), "--out", os.path.join(out, "eval")],
                   check=True, capture_output=True)
    rows = json.load(open(os.path.join(out, "eval", "eval.json")))["rows"]
    print(f"budget: {steps:,} vehicle-steps ({a.episodes} Rust episodes), sensor {a.sensor}, one core each")
    print(f"wall time: Rust {rust_s:.1f} s (demonstrations off; validation every 25 episodes included)")
    for name, w in walls.items():
        print(f"wall time: {name} {w:.1f} s ({w / rust_s:.1f}x the Rust run)")
    print("S on F_test (10 episodes):")
    for r in rows:
        if "oracle" in r["policy"] or r["policy"] == "random":
            continue
        print(f"  {r['formation']:18s} {r['policy']:36s} S {r['score']:6.3f}  tracking {r['tracking_error_m']:.2f} m")
    print(f"files in {out}")


if __name__ == "__main__":
    sys.exit(main())
