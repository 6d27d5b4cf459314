"""Numerical leg IK for the footskate cleanup (paper §3.7): damped Gauss-Newton on every frame.

One leg is a chain hip → knee → ankle (→ foot joints below the ankle). Its unknowns on each
frame are three small rotation vectors δ (radians), post-multiplied onto the joints' local
rotations, ``R = R₀ · exp(δ)``. The cost per frame is

    Σ_points |W (p(δ) - target)|² + δᵀ Λ δ,

W a per-point, per-axis weight (0 where a point has no target) and Λ a 9 × 9 regulariser that
keeps the pose near the original. Each iteration solves the damped normal equations
``(JᵀJ + Λ + μI) s = Jᵀr + Λδ`` (Levenberg-Marquardt) with the analytic Jacobian: a change ε of
δ_j turns everything below joint j about the world axis ``W_j J_r(δ_j) ε`` through the joint,
where J_r is the right Jacobian of the exponential map. A trust region caps each joint's turn
per iteration, and each frame starts from its predecessor's solution when that is better.

The kernel is a plain loop over frames in numba: the 9 × 9 systems are far too small for
batched numpy calls to pay their per-call overhead (measured on a 100-frame B': a batched numpy
Gauss-Newton took ~14 ms, this kernel ~0.6 ms per leg).
"""

from __future__ import annotations

import numba
import numpy as np

from .motion import UP


@numba.njit(cache=True, nogil=True)
def _exp_jr(r: np.ndarray, e: np.ndarray, jr: np.ndarray) -> None:
    """exp([r]×) into e and the right Jacobian J_r(r) into jr (3 × 3 each)."""
    t2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    if t2 < 1e-12:  # Taylor series: the closed forms lose all precision near 0
        a = 1.0 - t2 / 6.0
        b = 0.5 - t2 / 24.0
        c = 1.0 / 6.0 - t2 / 120.0
    else:
        t = np.sqrt(t2)
        s = np.sin(t)
        a = s / t
        b = (1.0 - np.cos(t)) / t2
        c = (t - s) / (t2 * t)
    k = np.zeros((3, 3))
    k[0, 1], k[0, 2], k[1, 2] = -r[2], r[1], -r[0]
    k[1, 0], k[2, 0], k[2, 1] = r[2], -r[1], r[0]
    for i in range(3):
        for j in range(3):
            k2 = k[i, 0] * k[0, j] + k[i, 1] * k[1, j] + k[i, 2] * k[2, j]
            eye = 1.0 if i == j else 0.0
            e[i, j] = eye + a * k[i, j] + b * k2
            jr[i, j] = eye - b * k[i, j] + c * k2


