"""swarmgate's formation environment in Python, from the same Rust core the
`swarmgate` trainer, evaluator and MAVLink SITL run.

- ``swarmgate.parallel_env(formation=..., sensor=..., seed=..., **options)``:
  a PettingZoo ``ParallelEnv``, one agent per vehicle ("vehicle_0", ...).
- ``gymnasium.make("swarmgate/Formation-v0", ...)``: one vehicle's view of an
  episode; ``gymnasium.make_vec("swarmgate/Formation-v0", num_envs=K)`` steps
  all K vehicles in one native call.

Observations, rewards and episodes are the Rust environment's exactly: the
state layout of the chosen preset (``layout`` in each env's ``metadata``),
the paper's clipped reward 1 - d, 400-step episodes that end by time limit
(truncated, never terminated).

- ``swarmgate.load_policy(path)`` / ``save_policy(path, model, env)``: the
  project's model files, read and written by the Rust code; a
  stable-baselines3 DQN saved this way is flown by ``swarmgate sitl --model``.
"""

import gymnasium

from . import _core
from .envs import FormationEnv, FormationVectorEnv, SwarmParallelEnv, parallel_env
from .policy import Policy, load_policy, save_policy

ACTIONS = tuple(_core.ACTIONS)

__all__ = ["ACTIONS", "FormationEnv", "FormationVectorEnv", "Policy", "SwarmParallelEnv", "load_policy",
           "parallel_env", "save_policy"]

if "swarmgate/Formation-v0" not in gymnasium.registry:
    gymnasium.register(
        id="swarmgate/Formation-v0",
        entry_point="swarmgate.envs:FormationEnv",
        vector_entry_point="swarmgate.envs:FormationVectorEnv",
    )
