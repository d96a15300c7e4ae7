import os

import pytest

import fitjax

# Before any test touches JAX: XLA CPU flags and the persistent compilation cache. The tests
# compile many small programs and run each briefly, so they compile at XLA's backend
# optimisation level 0 instead of the default 3 (docs/decisions.md, "Tests compile at level 0").
# Float results may differ from level 3 in rounding, so no test compares against numbers
# computed at another level; FITJAX_TEST_XLA_OPTIMIZATION=3 runs the suite at the default.
_LEVEL = os.environ.get("FITJAX_TEST_XLA_OPTIMIZATION", "0")
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_backend_optimization_level={_LEVEL}".strip()
fitjax.configure_cpu(os.environ.get("FITJAX_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".jax_cache")))


# CI runs the fast suite on two xdist workers, one file at a time each (`--dist loadfile
# --no-loadscope-reorder`): the heaviest files go first so that both workers finish together.
_HEAVIEST_FIRST = (
    "test_driver.py",
    "test_envs.py",
    "test_fit.py",
    "test_own_task.py",
    "test_dynamics.py",
    "test_planner.py",
    "test_cartpole_study.py",
    "test_cli.py",
    "test_regret.py",
    "test_sharding.py",
    "test_cpu.py",
)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(_HEAVIEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: files keep their order


@pytest.fixture(scope="session")
def envs_by_name():
    """Built environments shared across tests (building compiles the MJCF once)."""
    from fitjax import envs

    return {name: envs.make(name) for name in ("reacher", "pusher", "cartpole")}
