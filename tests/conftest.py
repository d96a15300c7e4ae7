import os

import pytest

import fitjax

# Tests compile far more than they run: LLVM's cheapest optimisation level compiles the MJX
# programs ~20% faster (Reacher's rollout and MJX-vs-C tests: 97 s against 121 s on one core),
# with every result inside its test's tolerance. A flag already in XLA_FLAGS wins.
if "--xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

# Before any test touches JAX: XLA CPU flags and the persistent compilation cache.
fitjax.configure_cpu(os.environ.get("FITJAX_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".jax_cache")))


@pytest.fixture(scope="session")
def envs_by_name():
    """Built environments shared across tests (building compiles the MJCF once)."""
    from fitjax import envs

    return {name: envs.make(name) for name in envs.names()}
