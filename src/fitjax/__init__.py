"""fitjax: Follow the Improving Teacher (FIT) with a PETS supervisor, in JAX and MuJoCo XLA.

Importing fitjax leaves JAX and XLA alone. On CPU, call :func:`configure_cpu` before any JAX
work (``train.py``, the benchmarks and the tests do): it sets the XLA CPU flags MJX needs and
turns on the persistent compilation cache. Bring your own task, learner or supervisor through
the protocols in :mod:`fitjax.protocols`; train with :func:`fitjax.runs.train`.
"""

from fitjax.cpu import configure_cpu, enable_compilation_cache

__version__ = "0.1.0"

__all__ = ["__version__", "configure_cpu", "enable_compilation_cache"]
