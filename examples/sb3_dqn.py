#!/usr/bin/env python3
"""Trains a stable-baselines3 DQN on swarmgate's Gymnasium env, exports it
as a swarmgate model file, and prints the command that flies it in the
MAVLink SITL.

    pip install ./python stable-baselines3
    python examples/sb3_dqn.py --steps 200000 --out exported.safetensors
    swarmgate sitl --model exported.safetensors --demo

SB3's DQN Q-network is a ReLU MLP over the observation with one output per
action, which is the model format's multi-output head, so the file holds
its layers as they are and the Rust agent computes the same Q values.
"""

import argparse

import gymnasium
from stable_baselines3 import DQN

import swarmgate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=200_000, help="environment steps of training")
    ap.add_argument("--sensor", default="localization", choices=["localization", "landmarks"])
    ap.add_argument("--formation", default="gen:all:1000:100", help="training formations (never the held-out seeds)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default="exported.safetensors")
    a = ap.parse_args()
    env = gymnasium.make("swarmgate/Formation-v0", formation=a.formation, sensor=a.sensor,
                         randomise_shift=100.0, randomise_turns=True)
    model = DQN("MlpPolicy", env, learning_rate=5e-4, buffer_size=200_000, learning_starts=2_000,
                batch_size=64, gamma=0.98, train_freq=4, target_update_interval=1_000,
                exploration_fraction=0.3, exploration_final_eps=0.05, seed=a.seed, verbose=0)
    model.learn(total_timesteps=a.steps, progress_bar=False)
    cmd = f"examples/sb3_dqn.py --steps {a.steps} --sensor {a.sensor} --formation {a.formation} --seed {a.seed}"
    pol = swarmgate.save_policy(a.out, model, env, training_command=cmd, seed=a.seed, episodes=a.steps // 400)
    print(f"wrote {a.out}: {pol.sensor}, layers {[w.shape for w, _ in pol.weights()]}")
    print(f"fly it: swarmgate sitl --model {a.out} --sensor {a.sensor} --demo")


if __name__ == "__main__":
    main()