@numba.njit(cache=True, nogil=True)
def _mm(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@numba.njit(cache=True, nogil=True)
def _mv(a: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    for i in range(3):
        out[i] = a[i, 0] * v[0] + a[i, 1] * v[1] + a[i, 2] * v[2]


@numba.njit(cache=True, nogil=True)
def _cholesky_solve(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """Solve a x = b for a symmetric positive definite a (n × n), in place of a."""
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        d = np.sqrt(s)
        a[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / d
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= a[i, k] * x[k]
        x[i] = s / a[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= a[k, i] * x[k]
        x[i] = s / a[i, i]


@numba.njit(cache=True, nogil=True)
def _evaluate(
    f: int,
    x: np.ndarray,
    parent_rot: np.ndarray,
    hip_pos: np.ndarray,
    rot0: np.ndarray,
    t_knee: np.ndarray,
    t_ankle: np.ndarray,
    t_points: np.ndarray,
    targets: np.ndarray,
    weights: np.ndarray,
    lam: np.ndarray,
    up: int,
    below: float,
    with_jacobian: bool,
    lhs: np.ndarray,
    rhs: np.ndarray,
    e: np.ndarray,
    jr: np.ndarray,
    wr: np.ndarray,
    axes: np.ndarray,
    org: np.ndarray,
    tmp: np.ndarray,
    v: np.ndarray,
    p: np.ndarray,
    jac: np.ndarray,
) -> float:
    """Cost of δ = x on frame f; with_jacobian also fills the normal equations JᵀJ + Λ, Jᵀr + Λx.

    The arrays after ``rhs`` are scratch space (allocated once by the caller): e, jr, wr, axes
    (3, 3, 3) for the joints' exp(δ), right Jacobians, world rotations and world δ axes; org
    (3, 3) their world positions; tmp (3, 3); v, p (3,); jac (3, 9).
    """
    for c in range(3):
        _exp_jr(x[3 * c : 3 * c + 3], e[c], jr[c])
    # Forward kinematics of the chain.
    _mm(parent_rot[f], rot0[f, 0], tmp)
    _mm(tmp, e[0], wr[0])
    org[0] = hip_pos[f]
    _mv(wr[0], t_knee[f], v)
    org[1] = org[0] + v
    _mm(wr[0], rot0[f, 1], tmp)
    _mm(tmp, e[1], wr[1])
    _mv(wr[1], t_ankle[f], v)
    org[2] = org[1] + v
    _mm(wr[1], rot0[f, 2], tmp)
    _mm(tmp, e[2], wr[2])
    cost = 0.0
    for i in range(9):
        li = 0.0
        for j in range(9):
            li += lam[i, j] * x[j]
        cost += x[i] * li
        if with_jacobian:
            rhs[i] = li
            for j in range(9):
                lhs[i, j] = lam[i, j]
    if with_jacobian:
        for c in range(3):
            _mm(wr[c], jr[c], axes[c])
    for k in range(t_points.shape[1]):
        if weights[f, k].max() == 0.0:
            continue
        _mv(wr[2], t_points[f, k], v)
        for d in range(3):
            p[d] = org[2, d] + v[d]
        if with_jacobian:
            # d p / d δ_c,i = axis × (p - origin of joint c)
            for c in range(3):
                rx = p[0] - org[c, 0]
                ry = p[1] - org[c, 1]
                rz = p[2] - org[c, 2]
                for i in range(3):
                    ax, ay, az = axes[c, 0, i], axes[c, 1, i], axes[c, 2, i]
                    jac[0, 3 * c + i] = ay * rz - az * ry
                    jac[1, 3 * c + i] = az * rx - ax * rz
                    jac[2, 3 * c + i] = ax * ry - ay * rx
        for d in range(3):
            w = weights[f, k, d]
            if d == up and p[d] < targets[f, k, d]:
                w *= below  # sinking below a target costs more than hovering above it
            r = w * (p[d] - targets[f, k, d])
            cost += r * r
            if with_jacobian:
                for i in range(9):
                    ji = w * jac[d, i]
                    rhs[i] += ji * r
                    for j in range(9):
                        lhs[i, j] += ji * w * jac[d, j]
    return cost


@numba.njit(cache=True, nogil=True)
def solve_legs(
    parent_rot: np.ndarray,
    hip_pos: np.ndarray,
    rot0: np.ndarray,
    t_knee: np.ndarray,
    t_ankle: np.ndarray,
    t_points: np.ndarray,
    targets: np.ndarray,
    weights: np.ndarray,
    lam: np.ndarray,
    previous: np.ndarray,
    iterations: int,
    max_step: float,
    up: int = UP,
    below: float = 1.0,
) -> np.ndarray:
    """Hip, knee and ankle rotation changes of one leg on m frames, by Levenberg-Marquardt.

    Parameters
    ----------
    parent_rot : (m, 3, 3)
        World rotation of the hip's parent (not changed by the solve).
    hip_pos : (m, 3)
        World position of the hip (after any root shift).
    rot0 : (m, 3, 3, 3)
        Original local rotations of hip, knee, ankle.
    t_knee, t_ankle : (m, 3)
        Local translations of knee (in the hip's frame) and ankle (in the knee's frame).
    t_points : (m, q, 3)
        Foot points in the ankle's frame (zeros for the ankle itself).
    targets : (m, q, 3)
        World positions asked for, skeleton units.
    weights : (m, q, 3)
        Square roots of the residual weights (0: no target), per unit length.
    lam : (9, 9)
        Regulariser Λ on δ = (δ_hip, δ_knee, δ_ankle).
    previous : (m,) int
        Row of the previous frame (solved before this one), -1 if it is not among the rows.
    iterations : int
    max_step : float
        Largest turn of any joint per iteration, radians (a trust region on top of the damping).
    up : int
        The vertical axis.
    below : float
        Extra factor on the vertical weight where a point is below its target: where targets
        cannot all be met, a foot on the floor misses along the ground, not into it.

    Returns
    -------
    ndarray, (m, 9)
        δ per frame, radians; exactly 0 on frames without any weight.

    Each iteration takes the damped Gauss-Newton step and keeps it only if the cost fell
    (then the damping μ shrinks, else it grows): near a straight knee the Gauss-Newton model
    is poor and plain steps stall or overshoot.
    """
    m = hip_pos.shape[0]
    out = np.zeros((m, 9))
    lhs = np.empty((9, 9))  # normal equations at the current solution
    rhs = np.empty(9)
    lhs_t = np.empty((9, 9))  # ... and at a trial step
    rhs_t = np.empty(9)
    a = np.empty((9, 9))
    step = np.empty(9)
    trial = np.empty(9)
    scratch = (
        np.empty((3, 3, 3)), np.empty((3, 3, 3)), np.empty((3, 3, 3)), np.empty((3, 3, 3)),
        np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3), np.empty((3, 9)),
    )
    args = (parent_rot, hip_pos, rot0, t_knee, t_ankle, t_points, targets, weights, lam, up, below)
    for f in range(m):
        if weights[f].max() == 0.0:
            continue
        x = out[f]
        mu = 1e-4
        cost = _evaluate(f, x, *args, True, lhs, rhs, *scratch)
        if previous[f] >= 0:
            # Warm start from the neighbouring frame's solution: corrections build up smoothly
            # over a fade, so a large one is reached a little at a time, not from scratch.
            warm = _evaluate(f, out[previous[f]], *args, True, lhs_t, rhs_t, *scratch)
            if warm < cost:
                x[:] = out[previous[f]]
                cost = warm
                lhs[:, :] = lhs_t
                rhs[:] = rhs_t
        for _ in range(iterations):
            a[:, :] = lhs
            for i in range(9):
                a[i, i] += mu
            _cholesky_solve(a, rhs, step)
            big = 0.0
            for c in range(3):
                big = max(big, np.sqrt(step[3 * c] ** 2 + step[3 * c + 1] ** 2 + step[3 * c + 2] ** 2))
            scale = 1.0 if big <= max_step else max_step / big
            if scale * big < 1e-6:
                break  # converged to a microradian: the fixed count is only an upper bound
            for i in range(9):
                trial[i] = x[i] - scale * step[i]
            new = _evaluate(f, trial, *args, True, lhs_t, rhs_t, *scratch)
            if new < cost:
                x[:] = trial
                gained = cost - new
                cost = new
                lhs[:, :] = lhs_t
                rhs[:] = rhs_t
                mu = max(mu / 3.0, 1e-9)
                if gained < 1e-4 * cost:
                    break  # the last step bought less than 0.01 % of the cost: done
            else:
                mu *= 8.0
    return out
