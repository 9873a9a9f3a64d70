"""A short stable-baselines3 DQN run on the Gymnasium env, exported with
`swarmgate.save_policy`: the Rust agent's Q values are SB3's, SB3 flying
eval's episodes in Python scores what `swarmgate eval` scores with the
exported file, and `swarmgate sitl --model` flies it."""

import json
import os
import subprocess

import gymnasium
import numpy as np
import pytest
import torch
from stable_baselines3 import DQN

import swarmgate
from conftest import BIN, ROOT, free_udp_port
from swarmgate import _core

ID = "swarmgate/Formation-v0"


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    torch.set_num_threads(1)
    env = gymnasium.make(ID, formation="gen:all:1000:20", sensor="localization", randomise_shift=50.0)
    model = DQN("MlpPolicy", env, learning_starts=500, train_freq=4, batch_size=32,
                target_update_interval=500, exploration_fraction=0.5, seed=3, verbose=0)
    model.learn(total_timesteps=4000)
    path = tmp_path_factory.mktemp("sb3") / "exported.safetensors"
    pol = swarmgate.save_policy(path, model, env, training_command="tests/py/test_sb3.py", seed=3, episodes=10)
    return model, env, path, pol


def test_the_exported_file_gives_sb3s_q_values(trained):
    model, env, path, pol = trained
    back = swarmgate.load_policy(path, sensor="localization")
    assert [w.shape for w, _ in back.weights()] == [(64, env.observation_space.shape[0]), (64, 64), (5, 64)]
    obs = []
    o, _ = env.reset(seed=9)
    for k in range(200):
        obs.append(o)
        o, *_ = env.step(k % 5)
    obs = np.stack(obs).astype(np.float32)
    with torch.no_grad():
        q_sb3 = model.q_net(torch.as_tensor(obs)).numpy()
    assert np.allclose(back.q_values(obs), q_sb3, rtol=1e-5, atol=1e-5)
    assert np.array_equal(back.act(obs), model.predict(obs, deterministic=True)[0])


def test_sb3_in_python_scores_what_swarmgate_eval_scores_with_the_file(trained, tmp_path):
    model, _, path, _ = trained
    f = os.path.join(ROOT, "formations", "test", "figure-eight-5.toml")
    subprocess.run([BIN, "eval", "--set", f, "--sensor", "localization", "--policy", f"{path}@greedy",
                    "--seeds", "2", "--no-plots", "--out", str(tmp_path)], check=True, capture_output=True)
    rows = json.load(open(tmp_path / "eval.json"))["rows"]
    (rust,) = [r["mean_return"] for r in rows if r["policy"] not in ("random", "classical")
               and "oracle" not in r["policy"]]
    env = swarmgate.parallel_env(formation="figure-eight-5", sensor="localization", preset="tuned")
    returns = []
    for s in range(2):
        obs, _ = env.reset(seed=_core.derive(0, "eval-episode", s))
        total = 0.0
        while env.agents:
            acts, _ = model.predict(np.stack([obs[a] for a in env.agents]), deterministic=True)
            obs, rew, _, _, _ = env.step({a: int(x) for a, x in zip(env.agents, acts)})
            total += np.mean(list(rew.values()))
        returns.append(total)
    assert abs(np.mean(returns) - rust) <= 1e-9 * max(1.0, abs(rust)), (returns, rust)


def test_the_sitl_flies_the_exported_model(trained, tmp_path):
    _, _, path, _ = trained
    run = subprocess.run([BIN, "sitl", "--model", str(path), "--sensor", "localization", "--vehicles", "3",
                          "--demo", "--lockstep", "--duration", "40",
                          "--endpoint", f"udpout:127.0.0.1:{free_udp_port()}"],
                         capture_output=True, text=True, timeout=180)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "distance to slot" in run.stderr + run.stdout
