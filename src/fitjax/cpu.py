"""Explicit CPU set-up for fitjax: XLA CPU flags and the persistent compilation cache.

With XLA's default CPU settings batched MJX runs hundreds of times slower, and XLA's YNN
fusions computed a batched layer's gradient wrong (docs/decisions.md, "XLA CPU flags"); the
flags below fix both. XLA reads
``XLA_FLAGS`` once, when JAX starts its backend (the first computation or device query), so
:func:`configure_cpu` must run before that::

    import fitjax
    fitjax.configure_cpu()   # first, before any JAX work
    ...

``import fitjax`` changes nothing in the process. :func:`warn_if_unconfigured` (called when an
environment is built) warns once when the flags are missing on a CPU backend, so a user who
forgets is told instead of left slow in silence. Flags are appended to any user-supplied
``XLA_FLAGS`` and never override a flag the user set; ``FITJAX_NO_XLA_FLAGS=1`` leaves
``XLA_FLAGS`` alone and silences the warning.
"""

from __future__ import annotations

import os
import warnings

DEFAULT_XLA_FLAGS = (
    "--xla_cpu_use_fusion_emitters=false",
    "--xla_cpu_experimental_ynn_fusion_type=",
)


class CpuConfigWarning(UserWarning):
    """fitjax's XLA CPU flags are not in effect (JAX started without them)."""


_warned = False


def _opted_out() -> bool:
    return bool(os.environ.get("FITJAX_NO_XLA_FLAGS"))


def missing_xla_flags(flags: str | None = None) -> list[str]:
    """The flags of :data:`DEFAULT_XLA_FLAGS` whose name is absent from ``flags``
    (default: the current ``XLA_FLAGS``)."""
    present = {tok.split("=", 1)[0] for tok in (os.environ.get("XLA_FLAGS", "") if flags is None else flags).split()}
    return [f for f in DEFAULT_XLA_FLAGS if f.split("=", 1)[0] not in present]


def backend_started() -> bool:
    """Whether JAX has started its backends (after which ``XLA_FLAGS`` has no effect)."""
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - a JAX without the module: assume started
        return True
    check = getattr(xla_bridge, "backends_are_initialized", None)
    return bool(check()) if check is not None else bool(getattr(xla_bridge, "_backends", True))


def configure_cpu(cache: bool | str = True) -> str:
    """Append fitjax's XLA CPU flags to ``XLA_FLAGS`` (idempotent) and, with ``cache``, turn on
    JAX's persistent compilation cache (``True``: ``$FITJAX_CACHE_DIR`` or
    ``~/.cache/fitjax/jax``; a string: that folder). Call before any JAX computation; if JAX
    has already started without the flags, warns (:class:`CpuConfigWarning`) that they cannot
    take effect. Returns the resulting ``XLA_FLAGS``."""
    current = os.environ.get("XLA_FLAGS", "")
    if not _opted_out():
        missing = missing_xla_flags(current)
        if missing and backend_started():
            _warn(
                f"fitjax.configure_cpu() was called after JAX started its backend, so the XLA "
                f"CPU flags {' '.join(missing)} cannot take effect in this process; MJX "
                f"rollouts can run hundreds of times slower. Call it before any JAX work, "
                f"or set XLA_FLAGS before starting Python."
            )
        current = " ".join([current, *missing]).strip()
        os.environ["XLA_FLAGS"] = current
    if cache:
        enable_compilation_cache(cache if isinstance(cache, str) else None)
    return current


def warn_if_unconfigured() -> bool:
    """Warn once (:class:`CpuConfigWarning`) if the CPU backend runs without fitjax's XLA flags.
    Returns whether the flags are missing. Starts the backend if it has not started yet
    (too late to set the flags from then on anyway, so it also sets nothing)."""
    if _opted_out() or not missing_xla_flags():
        return False
    import jax

    if jax.default_backend() != "cpu":
        return False
    _warn(
        f"fitjax is running on CPU without its XLA flags ({' '.join(missing_xla_flags())}): "
        f"MJX rollouts can run hundreds of times slower (a Reacher rollout: ~640x). Call fitjax.configure_cpu() "
        f"before any JAX work (train.py, the benchmarks and the tests do), or set "
        f"FITJAX_NO_XLA_FLAGS=1 to silence this."
    )
    return True


def _warn(message: str) -> None:
    global _warned
    if not _warned:
        _warned = True
        warnings.warn(message, CpuConfigWarning, stacklevel=3)


def enable_compilation_cache(path: str | None = None) -> str:
    """Turn on JAX's persistent compilation cache (cuts warm MJX compiles several-fold)."""
    import jax

    path = (
        path or os.environ.get("FITJAX_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "fitjax", "jax")
    )
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
