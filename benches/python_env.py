#!/usr/bin/env python3
"""Vehicle-steps per second from Python, side by side in one run on one
core: swarmgate's native Gymnasium vector env at K = 1, 64, 1,024 and
16,384, its PettingZoo parallel env, VMAS's `navigation` scenario with the
same number of agents (CPU, one torch thread), and stable-baselines3's DQN
learning on our env (env-steps/s of the whole learn loop).

Needs the package (`pip install ./python`, release build for honest
figures) and, for the peers, `pip install vmas stable-baselines3`:

    python benches/python_env.py [--seconds 3]
"""

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium
import numpy as np

import swarmgate

ID = "swarmgate/Formation-v0"


def timed(step, seconds):
    """Calls step() until `seconds` have passed; returns calls per second."""
    step()
    n, t0 = 0, time.perf_counter()
    while True:
        step()
        n += 1
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n / dt


def ours_vector(k, seconds):
    env = gymnasium.make_vec(ID, num_envs=k, formation="train")
    env.reset(seed=0)
    acts = np.random.default_rng(0).integers(0, 5, size=(64, k))
    i = [0]

    def step():
        env.step(acts[i[0] % 64])
        i[0] += 1

    return timed(step, seconds) * k


def ours_parallel(seconds):
    env = swarmgate.parallel_env(formation="figure-eight-5", seed=0)
    env.reset()
    n = len(env.agents)

    def step():
        if not env.agents:
            env.reset()
        env.step({a: 4 for a in env.agents})

    return timed(step, seconds) * n


def vmas_navigation(k, seconds):
    import torch
    import vmas

    torch.set_num_threads(1)
    agents = min(k, 4)
    envs = max(1, k // agents)
    env = vmas.make_env("navigation", num_envs=envs, device="cpu", continuous_actions=False,
                        n_agents=agents, seed=0)
    env.reset()
    acts = [torch.randint(0, 5, (envs,)) for _ in range(agents)]
    return timed(lambda: env.step(acts), seconds) * envs * agents


def sb3_dqn(steps):
    import torch
    from stable_baselines3 import DQN

    torch.set_num_threads(1)
    env = gymnasium.make(ID, formation="train")
    model = DQN("MlpPolicy", env, learning_starts=1000, train_freq=4, seed=0, verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    return steps / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--sb3-steps", type=int, default=20_000)
    a = ap.parse_args()
    print("vehicle-steps per second, one core (OMP_NUM_THREADS=1)")
    rows = []
    for k in (1, 64, 1024, 16384):
        rows.append((f"swarmgate vector env, K = {k}", ours_vector(k, a.seconds)))
        try:
            rows.append((f"VMAS navigation, {k} agents", vmas_navigation(k, a.seconds)))
        except ImportError:
            rows.append((f"VMAS navigation, {k} agents", None))
    rows.append(("swarmgate PettingZoo parallel env, figure-eight-5 (5 agents)", ours_parallel(a.seconds)))
    try:
        rows.append(("stable-baselines3 DQN learning on swarmgate/Formation-v0 (env-steps/s)", sb3_dqn(a.sb3_steps)))
    except ImportError:
        rows.append(("stable-baselines3 DQN learning on swarmgate/Formation-v0 (env-steps/s)", None))
    for name, v in rows:
        print(f"{name:75s} {'not installed' if v is None else f'{v:14,.0f}'}")


if __name__ == "__main__":
    main()
