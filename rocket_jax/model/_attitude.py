"""Attitude kinematics: the rotation R of Eq. 11 from the Euler angles, and quaternion
kinematics, an option beside the paper's Euler angles (`docs/model.md#quaternion-attitude`).

The unit quaternion q = (w, x, y, z) represents C = R^T, the body-to-inertial rotation
(R of Eq. 11 maps inertial to body components, its rows are the body axes). With body
rates omega, R' = -[omega x] R (Eq. 15 satisfies it: tested), so C' = C [omega x] and

    q' = 1/2 q (x) (0, omega),

which has no singularity: a flight that pitches through +-90 degrees is flown. The
reported Euler angles are read back from R: theta = asin(R_20), phi = atan2(-R_21, R_22),
psi = atan2(-R_10, R_00), with theta in [-pi/2, pi/2]; phi and psi are continued from
step to step across +-180 degrees (`continued`), as the Euler kinematics integrate them.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._kernels import components, sincos


def rotation_matrix(euler: Float[ArrayLike, "3"]) -> Float[Array, "3 3"]:
    """R = Rz(psi) Ry(theta) Rx(phi) of Eq. 11; its rows are i, j, k in inertial axes."""
    return rotation_from_trig(*sincos(euler))


def rotation_from_trig(sin, cos) -> Float[Array, "3 3"]:
    """`rotation_matrix` from the Euler angles' sines and cosines, computed elsewhere."""
    sf, st, ss = sin[0], sin[1], sin[2]
    cf, ct, cs = cos[0], cos[1], cos[2]
    return jnp.array(
        [
            [cs * ct, cs * st * sf + ss * cf, ss * sf - cs * st * cf],
            [-ss * ct, cs * cf - ss * st * sf, ss * st * cf + cs * sf],
            [st, -ct * sf, ct * cf],
        ]
    )


def rotation_from_quaternion(q: Float[ArrayLike, "4"]) -> Float[Array, "3 3"]:
    """R (inertial to body, rows the body axes) of the unit quaternion `q` of C = R^T."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)],
            [2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)],
            [2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_from_rotation(r: Float[ArrayLike, "3 3"]) -> Float[Array, "4"]:
    """The unit quaternion (w >= 0 where it is the largest part) of C = R^T, by
    Shepperd's method: the largest of w, x, y, z is taken from the diagonal, the others
    from the off-diagonal sums, so that no division is by a small number."""
    c = jnp.asarray(r).T
    squares = 0.25 * jnp.array(
        [
            1 + c[0, 0] + c[1, 1] + c[2, 2],
            1 + c[0, 0] - c[1, 1] - c[2, 2],
            1 - c[0, 0] + c[1, 1] - c[2, 2],
            1 - c[0, 0] - c[1, 1] + c[2, 2],
        ]
    )
    largest = jnp.argmax(squares)
    root = jnp.sqrt(jnp.max(squares))
    quarter = 0.25 / root
    candidates = jnp.array(
        [
            [
                root,
                (c[2, 1] - c[1, 2]) * quarter,
                (c[0, 2] - c[2, 0]) * quarter,
                (c[1, 0] - c[0, 1]) * quarter,
            ],
            [
                (c[2, 1] - c[1, 2]) * quarter,
                root,
                (c[0, 1] + c[1, 0]) * quarter,
                (c[0, 2] + c[2, 0]) * quarter,
            ],
            [
                (c[0, 2] - c[2, 0]) * quarter,
                (c[0, 1] + c[1, 0]) * quarter,
                root,
                (c[1, 2] + c[2, 1]) * quarter,
            ],
            [
                (c[1, 0] - c[0, 1]) * quarter,
                (c[0, 2] + c[2, 0]) * quarter,
                (c[1, 2] + c[2, 1]) * quarter,
                root,
            ],
        ]
    )
    return candidates[largest]


def quaternion_rate(q: Float[ArrayLike, "4"], omega: Float[ArrayLike, "3"]) -> Float[Array, "4"]:
    """q' = 1/2 q (x) (0, omega) for body rates `omega` [rad/s]."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    p, r, s = omega[0], omega[1], omega[2]
    return 0.5 * jnp.stack(
        [
            -x * p - y * r - z * s,
            w * p + y * s - z * r,
            w * r - x * s + z * p,
            w * s + x * r - y * p,
        ]
    )


def euler_from_quaternion(q: Float[ArrayLike, "4"]) -> Float[Array, "3"]:
    """(phi, theta, psi) [rad] of the rotation of `q` (module docstring)."""
    r = rotation_from_quaternion(q)
    theta = jnp.arcsin(jnp.clip(r[2, 0], -1.0, 1.0))
    phi = jnp.arctan2(-r[2, 1], r[2, 2])
    psi = jnp.arctan2(-r[1, 0], r[0, 0])
    return components(phi, theta, psi)


def continued(euler: Float[ArrayLike, "3"], previous: Float[ArrayLike, "3"]) -> Float[Array, "3"]:
    """`euler` with phi and psi moved by whole turns to lie within pi of `previous`
    (theta unchanged): angles that run on continuously instead of jumping at +-pi."""
    turns = jnp.round((previous - euler) / (2.0 * jnp.pi))
    turns = turns * jnp.array([1.0, 0.0, 1.0])
    return euler + 2.0 * jnp.pi * turns


def normalized(q: Float[ArrayLike, "4"]) -> Float[Array, "4"]:
    """`q` / |q|: integration drifts the norm slowly; each step renormalizes."""
    return q / jnp.sqrt(jnp.sum(q * q))
