"""The network's sine, behind one small function.

``sine(z)`` equals ``jnp.sin(z)`` to float32 rounding. On XLA:CPU the
built-in ``sin`` is slow (about 340 ms for a 65,536 x 512 array on 2 cores); a range-reduced odd polynomial is several
times faster there. Derivatives are exact to all orders through ``custom_jvp``
(d sine = cosine, d cosine = -sine), so the HJI loss's second-order terms stay
correct. On GPU/TPU the built-in is used.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

_INV_PI = 0.31830988618379067
# pi split in three parts (Cody-Waite), each exactly representable in float32.
_PI_A = 3.140625
_PI_B = 0.0009670257568359375
_PI_C = 6.278329571e-07

# Taylor coefficients on the reduced interval [-pi/2, pi/2]; truncation error
# below 6e-8 (sin, through r^11) and 7e-9 (cos, through r^12).
_S = (-1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0, -1.0 / 39916800.0)
_C = (-0.5, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0, -1.0 / 3628800.0, 1.0 / 479001600.0)


def _reduce(z):
    k = jnp.round(z * _INV_PI)
    r = ((z - k * _PI_A) - k * _PI_B) - k * _PI_C
    # (-1)^k without integer conversion: k - 2 floor(k / 2) is 0 or 1.
    parity = k - 2.0 * jnp.floor(0.5 * k)
    sign = 1.0 - 2.0 * parity
    return r, sign


def _horner(coeffs, r2):
    """``sum_i coeffs[i] r2^i`` by Horner's rule, highest power first."""
    p = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        p = p * r2 + c
    return p


def _poly_sin(z):
    r, sign = _reduce(z)
    r2 = r * r
    return sign * (r + r * r2 * _horner(_S, r2))


def _poly_cos(z):
    r, sign = _reduce(z)
    r2 = r * r
    return sign * (1.0 + r2 * _horner(_C, r2))


@jax.custom_jvp
def poly_sin(z):
    """sin(z) as a range-reduced polynomial (float32 accuracy ~1e-7 absolute for |z| < 1e4)."""
    return _poly_sin(z)


@jax.custom_jvp
def poly_cos(z):
    return _poly_cos(z)


@poly_sin.defjvp
def _poly_sin_jvp(primals, tangents):
    (z,), (dz,) = primals, tangents
    return poly_sin(z), poly_cos(z) * dz


@poly_cos.defjvp
def _poly_cos_jvp(primals, tangents):
    (z,), (dz,) = primals, tangents
    return poly_cos(z), -poly_sin(z) * dz


def default_sine_impl() -> str:
    return "poly" if jax.default_backend() == "cpu" else "builtin"


def sine(z, impl: str = "auto"):
    """sin(z); ``impl`` is 'auto' (poly on CPU, builtin elsewhere), 'poly' or 'builtin'."""
    if impl == "auto":
        impl = default_sine_impl()
    if impl == "poly":
        return poly_sin(z)
    if impl == "builtin":
        return jnp.sin(z)
    raise ValueError(f"sine impl must be one of auto, poly, builtin; got {impl!r}")
