import os

import pytest

import fitjax

# Before any test touches JAX: XLA CPU flags and the persistent compilation cache.
fitjax.configure_cpu(os.environ.get("FITJAX_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".jax_cache")))


@pytest.fixture(scope="session")
def envs_by_name():
    """Built environments shared across tests (building compiles the MJCF once)."""
    from fitjax import envs

    return {name: envs.make(name) for name in ("reacher", "pusher", "cartpole")}
