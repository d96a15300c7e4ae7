"""The module paths of fitjax 0.1's flat layout, kept for one release: ``import fitjax.fit``
(and ``python -m fitjax.fit_regret``) load the module's new home with a ``DeprecationWarning``
naming it. Only names under ``fitjax.`` are affected."""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

MOVED = {
    "fitjax.buffer": "fitjax.core.buffer",
    "fitjax.rollout": "fitjax.core.rollout",
    "fitjax.stats": "fitjax.core.stats",
    "fitjax.threefry": "fitjax.core.threefry",
    "fitjax.dynamics": "fitjax.supervisor.ensemble",
    "fitjax.cem": "fitjax.supervisor.cem",
    "fitjax.planner": "fitjax.supervisor.planner",
    "fitjax.presets": "fitjax.supervisor.presets",
    "fitjax.ilqr": "fitjax.supervisor.ilqr",
    "fitjax.config": "fitjax.algorithms.config",
    "fitjax.fit": "fitjax.algorithms.fit",
    "fitjax.pets": "fitjax.algorithms.pets",
    "fitjax.evaluation": "fitjax.algorithms.evaluation",
    "fitjax.sharding": "fitjax.algorithms.sharding",
    "fitjax.regret": "fitjax.analysis.regret",
    "fitjax.fit_regret": "fitjax.analysis.run_regret",
    "fitjax.evaluate": "fitjax.analysis.evaluate_run",
    "fitjax.cartpole_study": "fitjax.analysis.cartpole_study",
    "fitjax.checkpoint": "fitjax.runs.checkpoint",
    "fitjax.loggers": "fitjax.runs.loggers",
    "fitjax.plotting": "fitjax.runs.plotting",
    "fitjax.extend": "fitjax.runs.restore",
}


class _MovedLoader(importlib.abc.Loader):
    def __init__(self, old: str, new: str):
        self.old, self.new = old, new

    def create_module(self, spec):
        warnings.warn(
            f"{self.old} moved to {self.new}; the old path goes in the next release", DeprecationWarning, stacklevel=2
        )
        return importlib.import_module(self.new)

    def exec_module(self, module):
        pass  # the new module is already executed

    def get_code(self, fullname):  # python -m fitjax.<old name>
        return importlib.util.find_spec(self.new).loader.get_code(self.new)


class _MovedFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        new = MOVED.get(fullname)
        if new is None:
            return None
        return importlib.util.spec_from_loader(fullname, _MovedLoader(fullname, new))


def install() -> None:
    """Make the old paths importable (idempotent)."""
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(_MovedFinder())
