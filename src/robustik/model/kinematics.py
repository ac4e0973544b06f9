"""Compiled kernels for forward kinematics and the geometric Jacobian of a serial chain.

The chain is stored in a normalised form in which every joint moves along or about its local z axis:

    T_base_tip(q) = F_0 · M_0(q_0) · F_1 · M_1(q_1) ··· M_{n-1}(q_{n-1}) · F_n

where ``F_k`` are constant transforms and ``M_i`` is ``Rz(q_i)`` (revolute) or ``Tz(q_i)`` (prismatic).
Any joint axis is brought to z by a constant rotation folded into the neighbouring ``F`` (see
:mod:`robustik.model.robot`), so the kernel never needs Rodrigues' formula and the DH and URDF models
share one code path. ``frames`` (m + 1, 16) holds each ``F_k`` as 12 numbers, the rotation row-major
then the translation, and in column 12 the kind of joint k (0 revolute, 1 prismatic). Few arguments
keep the call from Python cheap (each array argument costs ~50 ns).

Mimic joints: the chain's m joints are driven by n <= m variables, joint k by ``q_k = a_k q[v_k] + b_k``
(URDF ``<mimic>``: multiplier a, offset b). Column 13 holds ``v_k``, column 14 ``a_k`` (the offset is
folded into ``F_k``, since ``M(a q + b) = M(b) M(a q)`` about one axis), column 15 is 1 for the first
joint that a variable drives. Column 12 of the last row is :data:`COUPLED` when some joint is not
driven one to one by its own variable, :data:`PLAIN` otherwise (columns 13-15 then say v_k = k,
a_k = 1); a plain chain takes the walk below unchanged, a coupled one :func:`_chain_coupled`, where
the Jacobian column of a variable sums the columns of the joints it drives, each times a_k.

The Jacobian's columns are ``[z_i x (p_tip - o_i); z_i]`` for a revolute joint and ``[z_i; 0]`` for a
prismatic one, with ``z_i`` and ``o_i`` the joint's axis and origin in the base frame: linear velocity
of the tip origin, then angular velocity, both in the base frame.

Each equation has one implementation, an inlined function on scalars (:func:`sincos`, :func:`_turn`,
:func:`_slide`, :func:`_then`, :func:`_lever`). Two walks use them: :func:`_chain`, one configuration
at a time (the controller step and the IK inner loop call it from compiled code), and
:func:`_chain_lanes`, a block of configurations advanced together joint by joint, so that every
operation is a loop over the block that the compiler turns into SIMD instructions; the batch entry
point runs blocks in parallel. ``math.sin`` and ``math.cos`` are library calls that the compiler
cannot vectorise, which is why :func:`sincos` exists (see there).

These functions are the single implementation of the equations; the :class:`~robustik.model.Robot`
methods only validate and allocate. They write into arrays the caller owns.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from robustik.spatial import FloatArray

__all__ = [
    "COUPLED",
    "PLAIN",
    "PRISMATIC",
    "REVOLUTE",
    "SINCOS_MAX",
    "chain_batch",
    "chain_single",
    "sincos",
]

REVOLUTE = 0
PRISMATIC = 1
PLAIN = 0
COUPLED = 1

# Reassociation and fused multiply-add let LLVM vectorise the 3 x 3 products (about 30% faster); the
# no-NaN / no-inf assumptions are left out so that the finiteness check on q stays meaningful.
_FASTMATH = {"reassoc", "contract", "nsz", "arcp"}

# --- sine and cosine -------------------------------------------------------------------------------
# Reduction x = k pi/2 + r, |r| <= pi/4, with pi/2 split in three parts (Cody and Waite); the first
# two parts have 33 significant bits each, so k * _PIO2_1 and k * _PIO2_2 are exact for |k| < 2**20,
# and the three together carry pi/2 to about 120 bits (fdlibm's pio2_1, pio2_2, pio2_2t). The
# polynomials are the minimax kernels of fdlibm (Sun Microsystems, 1993; __kernel_sin.c and
# __kernel_cos.c), accurate to below one unit in the last place on |r| <= pi/4.
SINCOS_MAX = 1.0e5
"""Largest |x| for which :func:`sincos` uses its own reduction; beyond it falls back to ``math``."""
_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624879595063154e-21
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


# Not inline="always": numba's own inlining would compile this body with the caller's fast-math flags,
# and reassociation would fold the three-part reduction back into one product (the error this causes:
# docs/benchmarks/recorded.md). LLVM still inlines it into the callers' loops, keeping these flags.
@nb.njit(cache=True, fastmath={"contract"})
def _sincos_reduced(x: float) -> tuple[float, float]:
    """(sin x, cos x) for |x| <= SINCOS_MAX, branch-free so that a loop over it vectorises."""
    k = math.floor(x * _INV_PIO2 + 0.5)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    sr = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    cr = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    quadrant = np.int64(k)
    odd = (quadrant & 1) != 0
    s = cr if odd else sr
    c = sr if odd else cr
    s = -s if (quadrant & 2) != 0 else s
    c = -c if ((quadrant + 1) & 2) != 0 else c
    return s, c


@nb.njit(cache=True)
def sincos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)``, within about two units in the last place of the exact values.

    The reduced angle's rounding error is dropped: carrying it into the kernels, as fdlibm does,
    would halve the error at a cost in the batched kinematics' time, for no visible gain in a chain
    whose products round more than that. The measured errors and costs are in
    ``docs/benchmarks/recorded.md``.

    Written out (rather than calling ``math``) so that a loop over many angles compiles to SIMD
    instructions: 4-8 angles per instruction instead of two library calls per angle. Arguments beyond
    :data:`SINCOS_MAX` (many turns of a continuous joint) go to ``math``.
    """
    if abs(x) <= SINCOS_MAX:
        return _sincos_reduced(x)
    return math.sin(x), math.cos(x)


