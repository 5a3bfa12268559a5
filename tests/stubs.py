"""A stub env of another shape than the Reacher's (no MJX) and a small config, for the tests of the loop."""

import jax
from flax import struct

from sfjax import tasks
from sfjax.config import Config
from sfjax.envs.base import Env

NUM_ACTIONS, OBS_DIM, T = 5, 6, 10
LIB = tasks.stack([tasks.goal_task(0.1, 0.05), tasks.speed_task(1, -1)])
CFG = Config(d=4, hidden=8, aux_hidden=8, steps=50, eval_every=50, target_period=10, learning_starts=20,
             buffer_size=50, batch_size=8, eval_episodes=2)


@struct.dataclass
class StubState:
    obs: jax.Array


def stub_step(state, action):
    """Action a moves coordinate a by 0.01: the "fingertip" is obs[:2], the "joint velocities" obs[4:]."""
    return StubState(state.obs + 0.01 * jax.nn.one_hot(action, OBS_DIM))


STUB = Env(reset=lambda key: StubState(jax.random.uniform(key, (OBS_DIM,), minval=-0.1, maxval=0.1)),
           step=stub_step, num_actions=NUM_ACTIONS, obs_dim=OBS_DIM, episode_length=T,
           fingertip=lambda obs: obs[..., :2], joint_velocity=lambda obs: obs[..., 4:6],
           goal_rings=(("library", 0.15, 5, 90.0), ("goal", 0.10, 8, 22.5)))  # the Reacher's, in its first 2 coordinates
