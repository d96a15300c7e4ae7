"""XLA CPU settings fitjax needs, applied before the JAX backend starts.

With default XLA CPU settings, batched MJX ran 100-1000x slower on the machines this project
targets; disabling the fusion emitters fixes it with identical results. Flags are appended to
any user-supplied ``XLA_FLAGS`` and never override a flag the user already set. Set
``FITJAX_NO_XLA_FLAGS=1`` to leave ``XLA_FLAGS`` untouched.
"""

from __future__ import annotations

import os

DEFAULT_XLA_FLAGS = (
    "--xla_cpu_use_fusion_emitters=false",
    "--xla_cpu_experimental_ynn_fusion_type=",
)


def configure_xla_flags() -> str:
    """Append fitjax's XLA CPU flags to ``XLA_FLAGS`` (idempotent). Returns the result."""
    current = os.environ.get("XLA_FLAGS", "")
    if os.environ.get("FITJAX_NO_XLA_FLAGS"):
        return current
    present = {tok.split("=", 1)[0] for tok in current.split()}
    extra = [f for f in DEFAULT_XLA_FLAGS if f.split("=", 1)[0] not in present]
    flags = " ".join([current, *extra]).strip()
    os.environ["XLA_FLAGS"] = flags
    return flags


def enable_compilation_cache(path: str | None = None) -> str:
    """Turn on JAX's persistent compilation cache (cuts warm MJX compiles several-fold)."""
    import jax

    path = path or os.environ.get("FITJAX_CACHE_DIR") or os.path.join(
        os.path.expanduser("~"), ".cache", "fitjax", "jax"
    )
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
