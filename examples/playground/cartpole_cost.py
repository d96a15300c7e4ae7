"""A planning cost for MuJoCo Playground's CartpoleSwingup, from observations alone.

Playground computes the control suite's reward from the simulator state; PETS plans on
predicted observations, so it needs the reward as a function of them. CartpoleSwingup's
observation ``[cart position, cos, sin of the pole angle, cart velocity, pole angular velocity]``
holds everything its smooth reward reads, so the cost below is minus that reward at the
transition's end state (dm_control's ``upright * centered * small_control * small_velocity``),
times the action repeat the adapter sums over (8)::

    python train.py --env playground:CartpoleSwingup \\
        --env-option cost=examples.playground.cartpole_cost:swingup_cost
"""

from __future__ import annotations

import jax.numpy as jnp

ACTION_REPEAT = 8  # fitjax.envs.playground's default for the cartpole domain


def _gaussian_tolerance(x, margin: float, value_at_margin: float = 0.1):
    """dm_control's ``tolerance(x, bounds=(0, 0), margin, sigmoid="gaussian")``."""
    scale = jnp.sqrt(-2.0 * jnp.log(value_at_margin))
    return jnp.exp(-0.5 * (x / margin * scale) ** 2)


def swingup_reward(obs, action):
    """CartpoleSwingup's smooth reward of one control step ending at ``obs``."""
    upright = (obs[1] + 1.0) / 2.0
    centered = (1.0 + _gaussian_tolerance(obs[0], margin=2.0)) / 2.0
    small_control = (4.0 + jnp.clip(1.0 - action[0] ** 2, 0.0, 1.0)) / 5.0  # quadratic, value 0 at margin 1
    small_velocity = (1.0 + _gaussian_tolerance(obs[4], margin=5.0)) / 2.0
    return upright * centered * small_control * small_velocity


def swingup_cost(obs, action, next_obs):
    """Minus the reward of a decision (``ACTION_REPEAT`` control steps), scored at its end."""
    del obs
    return -ACTION_REPEAT * swingup_reward(next_obs, action)
