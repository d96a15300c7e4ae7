"""fitjax: Follow the Improving Teacher (FIT) with a PETS supervisor, in JAX and MuJoCo XLA.

Importing fitjax changes nothing in the process. On CPU, call :func:`configure_cpu` before any
JAX work (``train.py``, the benchmarks and the tests do): it sets the XLA CPU flags MJX needs and
turns on the persistent compilation cache.
"""

from fitjax.cpu import configure_cpu, enable_compilation_cache

__version__ = "0.1.0"

__all__ = ["__version__", "configure_cpu", "enable_compilation_cache"]
