"""Model files from Python: the shipped models' Q values against a numpy
forward pass of the file's own tensors, a Python rollout of a model against
`swarmgate eval` in its own process (the same return), and a model written
from Python read, evaluated and flown by the binary."""

import json
import os
import subprocess

import numpy as np
import pytest
from safetensors.numpy import load_file

import swarmgate
from conftest import BIN, ROOT, free_udp_port
from swarmgate import _core

MODELS = os.path.join(ROOT, "models")


def numpy_q(path, states, head):
    """Q(s, .) from the safetensors tensors alone: ReLU MLP, PyTorch layout,
    an ensemble's members (``members.{k}.layers.*``) summed; the paper's
    single head reads state + one-hot action, one row each."""
    t = load_file(path)
    members = 1 + len({k.split(".")[1] for k in t if k.startswith("members.")})
    prefixes = [""] + [f"members.{k}." for k in range(1, members)]
    depth = sum(1 for k in t if k.startswith("layers.")) // 2
    nets = [[(t[f"{p}layers.{i}.weight"], t[f"{p}layers.{i}.bias"]) for i in range(depth)] for p in prefixes]

    def forward(x):
        total = 0
        for layers in nets:
            y = x
            for i, (w, b) in enumerate(layers):
                y = y @ w.T + b
                if i < len(layers) - 1:
                    y = np.maximum(y, 0)
            total = total + y
        return total

    if head == "multi":
        return forward(states)
    rows = [np.concatenate([states, np.tile(np.eye(5)[a], (len(states), 1))], axis=1) for a in range(5)]
    return np.stack([forward(r.astype(np.float32))[:, 0] for r in rows], axis=1)


@pytest.mark.parametrize("name", ["paper-localization", "paper-landmarks", "paper-relative-localization"])
def test_q_values_are_the_file_tensors_forward(name):
    path = os.path.join(MODELS, f"{name}.safetensors")
    pol = swarmgate.load_policy(path)
    preset = "paper-relative" if "relative" in name else "paper"
    env = swarmgate.parallel_env(formation="test", sensor=pol.sensor, preset=preset, seed=4)
    pol.check(env)
    obs, _ = env.reset()
    states = np.stack(list(obs.values()))
    rng = np.random.default_rng(0)
    states = np.concatenate([states, rng.normal(size=(20, states.shape[1])).astype(np.float32)])
    q = pol.q_values(states)
    assert q.shape == (len(states), 5)
    assert np.allclose(q, numpy_q(path, states, pol.head), rtol=1e-5, atol=1e-5)
    assert np.array_equal(pol.act(states), np.argmax(q, axis=1))


@pytest.mark.parametrize("sensor", ["localization", "landmarks"])
def test_an_ensembles_q_values_are_its_members_summed(sensor, tmp_path):
    ens = swarmgate.load_policy(os.path.join(MODELS, f"{sensor}.safetensors"))
    assert ens.members == 2 and ens.metadata["members"] == 2
    env = swarmgate.parallel_env(formation="figure-eight-5", sensor=sensor, preset=ens.preset, seed=3)
    ens.check(env)
    # Each member as a model of its own, with the ensemble's own state spec
    # (canonical frame included; the env's spec leaves that to the agent).
    parts = [swarmgate.Policy(_core.save_policy(str(tmp_path / f"m{k}.safetensors"),
                                                [(w.copy(), b.copy()) for w, b in ens.weights(k)],
                                                ens.metadata["obs_spec"], ens.preset, "", 0, 0))
             for k in range(ens.members)]
    assert not np.array_equal(ens.weights(0)[0][0], ens.weights(1)[0][0])
    obs, _ = env.reset()
    rng = np.random.default_rng(1)
    states = np.concatenate([np.stack(list(obs.values())), rng.normal(size=(40, len(ens.layout))).astype(np.float32)])
    q = ens.q_values(states)
    assert np.allclose(q, parts[0].q_values(states) + parts[1].q_values(states), rtol=1e-5, atol=1e-5)
    assert not np.allclose(q, 2 * parts[0].q_values(states), rtol=1e-3, atol=1e-3)
    assert np.array_equal(ens.act(states), np.argmax(q, axis=1))
    with pytest.raises(ValueError, match="2 member"):
        ens.weights(2)


def python_return(policy, formation, sensor, seeds):
    """Mean episode return (mean over vehicles) of the greedy policy on eval's
    episodes: episode s has seed derive(0, "eval-episode", s)."""
    env = swarmgate.parallel_env(formation=formation, sensor=sensor, preset=policy.preset)
    policy.check(env)
    returns = []
    for s in range(seeds):
        obs, _ = env.reset(seed=_core.derive(0, "eval-episode", s))
        total = 0.0
        while env.agents:
            acts = policy.act(np.stack([obs[a] for a in env.agents]))
            obs, rew, _, _, _ = env.step({a: int(x) for a, x in zip(env.agents, acts)})
            total += np.mean(list(rew.values()))
        returns.append(total)
    return float(np.mean(returns))


