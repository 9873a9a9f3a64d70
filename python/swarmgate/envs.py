"""The Gymnasium and PettingZoo faces of the Rust environment.

Seeds: an env reset with seed s flies episode 0 of base seed s; each later
reset without a seed flies the next episode of that base (the Rust core's
``episode_seed(base, e)``), and the vector env reset with seed s gives its
env j base seed s + j. So K single envs reset with s, s + 1, ... and then
reset without a seed reproduce the vector env bit for bit.
"""

import numpy as np
import gymnasium
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from pettingzoo import ParallelEnv

from . import _core
from .render import draw

COMMON = {"preset": "tuned", "vehicles": None, "randomise_shift": 0.0, "randomise_turns": False}


def _options(given, extra):
    """Fills the defaults and refuses names that are not options."""
    known = dict(COMMON, **extra)
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise ValueError(f"unknown option(s) {', '.join(unknown)}; the options are {', '.join(sorted(known))}")
    return dict(known, **given)


def _render_mode(mode):
    if mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode={mode!r}: only 'rgb_array' (or None) is supported")
    return mode


def _fresh_seed():
    return int(np.random.SeedSequence().entropy % (2**63))


def _seed(seed):
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r}: a non-negative integer")
    return int(seed)


def _discrete(actions, n):
    a = np.asarray(actions)
    if a.shape != (n,):
        raise ValueError(f"actions of shape {a.shape}: want ({n},), one action index per env")
    if a.dtype.kind not in "iu":
        raise ValueError(f"actions of dtype {a.dtype}: want integers (action indices 0..4)")
    if n and (a.min() < 0 or a.max() > 4):
        raise ValueError(f"action {a.min() if a.min() < 0 else a.max()} is not in 0..4")
    return np.ascontiguousarray(a, dtype=np.int64)


def _continuous(actions, n, a_max):
    """Actions in units of a_max (the normalised box SB3 and others expect),
    turned into m/s^2; the core clamps them to the disc of radius a_max."""
    a = np.asarray(actions)
    if a.shape != (n, 2):
        raise ValueError(f"actions of shape {a.shape}: want ({n}, 2), a (north, east) acceleration per env")
    if a.dtype.kind not in "fiu":
        raise ValueError(f"actions of dtype {a.dtype}: want real numbers (m/s^2)")
    a = np.ascontiguousarray(a, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(a)):
        raise ValueError("actions must be finite accelerations")
    return a * a_max


def _observation_space(core):
    """[-1, 1] when the preset squashes every element (tuned), else
    unbounded (the paper's raw scaled readings)."""
    spec = core.spec
    b = 1.0 if spec["bounded"] else np.inf
    return spaces.Box(-b, b, shape=(spec["dim"],), dtype=np.float32)


def _batch(formation, sensor, o, num_envs, autoreset):
    return _core.Batch(formation, sensor, o["preset"], num_envs, vehicle=o["vehicle"], vehicles=o["vehicles"],
                       continuous=bool(o["continuous"]), randomise_shift=float(o["randomise_shift"]),
                       randomise_turns=bool(o["randomise_turns"]), autoreset=autoreset)


def _picture_of_env_0(core, mode):
    if mode != "rgb_array":
        return None
    pos, slots = core.scene(0)
    return draw(pos, slots, highlight=core.info(0)["vehicle"])


def _metadata(core):
    return {
        "render_modes": ["rgb_array"],
        "render_fps": 10,
        "layout": list(core.spec["layout"]),
    }


