"""A learner of your own: ridge regression on quadratic features of the observation.

Any object with ``init``, ``fit``, ``act`` and ``apply`` is a fitjax learner
(:class:`fitjax.protocols.Learner`); this one reuses fitjax's weighted ridge solve on the valid
rows of the DAgger aggregate.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from fitjax.learners import LearnerState, weighted_ridge


def features(obs):
    """``[s, s_i s_j for i <= j]``: the observation and its pairwise products."""
    i, j = np.triu_indices(obs.shape[-1])
    return jnp.concatenate([obs, obs[..., i] * obs[..., j]], axis=-1)


class QuadraticLearner:
    def __init__(self, observation_size: int, action_low, action_high, alpha: float = 1.0):
        self.low, self.high = jnp.asarray(action_low), jnp.asarray(action_high)
        self.alpha = alpha
        self.num_features = features(jnp.zeros(observation_size)).shape[-1]

    def init(self, key):
        del key
        params = {"W": jnp.zeros((self.low.shape[0], self.num_features)), "b": jnp.zeros(self.low.shape)}
        return LearnerState(params=params, opt_state=None, num_fits=jnp.zeros((), jnp.int32))

    def fit(self, state, data, key):
        del key
        mask = data.mask()
        w, b = weighted_ridge(features(data.data["obs"]), data.data["label"], mask, self.alpha)
        params = {"W": w, "b": b}
        loss = jnp.sum(mask * jnp.sum((self.apply(params, data.data["obs"]) - data.data["label"]) ** 2, -1))
        return state.replace(params=params, num_fits=state.num_fits + 1), {"train_loss": loss / jnp.sum(mask)}

    def apply(self, params, obs):
        return features(obs) @ params["W"].T + params["b"]

    def act(self, params, obs, key):
        del key
        return jnp.clip(self.apply(params, obs), self.low, self.high)