# --- one joint -------------------------------------------------------------------------------------
# A frame is a 12-tuple: the rotation row-major (r00, r01, r02, r10, ..., r22), then the origin.


@nb.njit(cache=True, inline="always", fastmath=_FASTMATH)
def _turn(F: tuple, c: float, s: float) -> tuple:  # type: ignore[type-arg]
    """``F · Rz(q)`` with c = cos q, s = sin q: only the x and y columns change."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz = F
    return (
        c * r00 + s * r01, c * r01 - s * r00, r02,
        c * r10 + s * r11, c * r11 - s * r10, r12,
        c * r20 + s * r21, c * r21 - s * r20, r22,
        px, py, pz,
    )  # fmt: skip


@nb.njit(cache=True, inline="always", fastmath=_FASTMATH)
def _slide(F: tuple, d: float) -> tuple:  # type: ignore[type-arg]
    """``F · Tz(d)``: the origin moves along the z column."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz = F
    return (r00, r01, r02, r10, r11, r12, r20, r21, r22, px + d * r02, py + d * r12, pz + d * r22)


@nb.njit(cache=True, inline="always", fastmath=_FASTMATH)
def _then(F: tuple, f: FloatArray) -> tuple:  # type: ignore[type-arg]
    """``F · f`` with ``f`` a row of ``frames`` (a constant transform)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz = F
    return (
        r00 * f[0] + r01 * f[3] + r02 * f[6],
        r00 * f[1] + r01 * f[4] + r02 * f[7],
        r00 * f[2] + r01 * f[5] + r02 * f[8],
        r10 * f[0] + r11 * f[3] + r12 * f[6],
        r10 * f[1] + r11 * f[4] + r12 * f[7],
        r10 * f[2] + r11 * f[5] + r12 * f[8],
        r20 * f[0] + r21 * f[3] + r22 * f[6],
        r20 * f[1] + r21 * f[4] + r22 * f[7],
        r20 * f[2] + r21 * f[5] + r22 * f[8],
        px + r00 * f[9] + r01 * f[10] + r02 * f[11],
        py + r10 * f[9] + r11 * f[10] + r12 * f[11],
        pz + r20 * f[9] + r21 * f[10] + r22 * f[11],
    )


@nb.njit(cache=True, inline="always", fastmath=_FASTMATH)
def _lever(zx: float, zy: float, zz: float, dx: float, dy: float, dz: float) -> tuple[float, float, float]:
    """``z x d``: the linear velocity of the tip per unit rate of a revolute joint (d = tip - origin)."""
    return zy * dz - zz * dy, zz * dx - zx * dz, zx * dy - zy * dx


@nb.njit(cache=True, inline="always")
def _store_pose(F: tuple, T: FloatArray) -> None:  # type: ignore[type-arg]
    r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz = F
    T[0, 0], T[0, 1], T[0, 2], T[0, 3] = r00, r01, r02, px
    T[1, 0], T[1, 1], T[1, 2], T[1, 3] = r10, r11, r12, py
    T[2, 0], T[2, 1], T[2, 2], T[2, 3] = r20, r21, r22, pz
    T[3, 0], T[3, 1], T[3, 2], T[3, 3] = 0.0, 0.0, 0.0, 1.0


@nb.njit(cache=True, inline="always")
def _frame_of(f: FloatArray) -> tuple:  # type: ignore[type-arg]
    return (f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7], f[8], f[9], f[10], f[11])


# --- one configuration -----------------------------------------------------------------------------


@nb.njit(cache=True, inline="always", fastmath=_FASTMATH)
def _chain(frames: FloatArray, q: FloatArray, T: FloatArray, J: FloatArray, A: FloatArray) -> int:
    """Walk the chain once; write the tip pose ``T`` (4, 4) and, when they are not empty, ``J``, ``A``.

    ``J`` (6, n) receives the geometric Jacobian; ``A`` (n, 6) each joint's origin and axis in the
    base frame. Pass (6, 0) and (0, 6) arrays to skip them. Returns 0, or 1 when ``q`` holds NaN or
    inf (the outputs are then meaningless). A chain with mimic joints goes to :func:`_chain_coupled`.
    """
    n = frames.shape[0] - 1
    if frames[n, 12] != PLAIN:
        return _chain_coupled(frames, q, T, J, A)
    want_j = J.shape[1] == n
    want_a = A.shape[0] == n
    F = _frame_of(frames[0])
    for i in range(n):
        qi = q[i]
        if not math.isfinite(qi):
            return 1
        revolute = frames[i, 12] == REVOLUTE
        if want_j:
            # A revolute joint's origin waits in the linear rows until the tip is known.
            J[0, i], J[1, i], J[2, i] = (F[9], F[10], F[11]) if revolute else (F[2], F[5], F[8])
            J[3, i], J[4, i], J[5, i] = (F[2], F[5], F[8]) if revolute else (0.0, 0.0, 0.0)
        if want_a:
            A[i, 0], A[i, 1], A[i, 2] = F[9], F[10], F[11]
            A[i, 3], A[i, 4], A[i, 5] = F[2], F[5], F[8]
        if revolute:
            s, c = sincos(qi)
            F = _turn(F, c, s)
        else:
            F = _slide(F, qi)
        F = _then(F, frames[i + 1])
    _store_pose(F, T)
    if want_j:
        for i in range(n):
            if frames[i, 12] == REVOLUTE:
                J[0, i], J[1, i], J[2, i] = _lever(
                    J[3, i], J[4, i], J[5, i], F[9] - J[0, i], F[10] - J[1, i], F[11] - J[2, i]
                )
    return 0


@nb.njit(cache=True, fastmath=_FASTMATH)
def _chain_coupled(frames: FloatArray, q: FloatArray, T: FloatArray, J: FloatArray, A: FloatArray) -> int:
    """:func:`_chain` for a chain whose m joints are driven by the n variables ``q`` through columns 13-15.

    A revolute joint k adds ``a_k [z_k x (p - o_k); z_k]`` to the column of its variable, a prismatic
    one ``a_k [z_k; 0]``. Since ``z x (p - o) = z x p - z x o``, the walk sums ``a_k z_k`` into the
    angular rows and ``-a_k z_k x o_k`` into the linear rows, and adds ``(sum a_k z_k) x p`` once the
    tip ``p`` is known: no scratch array. ``A`` receives, per variable, the origin and axis of the first
    joint it drives.
    """
    m = frames.shape[0] - 1
    n = q.shape[0]
    want_j = J.shape[1] == n
    want_a = A.shape[0] == n
    for v in range(n):
        if not math.isfinite(q[v]):
            return 1
    if want_j:
        for v in range(n):
            for r in range(6):
                J[r, v] = 0.0
    F = _frame_of(frames[0])
    for k in range(m):
        v = np.int64(frames[k, 13])
        a = frames[k, 14]
        revolute = frames[k, 12] == REVOLUTE
        if want_j:
            if revolute:
                cx, cy, cz = _lever(F[2], F[5], F[8], F[9], F[10], F[11])
                J[0, v] -= a * cx
                J[1, v] -= a * cy
                J[2, v] -= a * cz
                J[3, v] += a * F[2]
                J[4, v] += a * F[5]
                J[5, v] += a * F[8]
            else:
                J[0, v] += a * F[2]
                J[1, v] += a * F[5]
                J[2, v] += a * F[8]
        if want_a and frames[k, 15] != 0.0:
            A[v, 0], A[v, 1], A[v, 2] = F[9], F[10], F[11]
            A[v, 3], A[v, 4], A[v, 5] = F[2], F[5], F[8]
        if revolute:
            s, c = sincos(a * q[v])
            F = _turn(F, c, s)
        else:
            F = _slide(F, a * q[v])
        F = _then(F, frames[k + 1])
    _store_pose(F, T)
    if want_j:
        for v in range(n):
            lx, ly, lz = _lever(J[3, v], J[4, v], J[5, v], F[9], F[10], F[11])
            J[0, v] += lx
            J[1, v] += ly
            J[2, v] += lz
    return 0


@nb.njit(cache=True, fastmath=_FASTMATH)
def chain_single(frames: FloatArray, q: FloatArray, T: FloatArray, J: FloatArray, A: FloatArray) -> int:
    """One configuration: see :func:`_chain`."""
    return _chain(frames, q, T, J, A)


# --- a block of configurations ---------------------------------------------------------------------

LANES = 32
"""Configurations advanced together by :func:`_chain_lanes` (a multiple of the widest SIMD width)."""


@nb.njit(cache=True, inline="always")
def _lane(S: FloatArray, b: int) -> tuple:  # type: ignore[type-arg]
    return (S[0, b], S[1, b], S[2, b], S[3, b], S[4, b], S[5, b], S[6, b], S[7, b], S[8, b], S[9, b],
            S[10, b], S[11, b])  # fmt: skip


@nb.njit(cache=True, inline="always")
def _set_lane(S: FloatArray, b: int, F: tuple) -> None:  # type: ignore[type-arg]
    (S[0, b], S[1, b], S[2, b], S[3, b], S[4, b], S[5, b], S[6, b], S[7, b], S[8, b], S[9, b], S[10, b],
     S[11, b]) = F  # fmt: skip


@nb.njit(cache=True, inline="always", fastmath=_FASTMATH)
def _chain_lanes(
    frames: FloatArray, Q: FloatArray, b0: int, m: int, T: FloatArray, J: FloatArray, A: FloatArray,
    S: FloatArray,
) -> None:  # fmt: skip
    """Configurations ``Q[b0 : b0 + m]`` (m <= LANES) walked together: the batch form of :func:`_chain`.

    ``S`` (12 + 2 + 6 n, LANES) is scratch: the current frame of every lane, then cos and sin of the
    joint, then each joint's origin and axis. ``J`` and ``A`` as in :func:`chain_batch`. ``Q`` must
    be finite.
    """
    n = frames.shape[0] - 1
    want_j = J.shape[2] == n
    want_a = A.shape[1] == n
    F0 = _frame_of(frames[0])
    for b in range(m):
        _set_lane(S, b, F0)
    for i in range(n):
        o = 14 + 6 * i
        for k in range(3):
            for b in range(m):
                S[o + k, b] = S[9 + k, b]
                S[o + 3 + k, b] = S[3 * k + 2, b]
        f = frames[i + 1]
        if frames[i, 12] == REVOLUTE:
            big = 0.0
            for b in range(m):
                big = max(big, abs(Q[b0 + b, i]))
            if big <= SINCOS_MAX:
                for b in range(m):
                    S[13, b], S[12, b] = _sincos_reduced(Q[b0 + b, i])
            else:
                for b in range(m):
                    S[13, b], S[12, b] = sincos(Q[b0 + b, i])
            for b in range(m):
                _set_lane(S, b, _then(_turn(_lane(S, b), S[12, b], S[13, b]), f))
        else:
            for b in range(m):
                _set_lane(S, b, _then(_slide(_lane(S, b), Q[b0 + b, i]), f))
    for b in range(m):
        _store_pose(_lane(S, b), T[b0 + b])
    if want_a:
        for b in range(m):
            Ab = A[b0 + b]
            for i in range(n):
                for k in range(6):
                    Ab[i, k] = S[14 + 6 * i + k, b]
    if want_j:
        for i in range(n):
            o = 14 + 6 * i
            if frames[i, 12] == REVOLUTE:
                for b in range(m):
                    Jb = J[b0 + b]
                    Jb[0, i], Jb[1, i], Jb[2, i] = _lever(
                        S[o + 3, b], S[o + 4, b], S[o + 5, b],
                        S[9, b] - S[o, b], S[10, b] - S[o + 1, b], S[11, b] - S[o + 2, b],
                    )  # fmt: skip
                    Jb[3, i], Jb[4, i], Jb[5, i] = S[o + 3, b], S[o + 4, b], S[o + 5, b]
            else:
                for b in range(m):
                    Jb = J[b0 + b]
                    Jb[0, i], Jb[1, i], Jb[2, i] = S[o + 3, b], S[o + 4, b], S[o + 5, b]
                    Jb[3, i], Jb[4, i], Jb[5, i] = 0.0, 0.0, 0.0


@nb.njit(cache=True, parallel=True)
def _batch_coupled(frames: FloatArray, Q: FloatArray, T: FloatArray, J: FloatArray, A: FloatArray) -> None:
    """:func:`chain_batch` for a chain with mimic joints: :func:`_chain_coupled` per configuration."""
    last_j = J.shape[0] - 1  # 0 for a placeholder
    last_a = A.shape[0] - 1
    for b in nb.prange(Q.shape[0]):
        i = np.int64(b)
        _chain_coupled(frames, Q[i], T[i], J[min(i, last_j)], A[min(i, last_a)])


# Without "reassoc": numba optimises a parallel kernel compiled in this process otherwise than the
# same kernel loaded from its cache, and with reassociation allowed the two gave different results
# (17,572 of 48,000 entries of an xArm7 batch, in the last bits; the chain walk of one configuration
# agreed). Without it the batch is the same bit for bit either way, and equals the walk of one
# configuration on the machine these figures come from; its speed is the same.
@nb.njit(cache=True, parallel=True, fastmath=_FASTMATH - {"reassoc"})
def chain_batch(frames: FloatArray, Q: FloatArray, T: FloatArray, J: FloatArray, A: FloatArray) -> None:
    """A batch: ``Q`` (N, n), ``T`` (N, 4, 4), ``J`` (N, 6, n) and ``A`` (N, n, 6).

    Pass ``J`` of shape (1, 6, 0) or ``A`` of shape (1, 0, 6) to skip them. ``Q`` must be finite (the
    caller checks it in one vectorised call). Blocks of :data:`LANES` configurations run in parallel.
    """
    n = frames.shape[0] - 1
    N = Q.shape[0]
    if frames[n, 12] != PLAIN:  # mimic joints: one configuration at a time
        _batch_coupled(frames, Q, T, J, A)
        return
    for blk in nb.prange((N + LANES - 1) // LANES):
        S = np.empty((14 + 6 * n, LANES))
        b0 = blk * LANES
        _chain_lanes(frames, Q, b0, min(LANES, N - b0), T, J, A, S)