def rust_return(model, formation_file, sensor, seeds, out):
    subprocess.run([BIN, "eval", "--set", formation_file, "--sensor", sensor, "--policy", f"{model}@greedy",
                    "--seeds", str(seeds), "--no-plots", "--out", str(out)],
                   check=True, capture_output=True, text=True)
    rows = json.load(open(out / "eval.json"))["rows"]
    (row,) = [r for r in rows if r["policy"] not in ("random", "classical") and "oracle" not in r["policy"]]
    return row["mean_return"]


@pytest.mark.parametrize("sensor", ["localization", "landmarks"])
def test_a_python_rollout_of_the_shipped_agent_is_swarmgate_evals(sensor, tmp_path):
    model = os.path.join(MODELS, f"{sensor}.safetensors")
    f = os.path.join(ROOT, "formations", "test", "figure-eight-5.toml")
    rust = rust_return(model, f, sensor, 2, tmp_path)
    py = python_return(swarmgate.load_policy(model), "figure-eight-5", sensor, 2)
    assert abs(py - rust) <= 1e-9 * max(1.0, abs(rust)), (py, rust)
    assert rust > 250  # the shipped agent flies it


def test_a_model_written_from_python_is_read_evaluated_and_flown_by_the_binary(tmp_path):
    env = swarmgate.parallel_env(formation="figure-eight-5", sensor="localization", preset="tuned")
    d = env.observation_space("vehicle_0").shape[0]
    rng = np.random.default_rng(7)
    sizes = [d, 64, 64, 5]
    layers = [(rng.normal(0, 0.3, (o, i)).astype(np.float32), rng.normal(0, 0.1, o).astype(np.float32))
              for i, o in zip(sizes, sizes[1:])]
    path = tmp_path / "exported.safetensors"
    pol = swarmgate.save_policy(path, layers, env, training_command="test", seed=7, episodes=0)
    back = swarmgate.load_policy(path, sensor="localization")
    for (w, b), (w2, b2) in zip(layers, back.weights()):
        assert np.array_equal(w, w2) and np.array_equal(b, b2)
    assert back.head == "multi" and back.layout == pol.layout
    obs, _ = env.reset(seed=1)
    states = np.stack(list(obs.values()))
    assert np.allclose(back.q_values(states), numpy_q(str(path), states, "multi"), rtol=1e-5, atol=1e-5)
    f = os.path.join(ROOT, "formations", "test", "figure-eight-5.toml")
    rust = rust_return(str(path), f, "localization", 2, tmp_path / "eval")
    assert abs(python_return(back, "figure-eight-5", "localization", 2) - rust) <= 1e-9 * max(1.0, abs(rust))
    run = subprocess.run([BIN, "sitl", "--model", str(path), "--vehicles", "3", "--demo", "--lockstep",
                          "--duration", "30", "--endpoint", f"udpout:127.0.0.1:{free_udp_port()}"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]


def test_bad_model_input_raises_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        swarmgate.load_policy(tmp_path / "missing.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a valid safetensors"):
        swarmgate.load_policy(junk)
    with pytest.raises(ValueError, match="sensor"):
        swarmgate.load_policy(os.path.join(MODELS, "localization.safetensors"), sensor="landmarks")
    pol = swarmgate.load_policy(os.path.join(MODELS, "localization.safetensors"))
    with pytest.raises(ValueError, match="reads states of"):
        pol.q_values(np.zeros((2, 3), np.float32))
    with pytest.raises(ValueError, match="laid out"):
        pol.check(swarmgate.parallel_env(sensor="landmarks"))
    env = swarmgate.parallel_env(sensor="localization")
    d = env.observation_space("vehicle_0").shape[0]
    with pytest.raises(ValueError, match="one per action"):
        swarmgate.save_policy(tmp_path / "m.safetensors", [(np.zeros((4, d)), np.zeros(4))], env)
    with pytest.raises(ValueError, match="do not follow"):
        swarmgate.save_policy(tmp_path / "m.safetensors", [(np.zeros((5, d + 1)), np.zeros(5))], env)
    with pytest.raises(ValueError, match="NaN"):
        swarmgate.save_policy(tmp_path / "m.safetensors", [(np.full((5, d), np.nan), np.zeros(5))], env)
    assert not (tmp_path / "m.safetensors").exists()
