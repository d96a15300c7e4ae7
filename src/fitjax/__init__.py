"""fitjax: Follow the Improving Teacher (FIT) with a PETS supervisor, in JAX and MuJoCo XLA."""

from fitjax.cpu import configure_xla_flags as _configure_xla_flags

_configure_xla_flags()


def _import_mjx_quietly() -> None:
    # mujoco.mjx prints "Failed to import warp" to stdout when its optional GPU backend (warp)
    # is absent, as it always is on CPU; keep that noise out of users' output.
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx  # noqa: F401


_import_mjx_quietly()

from fitjax.cpu import enable_compilation_cache  # noqa: E402

__version__ = "0.1.0"

__all__ = ["enable_compilation_cache", "__version__"]
