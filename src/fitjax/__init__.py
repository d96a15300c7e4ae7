"""fitjax: Follow the Improving Teacher (FIT) with a PETS supervisor, in JAX and MuJoCo XLA."""

from fitjax._xla import configure_xla_flags as _configure_xla_flags

_configure_xla_flags()

from fitjax._xla import enable_compilation_cache  # noqa: E402

__version__ = "0.1.0"

__all__ = ["enable_compilation_cache", "__version__"]
