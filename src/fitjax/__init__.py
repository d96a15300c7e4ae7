"""fitjax: Follow the Improving Teacher (FIT) with a PETS supervisor, in JAX and MuJoCo XLA.

Importing fitjax leaves JAX and XLA alone (it only makes fitjax 0.1's module paths importable,
see :mod:`fitjax._moved`). On CPU, call :func:`configure_cpu` before any
JAX work (``train.py``, the benchmarks and the tests do): it sets the XLA CPU flags MJX needs and
turns on the persistent compilation cache.
"""

from fitjax import _moved
from fitjax.cpu import configure_cpu, enable_compilation_cache

_moved.install()  # fitjax 0.1's module paths (fitjax.fit, ...) for one more release

__version__ = "0.1.0"

__all__ = ["__version__", "configure_cpu", "enable_compilation_cache"]
