"""``sin`` and ``cos`` from multiply-adds only, for the planner's forward kinematics.

XLA:CPU evaluates ``jnp.sin``/``jnp.cos`` one element at a time (about 5 ns each on the 2-core
machine this project targets, against 0.6 ns for ``exp``), and the Reacher planning cost needs
14 of them per particle and step. This version vectorises: Cody-Waite reduction to
``[-pi/4, pi/4]`` and the Cephes single-precision polynomials: within 2e-7 of the exact values
for ``|x| <= 1e4`` (tested on ``|x| <= 50`` and at ``+-1e4``); beyond, the reduction loses bits
but the results stay in ``[-1, 1]``; NaN for non-finite input, like ``jnp.sin``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_TWO_OVER_PI = 0.6366197723675814
# pi/2 split so that q * _PIO2_A is exact for |q| < 2^15.
_PIO2_A = 1.5703125
_PIO2_B = 4.837512969970703125e-4
_PIO2_C = 7.54978995489188216e-8


def sin_cos(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(sin(x), cos(x))`` elementwise, float32."""
    x = jnp.asarray(x, jnp.float32)
    q = jnp.round(x * _TWO_OVER_PI)
    r = ((x - q * _PIO2_A) - q * _PIO2_B) - q * _PIO2_C
    r = jnp.clip(r, -0.7853982, 0.7853982)  # only bites far beyond |x| = 1e4, where the reduction fails
    z = r * r
    sin_r = ((-1.9515295891e-4 * z + 8.3321608736e-3) * z - 1.6666654611e-1) * z * r + r
    cos_r = ((2.443315711809948e-5 * z - 1.388731625493765e-3) * z + 4.166664568298827e-2) * z * z - 0.5 * z + 1.0
    quadrant = jnp.mod(q, 4.0)  # exact for the q of finite float32 input
    swap = (quadrant == 1.0) | (quadrant == 3.0)
    sin_x = jnp.where(swap, cos_r, sin_r)
    cos_x = jnp.where(swap, sin_r, cos_r)
    sin_x = jnp.where(quadrant >= 2.0, -sin_x, sin_x)
    cos_x = jnp.where((quadrant == 1.0) | (quadrant == 2.0), -cos_x, cos_x)
    return sin_x, cos_x
