"""A frozen supervisor: a trained supervisor that labels but no longer learns.

The two-stage alternative to FIT trains PETS first and then distils its final controller into
the learner by DAgger with the supervisor fixed. :class:`FrozenSupervisor` wraps any
:class:`fitjax.protocols.Supervisor` and one of its states: ``init`` returns that state,
``observe`` and ``update`` leave it unchanged, and labels, actions and episodes are the wrapped
supervisor's. :func:`fitjax.runs.frozen_from_run` takes the final supervisor of a finished run
folder (a PETS run, or a FIT run's supervisor); ``RunConfig.supervisor_from``
(``--supervisor-from RUN``) names that folder, so the distillation run's ``config.json``
rebuilds it on resume.
"""

from __future__ import annotations

from typing import Any

import jax

from fitjax.protocols import check_supervisor


class FrozenSupervisor:
    """``inner`` fixed at ``state`` (:mod:`module docstring <fitjax.supervisor.frozen>`)."""

    def __init__(self, inner, state: Any, source: str = ""):
        self.inner = check_supervisor(inner)
        self.state = inner.labeller(state)  # what labelling needs; the model data stay behind
        self.source = source

    def init(self, key: jax.Array, capacity: int) -> Any:
        del key, capacity
        return self.state

    def label(self, state, obs, actions, keys):
        return self.inner.label(state, obs, actions, keys)

    def labeller(self, state):
        return state

    def observe(self, state, trajectories):
        del trajectories
        return state

    def update(self, state, key):
        del key
        return state, {}

    def act(self, state, obs, key):
        return self.inner.act(state, obs, key)

    def episode(self, state, reset_key, key):
        return self.inner.episode(state, reset_key, key)

    def __repr__(self) -> str:
        return f"FrozenSupervisor({type(self.inner).__name__} from {self.source!r})"
