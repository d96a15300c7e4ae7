"""MJX's RK4 step with its four stages in one rolled loop, and where that loop may stand in for it.

``mjx.step`` on an RK4 model runs ``forward`` and then the three remaining stages in a scan with
``unroll=3``, so XLA compiles four copies of ``forward``. :func:`rk4_step_rolled` runs all four
stages as the iterations of one rolled ``lax.scan`` (the first stage is the state itself, tableau
a = 0): the same arithmetic, one ``forward`` to compile (docs/decisions.md, "Rolled RK4").

It reads MJX internals (``mujoco.mjx._src.forward``'s tableau, position integration and
``_advance``), so a task uses it only where :func:`rolled_rk4_support` vouches for it: an MJX
whose ``rungekutta4`` it follows (3.17, or 4.1-4.2, which differ in the fields they return) and,
on MJX 4.1 and later, a model without ball or free joints (their stage velocities get a
correction, RKMK, that this loop does not make). Anywhere else the task steps with the public
``mjx.step``: the same physics, slower to compile.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import io

import jax
import jax.numpy as jnp
import mujoco

with contextlib.redirect_stdout(io.StringIO()):  # MJX prints "Failed to import warp" on CPU
    from mujoco import mjx

# MJX versions whose rungekutta4 the rolled loop follows: "3" (mujoco-mjx 3.17) or "4" (4.1, 4.2).
FOLLOWED = {(3, 17): "3", (4, 1): "4", (4, 2): "4"}


def mjx_version() -> tuple[int, ...] | None:
    """The installed mujoco-mjx's version as integers (``None`` when it has no metadata)."""
    try:
        text = importlib.metadata.version("mujoco-mjx")
    except importlib.metadata.PackageNotFoundError:
        return None
    parts = []
    for piece in text.split(".")[:3]:
        digits = "".join(c for c in piece if c.isdigit())
        if not digits:
            break
        parts.append(int(digits))
    return tuple(parts)


def _internals():
    """MJX's private pieces the rolled loop calls, or ``None`` if any is missing."""
    try:
        from mujoco.mjx._src import forward, scan
    except ImportError:
        return None
    names = ("_RK4_A", "_RK4_B", "_integrate_pos", "_advance")
    if not all(hasattr(forward, n) for n in names) or not hasattr(scan, "flat"):
        return None
    return forward, scan


def rolled_rk4_support(mj_model: mujoco.MjModel, version: tuple[int, ...] | None = None) -> tuple[bool, str]:
    """``(True, "")`` where :func:`rk4_step_rolled` computes ``mjx.step`` for ``mj_model`` (an RK4
    model) on the installed MJX (or on ``version``), else ``(False, why not)``."""
    version = mjx_version() if version is None else version
    family = FOLLOWED.get(tuple(version[:2])) if version else None
    if family is None:
        shown = ".".join(map(str, version)) if version else "unknown"
        followed = ", ".join(f"{a}.{b}" for a, b in FOLLOWED)
        return False, f"mujoco-mjx {shown} is not a version the rolled loop follows ({followed})"
    if _internals() is None:
        return False, "this MJX lacks the internals the rolled loop calls"
    rotational = {mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_BALL}
    if family == "4" and any(int(t) in rotational for t in mj_model.jnt_type):
        return False, "the model has ball or free joints, whose RK4 stages MJX 4.1+ corrects (RKMK)"
    return True, ""


def rk4_step_rolled(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """``mjx.step`` for an RK4 model with all four RK stages in one rolled ``lax.scan``.

    Returns the fields the installed MJX's ``mjx.step`` returns: with MJX 4.1+ ``qacc`` is the
    stages' weighted acceleration and ``sensordata`` / ``actuator_length`` are the first
    stage's; with 3.17 they are the last stage's. Use it where :func:`rolled_rk4_support` says so.
    """
    internals = _internals()
    if internals is None:
        raise RuntimeError("rk4_step_rolled: this MJX lacks the internals it calls; use mjx.step")
    F, scan = internals
    family = FOLLOWED.get(tuple((mjx_version() or (0, 0))[:2]), "3")
    dt = m.opt.timestep
    d0 = d
    A, B = F._RK4_A, F._RK4_B
    a_stage = jnp.concatenate([jnp.zeros(1), jnp.diag(A)])  # state = d0 + a * dt * (previous k)
    t_stage = d.time + jnp.concatenate([jnp.zeros(1), jnp.tril(A).sum(axis=0)]) * dt
    first_stage = jnp.arange(4) == 0
    integrate_fn = lambda *args: F._integrate_pos(*args, dt=dt)

    def stage(carry, x):
        qvel, qacc, act_dot, kqvel, first, d = carry
        (a, b, t), is_first = x
        dqvel, dqacc, dact_dot = jax.tree_util.tree_map(lambda k: a * k, (kqvel, d.qacc, d.act_dot))
        kqpos = scan.flat(m, integrate_fn, "jqv", "q", m.jnt_type, d0.qpos, dqvel)
        kqvel = d0.qvel + dqacc * dt
        d = d.replace(qpos=kqpos, qvel=kqvel, act=d0.act + dact_dot * dt, time=t)
        d = mjx.forward(m, d)
        if family == "4":  # the first stage's sensors and actuator lengths, which MJX 4.1+ returns
            first = jax.tree_util.tree_map(
                lambda new, old: jnp.where(is_first, new, old), (d.sensordata, d.actuator_length), first
            )
        return (qvel + b * kqvel, qacc + b * d.qacc, act_dot + b * d.act_dot, kqvel, first, d), None

    zeros = jax.tree_util.tree_map(jnp.zeros_like, (d.qvel, d.qacc, d.act_dot))
    first = (d.sensordata, d.actuator_length) if family == "4" else ()
    abt = jnp.stack([a_stage, jnp.asarray(B), t_stage], axis=1)
    (qvel, qacc, act_dot, _, first, d1), _ = jax.lax.scan(stage, (*zeros, d.qvel, first, d), (abt, first_stage))
    d = d1.replace(qpos=d0.qpos, qvel=d0.qvel, act=d0.act, time=d0.time)
    if family == "3":
        return F._advance(m, d, act_dot, qacc, qvel)
    d = d.replace(sensordata=first[0], actuator_length=first[1])
    return F._advance(m, d, act_dot, qacc, qvel).replace(qacc=qacc, qacc_warmstart=d1.qacc)