class FormationEnv(gymnasium.Env):
    """One vehicle of a formation episode: its observation, its reward, the
    paper's five discrete actions (or, with ``continuous=True``, a (north,
    east) acceleration in units of a_max, in [-1, 1]^2, clamped to the unit
    disc as the Rust env clamps a command to the disc of radius a_max). ``vehicle`` pins which slot it flies; else the episode seed
    draws one."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, formation="train", sensor="localization", render_mode=None, **options):
        o = _options(options, {"vehicle": None, "continuous": False})
        self.render_mode = _render_mode(render_mode)
        self._continuous = bool(o["continuous"])
        self._core = _batch(formation, sensor, o, 1, autoreset=False)
        self.metadata = _metadata(self._core)
        self.observation_space = _observation_space(self._core)
        self.action_space = (spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32) if self._continuous
                             else spaces.Discrete(5))
        self._seeded = False

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self._core.reset(0, _seed(seed))
        elif not self._seeded:
            self._core.reset(0, int(self.np_random.integers(2**63)))
        else:
            self._core.reset(0)
        self._seeded = True
        return self._core.observations()[0], self._core.info(0)

    def step(self, action):
        if not self._seeded:
            raise RuntimeError("call reset() before step()")
        if self._continuous:
            a = _continuous(np.asarray(action).reshape(1, -1) if np.ndim(action) == 1 else action, 1, self._core.a_max)
        else:
            if np.ndim(action) != 0:
                raise ValueError(f"action of shape {np.shape(action)}: want one action index")
            a = _discrete(np.asarray(action).reshape(1), 1)
        obs, reward, truncated = self._core.step(a)
        return obs[0], float(reward[0]), False, bool(truncated[0]), self._core.info(0)

    def render(self):
        return _picture_of_env_0(self._core, self.render_mode)


class FormationVectorEnv(VectorEnv):
    """K vehicles of K independent episodes, stepped in one native call on
    numpy arrays. Autoreset is Gymnasium's next-step mode: the step after an
    episode's last returns the next episode's first observation, reward 0."""

    def __init__(self, num_envs=1, formation="train", sensor="localization", render_mode=None, **options):
        o = _options(options, {"vehicle": None, "continuous": False})
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r}: a positive integer")
        self.num_envs = int(num_envs)
        self.render_mode = _render_mode(render_mode)
        self._continuous = bool(o["continuous"])
        self._core = _batch(formation, sensor, o, self.num_envs, autoreset=True)
        self.metadata = dict(_metadata(self._core), autoreset_mode=AutoresetMode.NEXT_STEP)
        self.single_observation_space = _observation_space(self._core)
        self.single_action_space = (spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32) if self._continuous
                                    else spaces.Discrete(5))
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._seeded = False
        self._terminated = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        if seed is None:
            if self._seeded:
                for j in range(self.num_envs):
                    self._core.reset(j)
                return self._core.observations(), {}
            seed = _fresh_seed()
        if isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != self.num_envs:
                raise ValueError(f"{len(seed)} seeds for {self.num_envs} envs")
            seeds = [_seed(s) for s in seed]
        else:
            s = _seed(seed)
            seeds = [s + j for j in range(self.num_envs)]
        self._np_random, _ = gymnasium.utils.seeding.np_random(seeds[0])
        for j, s in enumerate(seeds):
            self._core.reset(j, s)
        self._seeded = True
        return self._core.observations(), {}

    def step(self, actions):
        if not self._seeded:
            raise RuntimeError("call reset() before step()")
        a = _continuous(actions, self.num_envs, self._core.a_max) if self._continuous else _discrete(actions, self.num_envs)
        obs, rewards, truncated = self._core.step(a)
        return obs, rewards, self._terminated.copy(), truncated, {}

    def render(self):
        return _picture_of_env_0(self._core, self.render_mode)


class SwarmParallelEnv(ParallelEnv):
    """Every vehicle of a formation episode, one agent each ("vehicle_0",
    ...), stepping together on one clock, as the Rust trainer sees them."""

    metadata = {"name": "swarmgate_formation_v0", "render_modes": ["rgb_array"], "render_fps": 10,
                "is_parallelizable": True}

    def __init__(self, formation="train", sensor="localization", seed=None, render_mode=None, **options):
        o = _options(options, {})
        self.render_mode = _render_mode(render_mode)
        self._core = _core.Swarm(formation, sensor, o["preset"], vehicles=o["vehicles"],
                                 randomise_shift=float(o["randomise_shift"]),
                                 randomise_turns=bool(o["randomise_turns"]))
        self.metadata = dict(type(self).metadata, layout=list(self._core.spec["layout"]))
        self.possible_agents = [f"vehicle_{i}" for i in range(self._core.max_vehicles)]
        self._obs_spaces = {a: _observation_space(self._core) for a in self.possible_agents}
        self._act_spaces = {a: spaces.Discrete(5) for a in self.possible_agents}
        self.agents = []
        self._first = None if seed is None else _seed(seed)
        self._base, self._episode = None, 0

    def observation_space(self, agent):
        return self._obs_spaces[agent]

    def action_space(self, agent):
        return self._act_spaces[agent]

    def _infos(self):
        return {a: {"formation": self._core.formation, "step": self._core.step_index} for a in self.agents}

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._base, self._episode = _seed(seed), 0
        elif self._base is None:
            self._base = self._first if self._first is not None else _fresh_seed()
            self._episode = 0
        else:
            self._episode += 1
        obs = self._core.reset(_core.episode_seed(self._base, self._episode))
        self.agents = self.possible_agents[:self._core.vehicles]
        return {a: obs[i] for i, a in enumerate(self.agents)}, self._infos()

    def step(self, actions):
        if not self.agents:
            raise RuntimeError("the episode is over (or not started): call reset()")
        unknown = sorted(set(actions) - set(self.agents))
        if unknown:
            raise ValueError(f"actions for {', '.join(map(str, unknown))}, which are not in this episode")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for {', '.join(missing)}: every live vehicle acts each step")
        arr = _discrete(np.array([actions[a] for a in self.agents]), len(self.agents))
        obs, rew, done = self._core.step(arr)
        agents = self.agents
        observations = {a: obs[i] for i, a in enumerate(agents)}
        rewards = {a: float(rew[i]) for i, a in enumerate(agents)}
        terminations = {a: False for a in agents}
        truncations = {a: bool(done) for a in agents}
        infos = self._infos()
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        pos, slots = self._core.scene()
        return draw(pos, slots)

    def close(self):
        pass


def parallel_env(formation="train", sensor="localization", seed=None, render_mode=None, **options):
    """The PettingZoo parallel env over every vehicle of the formation(s):
    ``formation`` is a library formation's name, a set (train, test, swarm),
    a folder or file of formation files, or ``gen:FAMILY:SEED:COUNT``."""
    return SwarmParallelEnv(formation=formation, sensor=sensor, seed=seed, render_mode=render_mode, **options)
