#!/usr/bin/env python3
"""Trains one PPO policy shared by every vehicle with RLlib, on a local Ray
cluster started on this machine (a head and two env-runner workers),
against swarmgate's PettingZoo parallel env. Distribution is Ray's: nothing
here spreads work by hand.

    python -m venv /tmp/rl && /tmp/rl/bin/pip install ./python "ray[rllib]" torch
    /tmp/rl/bin/python examples/rllib_ppo.py --iterations 20

Each iteration prints the mean episode return per vehicle (the paper's
normalised return: at most 400 per 400-step episode) and the env steps
sampled by the two workers. Pass --address to use a cluster started with
`ray start --head` instead of the one this script starts.
"""

import argparse

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

import swarmgate


def make_env(cfg):
    return ParallelPettingZooEnv(swarmgate.parallel_env(**cfg))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--formation", default="figure-eight-5",
                    help="a formation with one vehicle count (RLlib wants fixed agents)")
    ap.add_argument("--sensor", default="localization", choices=["localization", "landmarks"])
    ap.add_argument("--address", default=None, help="an existing Ray cluster (default: start one here)")
    a = ap.parse_args()
    ray.init(address=a.address, num_cpus=None if a.address else 3, include_dashboard=False)
    register_env("swarmgate", make_env)
    env_config = {"formation": a.formation, "sensor": a.sensor, "randomise_shift": 50.0}
    config = (
        PPOConfig()
        .environment("swarmgate", env_config=env_config)
        .env_runners(num_env_runners=2, num_cpus_per_env_runner=1, rollout_fragment_length=400)
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *args, **kwargs: "shared")
        .training(train_batch_size_per_learner=4000, minibatch_size=500, num_epochs=5, lr=3e-4, gamma=0.98)
    )
    algo = config.build_algo()
    for i in range(a.iterations):
        r = algo.train()
        runners = r.get("env_runners", {})
        ret = runners.get("episode_return_mean")
        agents = runners.get("agent_episode_returns_mean", {})
        per_vehicle = sum(agents.values()) / len(agents) if agents else None
        print(f"iteration {i + 1}: episode return {ret}, per vehicle {per_vehicle}, "
              f"env steps sampled {runners.get('num_env_steps_sampled_lifetime')}")
    algo.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()
