"""Model files of the project's format (``swarmgate-dqn/1`` safetensors), read
and written by the Rust loader and writer themselves: what ``swarmgate sitl
--model``, ``eval --policy`` and ``agent`` load.

A Q-network from Python is a ReLU MLP over the observation with one output
per action (stable-baselines3's ``DQN`` default), which is the format's
multi-output head: ``save_policy(path, sb3_model, env)`` writes it with the
env's state layout, and the SITL flies it.
"""

import numpy as np

from . import _core


class Policy:
    """A loaded model: its metadata, its layers, and the Rust agent's Q values
    and greedy actions (a symmetric model reads states in its canonical frame
    and turns its action back, as the Rust agent does)."""

    def __init__(self, core):
        self._core = core

    @property
    def sensor(self):
        return self._core.sensor

    @property
    def preset(self):
        return self._core.preset

    @property
    def layout(self):
        return list(self._core.layout)

    @property
    def head(self):
        return self._core.head

    @property
    def members(self):
        """How many networks the model sums (an ensemble; 1 for one network)."""
        return self._core.members

    @property
    def metadata(self):
        return {"sensor": self.sensor, "preset": self.preset, "head": self.head, "layout": self.layout,
                "obs_spec": self._core.obs_spec_json, "training_command": self._core.training_command,
                "seed": self._core.seed, "episodes": self._core.episodes, "members": self.members}

    def weights(self, member=0):
        """One member's [(weight [out, in], bias [out]), ...], PyTorch's layout
        (member 0: the first, or only, network)."""
        return self._core.weights(int(member))

    def _states(self, obs):
        a = np.asarray(obs)
        if a.dtype.kind not in "fiu":
            raise ValueError(f"observations of dtype {a.dtype}: want real numbers")
        one = a.ndim == 1
        a = np.ascontiguousarray(a.reshape(1, -1) if one else a, dtype=np.float32)
        return a, one

    def q_values(self, obs):
        """Q values of the five actions (paper order) for one state or a batch
        (an ensemble's members summed, as its agents rank them)."""
        a, one = self._states(obs)
        q = self._core.q_values(a)
        return q[0] if one else q

    def act(self, obs):
        """The greedy action for one state (an int) or a batch (int64 array)."""
        a, one = self._states(obs)
        acts = self._core.act(a)
        return int(acts[0]) if one else acts

    def check(self, env):
        """Raises ValueError unless the env's states are the ones this model reads."""
        given = list(_env_spec(env)["layout"])
        if given != self.layout:
            raise ValueError(f"the model reads states laid out as {self.layout} ({self.sensor}), "
                             f"the env gives {given}")


def _env_spec(env):
    e = getattr(env, "unwrapped", env)
    core = getattr(e, "_core", None)
    if core is None or not hasattr(core, "spec"):
        raise ValueError(f"{type(env).__name__} is not a swarmgate environment")
    return core.spec


def _layers(model):
    """(weight, bias) pairs from a stable-baselines3 DQN (or its policy or
    Q-network), or a list of pairs as they are."""
    if isinstance(model, (list, tuple)):
        return model
    net = model
    if hasattr(net, "policy"):  # DQN -> DQNPolicy
        net = net.policy
    for _ in range(2):  # DQNPolicy -> QNetwork -> its Sequential
        if hasattr(net, "q_net"):
            net = net.q_net
    if not hasattr(net, "named_children"):
        raise ValueError(f"{type(model).__name__}: pass a stable-baselines3 DQN or a list of (weight, bias) pairs")
    kinds = [type(m).__name__ for m in net]
    other = sorted(set(kinds) - {"Linear", "ReLU"})
    if other:
        raise ValueError(f"the Q-network has {', '.join(other)} layers: the model format holds "
                         "Linear layers with ReLU between them")
    return [(m.weight.detach().cpu().numpy(), m.bias.detach().cpu().numpy()) for m in net
            if type(m).__name__ == "Linear"]


def save_policy(path, model, env, *, training_command="", seed=0, episodes=0):
    """Writes ``model`` (a stable-baselines3 DQN, or [(weight [out, in], bias
    [out]), ...] for a ReLU MLP with 5 outputs) as a model file for the
    states of ``env``; returns the policy as the Rust loader reads it back."""
    spec = _env_spec(env)
    layers = [(np.ascontiguousarray(w, dtype=np.float32), np.ascontiguousarray(b, dtype=np.float32).reshape(-1))
              for w, b in _layers(model)]
    for i, (w, _) in enumerate(layers):
        if w.ndim != 2:
            raise ValueError(f"layer {i}: weight of shape {w.shape}, want [out, in]")
    return Policy(_core.save_policy(str(path), layers, spec["obs_spec_json"], spec["preset"],
                                    training_command, int(seed), int(episodes)))


def load_policy(path, sensor=None):
    """Reads a model file (FileNotFoundError if missing, ValueError if not a
    model of this format, or of another ``sensor`` when one is given)."""
    return Policy(_core.load_policy(str(path), sensor))
