"""Oracles shared by the solver's tests: the backward error of a WDLS step.

The step of (17)/(18) with ``v``: ``dq = Wq z + v`` where ``z`` solves the normal equations of the
stated cost, ``(Jw^T Jw + alpha I) z = Jw^T r`` with ``Jw = Wx J Wq`` and ``r = Wx (dx - J v)``.
The solver forms ``P = Jw Jw^T + alpha I``, factors it (Cholesky) and returns ``z = Jw^T y`` with
``P y = r``. Each of those steps is backward stable, so for the computed ``y`` and ``z`` the residual of
the normal equations is bounded by ``c (m + n) u ||Jw|| (||Jw||^2 + alpha) ||y||`` (u the unit roundoff),
plus what the roundings of ``r`` and of ``dq = Wq z + v`` add, ``u ||Jw|| (||Wx dx|| + ||Wx J|| ||v||)``
and ``u (||Jw||^2 + alpha) ||Wq^-1 v||``: the returned step is the exact minimiser of the cost for a
problem perturbed by that relative amount.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

U = np.finfo(float).eps / 2  # the unit roundoff


def _normal_equations(
    J: np.ndarray, dx: np.ndarray, wx: np.ndarray, wq: np.ndarray, damping: float, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Jw`` and ``r`` over the joints of weight > 0, and the mask of those joints."""
    free = wq > 0
    return wx[:, None] * J[:, free] * wq[free], wx * (dx - J @ v), free


def _r_scale(J: np.ndarray, dx: np.ndarray, wx: np.ndarray, v: np.ndarray) -> float:
    """What the rounding of ``r = Wx (dx - J v)`` scales with."""
    return float(np.linalg.norm(wx * dx) + np.linalg.norm(wx[:, None] * J, 2) * np.linalg.norm(v))


def _scale(
    J: np.ndarray, dx: np.ndarray, wx: np.ndarray, wq: np.ndarray, damping: float, v: np.ndarray,
    Jw: np.ndarray, r: np.ndarray, z: np.ndarray,
) -> float:  # fmt: skip
    """The bound of the residual, in units of (m + n) u (see the module docstring)."""
    m = J.shape[0]
    free = wq > 0
    y = np.linalg.solve(Jw @ Jw.T + damping * np.eye(m), r) if damping > 0 or m <= Jw.shape[1] else r
    norm_jw = np.linalg.norm(Jw, 2)
    norm_y = max(np.linalg.norm(y), np.linalg.norm(z) / max(norm_jw, 1e-300))
    return float(
        norm_jw * (norm_jw**2 + damping) * norm_y
        + norm_jw * _r_scale(J, dx, wx, v)
        + (norm_jw**2 + damping) * np.linalg.norm(v[free] / wq[free])
    )


def wdls_backward_error(
    J: np.ndarray,
    dx: np.ndarray,
    wx: np.ndarray,
    wq: np.ndarray,
    damping: float,
    dq: np.ndarray,
    v: np.ndarray | None = None,
) -> float:
    """The normal equations' residual of ``dq`` in units of ``(m + n) u`` (see the module docstring).

    Joints with ``wq = 0`` must not move from ``v`` (checked exactly); the others carry the residual.
    """
    m, n = J.shape
    v = np.zeros(n) if v is None else v
    Jw, r, free = _normal_equations(J, dx, wx, wq, damping, v)
    assert np.array_equal(dq[~free], v[~free]), "a joint of weight 0 moved"
    z = (dq[free] - v[free]) / wq[free]
    residual = Jw.T @ (Jw @ z) + damping * z - Jw.T @ r
    scale = _scale(J, dx, wx, wq, damping, v, Jw, r, z)
    return float(np.linalg.norm(residual) / max(scale, 1e-300) / ((m + n) * U))


def wdls_exact(
    J: np.ndarray, dx: np.ndarray, wx: np.ndarray, wq: np.ndarray, damping: float, v: np.ndarray | None = None
) -> np.ndarray:
    """The step of (17)/(18) for these floating-point data in exact rational arithmetic, rounded once.

    ``P y = r`` by Gaussian elimination on fractions (P is positive definite whenever the solver
    accepts the damping), then ``dq = Wq Jw^T y + v``.
    """
    m, n = J.shape
    v = np.zeros(n) if v is None else v
    free = [j for j in range(n) if wq[j] > 0]
    F = Fraction
    Jw = [[F(wx[i]) * F(J[i, j]) * F(wq[j]) for j in free] for i in range(m)]
    r = [F(wx[i]) * (F(dx[i]) - sum(F(J[i, j]) * F(v[j]) for j in range(n))) for i in range(m)]
    P = [[sum(a * b for a, b in zip(Jw[i], Jw[k], strict=True)) for k in range(m)] for i in range(m)]
    for i in range(m):
        P[i][i] += F(damping)
    for c in range(m):
        p = max(range(c, m), key=lambda i: abs(P[i][c]))
        P[c], P[p], r[c], r[p] = P[p], P[c], r[p], r[c]
        for i in range(c + 1, m):
            f = P[i][c] / P[c][c]
            P[i] = [a - f * b for a, b in zip(P[i], P[c], strict=True)]
            r[i] -= f * r[c]
    y = [F(0)] * m
    for c in reversed(range(m)):
        y[c] = (r[c] - sum(P[c][j] * y[j] for j in range(c + 1, m))) / P[c][c]
    dq = np.array(v, dtype=float)
    for a, j in enumerate(free):
        dq[j] = float(F(wq[j]) * sum(Jw[i][a] * y[i] for i in range(m)) + F(v[j]))
    return dq


def wdls_forward_bound(
    J: np.ndarray,
    dx: np.ndarray,
    wx: np.ndarray,
    wq: np.ndarray,
    damping: float,
    dq: np.ndarray,
    v: np.ndarray | None = None,
    factor: float = 4.0,
) -> float:
    """A bound of ``||dq - wdls_exact(...)||`` that backward errors of ``factor (m + n) u`` give.

    A perturbation ``dP`` of the solve of ``P y = r`` (and ``dr`` of the rounding of ``r``) moves
    ``z = Jw^T P^-1 r`` by ``Jw^T P^-1 (dr - dP y)``, where ``||Jw^T P^-1|| = max s / (s^2 + alpha)``
    over the singular values s of Jw; ``Jw^T y`` adds its own rounding; ``Wq`` and ``+ v`` theirs.
    """
    m, n = J.shape
    v = np.zeros(n) if v is None else v
    Jw, r, _ = _normal_equations(J, dx, wx, wq, damping, v)
    P = Jw @ Jw.T + damping * np.eye(m)
    y = np.linalg.solve(P, r)
    s = np.linalg.svd(Jw, compute_uv=False) if Jw.size else np.zeros(1)
    gain = float(np.max(s / np.maximum(s * s + damping, 1e-300)))  # ||Jw^T P^-1||
    norm_jw, norm_y = np.linalg.norm(Jw, 2), np.linalg.norm(y)
    r_scale = _r_scale(J, dx, wx, v)
    gamma = factor * (m + n) * U
    z_error = gamma * (gain * (np.linalg.norm(P, 2) * norm_y + r_scale) + norm_jw * norm_y)
    return float(z_error * wq.max() + 2 * U * (np.linalg.norm(dq) + np.linalg.norm(v)))
