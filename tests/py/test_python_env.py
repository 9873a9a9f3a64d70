"""The Python package (python/, built from the Rust core by maturin): the
PettingZoo and Gymnasium API checks of their own projects, the native
vector env against K single envs, the two views of one episode against
each other, the paper's equations recomputed in numpy, and bad input."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import swarmgate
from swarmgate.envs import FormationVectorEnv

ID = "swarmgate/Formation-v0"


@pytest.mark.parametrize("formation,sensor", [("train", "localization"), ("gen:all:5:4", "landmarks"),
                                              ("figure-eight-5", "localization")])
def test_parallel_api(formation, sensor):
    parallel_api_test(swarmgate.parallel_env(formation=formation, sensor=sensor, seed=3), num_cycles=450)


@pytest.mark.parametrize("options", [{}, {"continuous": True}, {"preset": "paper", "sensor": "landmarks"},
                                     {"randomise_shift": 80.0, "randomise_turns": True}])
def test_gymnasium_env_checker(options):
    env = gymnasium.make(ID, **options)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if options.get("preset") == "paper":
            # The paper's raw readings are unbounded: the checker warns of that only.
            warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(env.unwrapped, skip_render_check=False)


def test_make_vec_returns_the_native_vector_env():
    v = gymnasium.make_vec(ID, num_envs=8)
    assert isinstance(v.unwrapped, FormationVectorEnv)
    obs, _ = v.reset(seed=1)
    assert obs.shape == (8,) + v.single_observation_space.shape and obs.dtype == np.float32
    assert v.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP


@pytest.mark.parametrize("continuous", [False, True])
def test_vector_env_is_k_single_envs_bit_for_bit(continuous):
    k, seed, steps = 5, 11, 850  # two episode ends and their autoresets
    opts = dict(formation="test", randomise_shift=40.0, randomise_turns=True, continuous=continuous)
    vec = FormationVectorEnv(num_envs=k, **opts)
    singles = [gymnasium.make(ID, **opts).unwrapped for _ in range(k)]
    vo, _ = vec.reset(seed=seed)
    so = [s.reset(seed=seed + j)[0] for j, s in enumerate(singles)]
    assert np.array_equal(vo, np.stack(so))
    rng = np.random.default_rng(0)
    ended = [False] * k
    for _ in range(steps):
        a = rng.uniform(-3, 3, size=(k, 2)) if continuous else rng.integers(0, 5, size=k)
        vo, vr, vterm, vtrunc, _ = vec.step(a)
        for j, s in enumerate(singles):
            if ended[j]:
                o, r, term, trunc = s.reset()[0], 0.0, False, False
            else:
                o, r, term, trunc, _ = s.step(a[j])
            ended[j] = trunc
            assert np.array_equal(vo[j], o) and vr[j] == r and vterm[j] == term and vtrunc[j] == trunc
    assert all(s._core.info(0)["episode_seed"] != seed + j for j, s in enumerate(singles))


def test_one_vehicle_view_is_that_vehicle_of_the_swarm_episode():
    swarm = swarmgate.parallel_env(formation="test", sensor="landmarks", randomise_shift=30.0)
    obs, _ = swarm.reset(seed=21)
    n = len(swarm.agents)
    solo = [gymnasium.make(ID, formation="test", sensor="landmarks", randomise_shift=30.0, vehicle=i).unwrapped
            for i in range(n)]
    so = [s.reset(seed=21)[0] for s in solo]
    rng = np.random.default_rng(1)
    for _ in range(400):
        for i, a in enumerate(swarm.agents):
            assert np.array_equal(obs[a], so[i])
        acts = {a: int(rng.integers(0, 5)) for a in swarm.agents}
        obs, rew, _, trunc, _ = swarm.step(acts)
        for i, s in enumerate(solo):
            so[i], r, _, t, _ = s.step(acts[f"vehicle_{i}"])
            assert r == rew[f"vehicle_{i}"] and t == trunc[f"vehicle_{i}"]
    assert swarm.agents == [] and all(trunc.values())


def test_the_paper_equations_recomputed_in_numpy():
    """The paper's absolute localization state is (x, y)/10, (vx, vy)/5,
    slot (x, y)/10: read the state back, integrate the double integrator
    for the action, and check the next state and the clipped reward."""
    env = gymnasium.make(ID, formation="train", preset="paper", sensor="localization").unwrapped
    assert env.metadata["layout"][:6] == ["own.x", "own.y", "own.vx", "own.vy", "slot.x@+0", "slot.y@+0"]
    acc = {0: (2, 0), 1: (-2, 0), 2: (0, 2), 3: (0, -2), 4: (0, 0)}
    o, _ = env.reset(seed=5)
    rng = np.random.default_rng(2)
    dt = 0.1
    for _ in range(400):
        p, v = o[:2].astype(float) * 10, o[2:4].astype(float) * 5
        a = int(rng.integers(0, 5))
        u = np.array(acc[a], float)
        o, r, term, trunc, _ = env.step(a)
        p2, v2 = p + v * dt + u * dt * dt / 2, v + u * dt
        assert np.allclose(o[:2] * 10, p2, atol=1e-4 * (1 + np.abs(p2)).max())
        assert np.allclose(o[2:4] * 5, v2, atol=1e-5 * (1 + np.abs(v2)).max())
        d = np.linalg.norm(o[:2].astype(float) * 10 - o[4:6].astype(float) * 10)
        assert abs(r - np.clip(1 - d, -1, 1)) < 1e-3 and not term
    assert trunc


def test_render_draws_slots_and_vehicles():
    env = swarmgate.parallel_env(formation="figure-eight-5", render_mode="rgb_array")
    env.reset(seed=2)
    img = env.render()
    assert img.shape == (400, 400, 3) and img.dtype == np.uint8
    # Five coloured vehicles and five rings on white.
    assert (img != 255).any(axis=2).sum() > 5 * 50
    single = gymnasium.make(ID, formation="figure-eight-5", render_mode="rgb_array")
    single.reset(seed=2)
    assert single.render().shape == (400, 400, 3)


def test_bad_input_raises_clear_python_errors():
    with pytest.raises(KeyError, match="no formation or set named `no-such-shape`"):
        swarmgate.parallel_env(formation="no-such-shape")
    with pytest.raises(FileNotFoundError):
        swarmgate.parallel_env(formation="/nowhere/shape.toml")
    with pytest.raises(ValueError, match="unknown option"):
        gymnasium.make(ID, speed=3)
    with pytest.raises(ValueError, match="sensor"):
        swarmgate.parallel_env(sensor="lidar")
    with pytest.raises(ValueError, match="vehicles=300"):
        swarmgate.parallel_env(formation="figure-eight-5", vehicles=300)
    with pytest.raises(ValueError, match="vehicle 9 does not exist"):
        gymnasium.make(ID, formation="test", vehicle=9)
    vec = FormationVectorEnv(num_envs=3)
    vec.reset(seed=0)
    before = vec._core.observations()
    for bad, msg in [(np.zeros(2, np.int64), "shape"), (np.zeros(3, np.float32), "dtype"),
                     (np.array([0, 5, 1]), "not in 0..4"), (np.array([-1, 0, 0]), "not in 0..4"),
                     ([[0, 0]], "shape"), ("abc", "shape")]:
        with pytest.raises(ValueError, match=msg):
            vec.step(bad)
    assert np.array_equal(vec._core.observations(), before)
    cont = FormationVectorEnv(num_envs=2, continuous=True)
    cont.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        cont.step(np.array([[0.0, np.nan], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="shape"):
        cont.step(np.zeros(2))
    single = gymnasium.make(ID).unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        single.step(0)
    single.reset(seed=1)
    for _ in range(400):
        single.step(4)
    with pytest.raises(ValueError, match="over"):
        single.step(4)
    par = swarmgate.parallel_env(formation="figure-eight-5")
    par.reset(seed=0)
    with pytest.raises(ValueError, match="no action for vehicle_4"):
        par.step({f"vehicle_{i}": 0 for i in range(4)})
    with pytest.raises(ValueError, match="not in this episode"):
        par.step({f"vehicle_{i}": 0 for i in range(6)})
