"""fitjax's CPU set-up is explicit: importing changes nothing, configure_cpu() sets the flags,
and a process that runs without them is told (fitjax.cpu)."""

import os
import subprocess
import sys
import textwrap

import jax
import pytest

from fitjax import cpu


def _child(code: str, **env_vars: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "FITJAX_NO_XLA_FLAGS")}
    env.update(env_vars)
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], env=env, capture_output=True, text=True, timeout=300
    )


def test_missing_flags_and_configure_keep_the_users_flags(monkeypatch):
    assert cpu.missing_xla_flags("") == list(cpu.DEFAULT_XLA_FLAGS)
    assert cpu.missing_xla_flags("--xla_cpu_use_fusion_emitters=true") == [cpu.DEFAULT_XLA_FLAGS[1]]
    # configuring appends only the missing flags and never overrides a flag the user set
    jax.numpy.zeros(1).block_until_ready()  # JAX has started (before XLA_FLAGS changes below)
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=true --my_flag=1")
    monkeypatch.setattr(cpu, "_warned", False)
    with pytest.warns(cpu.CpuConfigWarning, match="cannot take effect"):  # JAX runs already
        flags = cpu.configure_cpu(cache=False)
    assert flags.split() == ["--xla_cpu_use_fusion_emitters=true", "--my_flag=1", cpu.DEFAULT_XLA_FLAGS[1]]
    assert cpu.configure_cpu(cache=False) == flags  # idempotent


def test_import_changes_nothing_and_configure_cpu_sets_the_flags():
    done = _child("""
        import os, sys, io, contextlib
        import fitjax
        from fitjax import envs  # imports mujoco.mjx, quietly
        print("FLAGS=" + os.environ.get("XLA_FLAGS", "<unset>"))
        fitjax.configure_cpu(cache=False)
        print("FLAGS=" + os.environ["XLA_FLAGS"])
    """)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = [x for x in done.stdout.splitlines()]
    assert lines[0] == "FLAGS=<unset>"  # nothing else printed (no mjx/warp noise) before it
    assert lines[1] == "FLAGS=" + " ".join(cpu.DEFAULT_XLA_FLAGS)
    assert "CpuConfigWarning" not in done.stderr


@pytest.mark.parametrize("case", ["forgot", "too_late"])
def test_a_user_without_the_flags_is_told(case):
    code = (
        """
        import warnings
        import jax.numpy as jnp
        import fitjax
        from fitjax import envs
        warnings.simplefilter("always")
        jnp.zeros(1).block_until_ready()  # JAX started
        """
        + ("fitjax.configure_cpu(cache=False)\n" if case == "too_late" else "")
        + """
        env = envs.make("cartpole")
        print("BUILT")
    """
    )
    done = _child(code)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "BUILT" in done.stdout
    assert done.stderr.count("CpuConfigWarning") == 1, done.stderr  # told once, not per env
    assert "hundreds of times slower" in done.stderr
    if case == "too_late":
        assert "after JAX started its backend" in done.stderr


def test_configured_or_opted_out_processes_are_not_warned():
    configured = _child("""
        import warnings
        import fitjax
        fitjax.configure_cpu(cache=False)
        from fitjax import envs
        warnings.simplefilter("error", fitjax.cpu.CpuConfigWarning)
        envs.make("cartpole")
        print("OK")
    """)
    assert configured.returncode == 0 and "OK" in configured.stdout, configured.stderr[-2000:]
    opted_out = _child(
        """
        import os, warnings
        import fitjax
        fitjax.configure_cpu(cache=False)
        from fitjax import envs
        warnings.simplefilter("error", fitjax.cpu.CpuConfigWarning)
        envs.make("cartpole")
        print("FLAGS=" + os.environ.get("XLA_FLAGS", "<unset>"))
    """,
        FITJAX_NO_XLA_FLAGS="1",
    )
    assert opted_out.returncode == 0, opted_out.stderr[-2000:]
    assert "FLAGS=<unset>" in opted_out.stdout


def test_every_main_that_runs_mjx_configures_the_cpu():
    # a main that rolls MJX out without the flags runs hundreds of times slower (study's
    # --render-only once took 20 minutes for its zero-action baselines)
    import pathlib

    root = pathlib.Path(cpu.__file__).parent
    plain = {"runs/plotting.py"}  # plots from files, no JAX work
    for path in sorted(root.rglob("*.py")):
        text = path.read_text()
        rel = path.relative_to(root).as_posix()
        if "\ndef main(" in text and rel not in plain:
            body = text.split("\ndef main(", 1)[1].split("\ndef ", 1)[0]
            assert "configure_cpu(" in body, f"{rel}: main() must call fitjax.configure_cpu()"


def test_with_the_flags_a_batched_layer_gradient_is_right():
    """Known answer: the bias gradient of a tanh layer over a batched einsum (the ensemble's
    shape). XLA CPU's YNN fusions (jax 0.10.2, on without ``--xla_cpu_experimental_ynn_fusion_type=``)
    computed it 3% wrong; with fitjax's flags it matches float64 numpy."""
    import numpy as np

    rng = np.random.default_rng(0)
    x = rng.standard_normal((5, 32, 6)).astype(np.float32)
    g = rng.standard_normal((5, 32, 200)).astype(np.float32)
    w = np.full((5, 6, 200), 0.1, np.float32)

    def bias_gradient(x, g):
        def loss(b):
            z = jax.numpy.einsum("mbi,mio->mbo", x, 0.1 * jax.numpy.ones((5, 6, 200))) + b[:, None]
            return jax.numpy.sum(jax.numpy.tanh(z) * g)

        return jax.grad(loss)(jax.numpy.zeros((5, 200), jax.numpy.float32))

    got = np.asarray(jax.jit(bias_gradient)(x, g))
    z64 = np.einsum("mbi,mio->mbo", x.astype(np.float64), w.astype(np.float64))
    want = ((1 - np.tanh(z64) ** 2) * g).sum(1)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)
