r"""Position IK: iterate the WDLS step to convergence, with joint limits and random restarts.

One compiled kernel, :func:`_solve_one`, solves one target; :func:`ik` calls it once,
:func:`ik_batch` calls it for every target of a batch in a parallel ``numba.prange`` loop, and
:mod:`robustik.distributed` runs :func:`ik_batch` on chunks of a batch on a Dask cluster. There is no
second copy of the equations.

The iteration (one target)
    1. Forward kinematics and the 6 x n geometric Jacobian in one pass (the compiled chain kernel of
       :mod:`robustik.model.kinematics`), and the pose error
       :math:`e = [p^* - p;\ \log(R^* R^T)]`, position rows first (:func:`robustik.spatial.pose_error`).
    2. Converged when :math:`\|e_p\| \le` ``tol_pos`` [m] and :math:`\|e_r\| \le` ``tol_rot`` [rad].
    3. Joint weights (the paper's limit weighting (24)-(26) with a region of zero width): a joint
       that sits at a limit while the descent direction :math:`g = J^T W_x^2 e` pushes it outward
       gets the weight ``limit_weight`` (the paper's :math:`w_{q0l}`); every other joint has weight 1.
    4. Damping that follows the error, as in Chan and Lawrence's (21) and Sugihara's
       Levenberg-Marquardt method: :math:`\alpha = \lambda E + \alpha_0` with
       :math:`E = \tfrac12 e^T W_x^2 e`, ``damping_gain`` :math:`\lambda` and ``damping_floor``
       :math:`\alpha_0`. Far from the target the step is short and safe; near it :math:`\alpha \to
       \alpha_0` and the step becomes Gauss-Newton, which converges quadratically.
    5. The step :math:`\delta q` of the paper's (17) by :func:`robustik.wdls.wdls_into` (Cholesky of
       the 6 x 6 :math:`J_w J_w^T + \alpha I`), scaled uniformly so that no joint moves more than
       ``max_step`` [rad or m], then :math:`q \leftarrow \operatorname{clip}(q + \delta q,
       q_{lo}, q_{hi})`: a configuration outside the limits is never formed, let alone returned.
    6. Restart from a random configuration within the limits when the attempt stalls (:math:`E` has
       not fallen by the factor ``stall_factor`` over the last ``stall_window`` iterations) or after
       ``attempt_iters`` iterations.

    The solve stops at the tolerance, after ``max_iter`` iterations in all (restarts included), or
    when ``timeout`` [s] has passed (a monotonic clock read every 4 iterations from compiled code).
    On failure it returns the configuration of smallest :math:`E` it met (within the limits).

Secondary criterion (redundant arms)
    With ``secondary="q0"`` or ``"mid"`` the solve goes on after it has met the tolerance: a step of
    the general solution (18), :math:`\delta q = W_q J_w^T y + v` with
    :math:`v = k (q_{ref} - q)` (``secondary_gain`` k), moves the arm towards :math:`q_{ref}`
    (``q0`` or the middle of the joint ranges) mostly within the null space of J; plain steps then
    bring the error back within the tolerance. The configuration of smallest
    :math:`\|q - q_{ref}\|` that meets the tolerance is returned, so the secondary criterion never
    costs a solution.

Random streams
    Every random configuration of target ``i`` comes from a SplitMix64 stream seeded with
    ``(seed, i)``, with ``i`` the target's index in the whole batch (``first_index`` + its row), so a
    batch gives the same answers whether it is solved in one call, in chunks, on several threads or
    on a cluster. A ``timeout`` that fires makes a result depend on the machine's speed; without one
    (the default) the results are a function of the inputs and the seed alone.
"""

from __future__ import annotations

import math
import sys
import time
import weakref
from dataclasses import dataclass, field
from typing import Literal

import numba as nb
import numpy as np
import numpy.typing as npt
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from robustik.errors import InvalidInput, InvalidParameter
from robustik.model import Robot
from robustik.model.kinematics import _chain
from robustik.spatial import (
    POSE_OK,
    ROTATION_TOL,
    FloatArray,
    check_pose_code,
    pose_error_into,
    validate_pose,
)
from robustik.wdls import wdls_into, wdls_work_size

__all__ = [
    "REASONS",
    "IKBatchResult",
    "IKResult",
    "IKSettings",
    "Secondary",
    "ik",
    "ik_batch",
]

Secondary = Literal["none", "q0", "mid"]
Reason = Literal["converged", "max_iter", "timeout"]

REASONS: tuple[Reason, ...] = ("converged", "max_iter", "timeout")
"""Why a solve stopped, indexed by the codes of :attr:`IKBatchResult.reason_code`."""

_CONVERGED, _MAX_ITER, _TIMEOUT = 0, 1, 2

# Layout of the float and int parameter vectors handed to the kernel.
_F_TOL_POS, _F_TOL_ROT, _F_LAMBDA, _F_FLOOR, _F_WLOCK, _F_STALL = 0, 1, 2, 3, 4, 5
_F_GAIN, _F_TIMEOUT_NS, _F_WX_POS, _F_WX_ROT, _F_MAX_STEP, _F_SEC_IMPROVE = 6, 7, 8, 9, 10, 11
_NF = 12
_I_MAX_ITER, _I_STALL_WINDOW, _I_ATTEMPT, _I_SEC_ITERS, _I_SEC_CORRECT = 0, 1, 2, 3, 4
_NI = 5
# Layout of the per-target information the kernel writes.
_INFO_POS, _INFO_ROT, _INFO_ITER, _INFO_RESTARTS, _INFO_REASON = 0, 1, 2, 3, 4
_NINFO = 5

# --- a monotonic clock and a counter-based random stream, both callable from compiled code -----------

_CLOCK_ID = getattr(time, "CLOCK_MONOTONIC", 1)
# The clock's C calls: clock_gettime(CLOCK_MONOTONIC) on POSIX systems; on Windows, which has no
# clock_gettime, QueryPerformanceCounter and QueryPerformanceFrequency (monotonic, < 1 us), whose
# addresses are registered with LLVM so that compiled code (and a cached kernel) can call them.
_CLOCK: Literal["posix", "qpc"] = "qpc" if sys.platform == "win32" else "posix"
_QPC_NAMES = ("QueryPerformanceCounter", "QueryPerformanceFrequency")
if _CLOCK == "qpc":  # pragma: no cover - Windows
    import ctypes

    from llvmlite import binding as _llvm

    _kernel32 = ctypes.WinDLL("kernel32")  # type: ignore[attr-defined]
    for _name in _QPC_NAMES:
        _llvm.add_symbol(_name, ctypes.cast(getattr(_kernel32, _name), ctypes.c_void_p).value)


@intrinsic
def _monotonic_ns(typingctx):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Nanoseconds of a monotonic clock (any epoch): see ``_CLOCK``."""
    sig = types.int64()

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        i32, i64 = ir.IntType(32), ir.IntType(64)
        billion = ir.Constant(i64, 1_000_000_000)
        zero = ir.Constant(i32, 0)
        if _CLOCK == "qpc":
            fnty = ir.FunctionType(i32, [i64.as_pointer()])  # BOOL (LARGE_INTEGER *)
            counter, frequency = (
                cgutils.get_or_insert_function(builder.module, fnty, name)  # type: ignore[no-untyped-call]
                for name in _QPC_NAMES
            )
            count = cgutils.alloca_once(builder, i64)  # type: ignore[no-untyped-call]
            per_s = cgutils.alloca_once(builder, i64)  # type: ignore[no-untyped-call]
            builder.call(counter, [count])
            builder.call(frequency, [per_s])
            c, f = builder.load(count), builder.load(per_s)
            # c / f seconds, split so that c * 1e9 never overflows: whole seconds, then the rest.
            whole = builder.mul(builder.sdiv(c, f), billion)
            return builder.add(whole, builder.sdiv(builder.mul(builder.srem(c, f), billion), f))
        timespec = ir.LiteralStructType([i64, i64])  # time_t and long: 64-bit on LP64 systems
        fnty = ir.FunctionType(i32, [i32, timespec.as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "clock_gettime")  # type: ignore[no-untyped-call]
        ts = cgutils.alloca_once(builder, timespec)  # type: ignore[no-untyped-call]
        builder.call(fn, [ir.Constant(i32, _CLOCK_ID), ts])
        sec = builder.load(builder.gep(ts, [zero, zero]))
        nsec = builder.load(builder.gep(ts, [zero, ir.Constant(i32, 1)]))
        return builder.add(builder.mul(sec, billion), nsec)

    return sig, codegen


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


@nb.njit(cache=True, inline="always")
def _mix64(z: np.uint64) -> np.uint64:
    """The SplitMix64 finaliser (a bijection of 64-bit integers with good avalanche)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))  # type: ignore[no-any-return]


@nb.njit(cache=True, inline="always")
def _stream_start(seed: np.uint64, index: np.uint64) -> np.uint64:
    """The start of target ``index``'s stream for ``seed``."""
    return _mix64(_mix64(seed) + (index + np.uint64(1)) * _GOLDEN)


@nb.njit(cache=True, inline="always")
def _uniform(state: npt.NDArray[np.uint64]) -> float:
    """Next double in [0, 1) of the SplitMix64 stream whose state is ``state[0]``."""
    state[0] += _GOLDEN
    return float(_mix64(state[0]) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


# --- the compiled solver ---------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def _random_q(lo: FloatArray, hi: FloatArray, state: npt.NDArray[np.uint64], q: FloatArray) -> None:
    for i in range(q.shape[0]):
        q[i] = lo[i] + (hi[i] - lo[i]) * _uniform(state)


@nb.njit(cache=True)
def _solve_one(
    frames: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    sample_lo: FloatArray,
    sample_hi: FloatArray,
    Tt: FloatArray,
    q_start: FloatArray,
    use_start: bool,
    q_ref: FloatArray,
    use_ref: bool,
    fp: FloatArray,
    ip: npt.NDArray[np.int64],
    stream: np.uint64,
    q_out: FloatArray,
    info: FloatArray,
) -> None:
    """Solve one target ``Tt`` (4, 4); write the answer into ``q_out`` (n,) and ``info`` (5,).

    ``info`` receives ``(pos_error, rot_error, iterations, restarts, reason)``; the errors are those
    of ``q_out`` itself. ``fp`` and ``ip`` hold the parameters (layout ``_F_*`` and ``_I_*``);
    ``stream`` starts the target's random stream. See the module docstring for the algorithm.
    """
    n = lower.shape[0]  # the chain's variables (fewer than its joints with mimic joints)
    tol_pos = fp[_F_TOL_POS]
    tol_rot = fp[_F_TOL_ROT]
    lam = fp[_F_LAMBDA]
    floor = fp[_F_FLOOR]
    wlock = fp[_F_WLOCK]
    stall_factor = fp[_F_STALL]
    gain = fp[_F_GAIN]
    timeout_ns = fp[_F_TIMEOUT_NS]
    max_step = fp[_F_MAX_STEP]
    sec_improve = fp[_F_SEC_IMPROVE]
    max_iter = ip[_I_MAX_ITER]
    stall_window = ip[_I_STALL_WINDOW]
    attempt_max = ip[_I_ATTEMPT]
    sec_iters = ip[_I_SEC_ITERS]
    sec_correct = ip[_I_SEC_CORRECT]

    T = np.empty((4, 4))
    J = np.empty((6, n))
    no_a = np.empty((0, 6))
    e = np.empty(6)
    wx = np.empty(6)
    wx2 = np.empty(6)
    for r in range(3):
        wx[r] = fp[_F_WX_POS]
        wx[r + 3] = fp[_F_WX_ROT]
    for r in range(6):
        wx2[r] = wx[r] * wx[r]
    wq = np.ones(n)
    dq = np.empty(n)
    v = np.zeros(n)
    work = np.empty(wdls_work_size(6, n))
    q = np.empty(n)
    q_best = np.empty(n)
    q_sol = np.empty(n)
    state = np.empty(1, dtype=np.uint64)
    state[0] = stream

    t0 = _monotonic_ns() if timeout_ns > 0.0 else 0  # type: ignore[call-arg]
    if use_start:
        for i in range(n):
            q[i] = min(upper[i], max(lower[i], q_start[i]))
    else:
        _random_q(sample_lo, sample_hi, state, q)

    best_E = np.inf
    best_pos = np.inf
    best_rot = np.inf
    sol_pos = np.inf
    sol_rot = np.inf
    sol_cost = np.inf
    have_sol = False
    reason = _MAX_ITER
    restarts = 0
    attempt_it = 0
    window_E = np.inf
    attempt_E = np.inf
    # phase 0: solving; 1: a null-space step of (18) is next; 2: correcting after it.
    phase = 0
    sec_done = 0
    correct_it = 0
    it = 0
    while it < max_iter:
        if timeout_ns > 0.0 and (it & 3) == 0 and it > 0 and _monotonic_ns() - t0 > timeout_ns:  # type: ignore[call-arg]
            reason = _TIMEOUT
            break
        it += 1
        _chain(frames, q, T, J, no_a)
        pose_error_into(Tt, T, e)
        pos = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        rot = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
        E = 0.0
        for r in range(6):
            E += wx2[r] * e[r] * e[r]
        E *= 0.5
        if E < best_E:
            best_E = E
            best_pos = pos
            best_rot = rot
            q_best[:] = q
        within = pos <= tol_pos and rot <= tol_rot

        if phase == 0:
            if within:
                have_sol = True
                sol_pos = pos
                sol_rot = rot
                q_sol[:] = q
                if not use_ref or sec_iters == 0:
                    reason = _CONVERGED
                    break
                sol_cost = 0.0
                for i in range(n):
                    sol_cost += (q[i] - q_ref[i]) ** 2
                phase = 1
            else:
                # Stall test on the attempt's best E, so that an oscillating but converging
                # attempt (near a singularity) is kept.
                attempt_it += 1
                attempt_E = min(attempt_E, E)
                restart = attempt_it > attempt_max
                if attempt_it == 1:
                    window_E = E
                elif not restart and attempt_it % stall_window == 1 % stall_window:
                    restart = attempt_E > stall_factor * window_E
                    window_E = attempt_E
                if restart:
                    restarts += 1
                    attempt_it = 0
                    attempt_E = np.inf
                    _random_q(sample_lo, sample_hi, state, q)
                    continue
        elif phase == 2:
            if within:
                cost = 0.0
                for i in range(n):
                    cost += (q[i] - q_ref[i]) ** 2
                if cost < sol_cost * (1.0 - sec_improve):
                    sol_cost = cost
                    sol_pos = pos
                    sol_rot = rot
                    q_sol[:] = q
                    phase = 1
                else:
                    reason = _CONVERGED
                    break
            else:
                correct_it += 1
                if correct_it > sec_correct:
                    reason = _CONVERGED
                    break
        if phase == 1:
            if sec_done >= sec_iters:
                reason = _CONVERGED
                break
            sec_done += 1
            correct_it = 0
            phase = 2
            use_v = True
        else:
            use_v = False

        # Joint weights: hold a joint that sits at a limit while descent pushes it outward.
        for i in range(n):
            g = 0.0
            for r in range(6):
                g += J[r, i] * wx2[r] * e[r]
            wq[i] = 1.0
            if (q[i] <= lower[i] and g < 0.0) or (q[i] >= upper[i] and g > 0.0):
                wq[i] = wlock
            if use_v:
                v[i] = gain * (q_ref[i] - q[i]) if wq[i] == 1.0 else 0.0
        code = wdls_into(J, e, wx, wq, lam * E + floor, v, use_v, dq, work)
        if code < 0:  # cannot happen with finite inputs and damping > 0; treat as a stall
            attempt_it = attempt_max
            continue
        big = 0.0
        for i in range(n):
            big = max(big, abs(dq[i]))
        scale = max_step / big if big > max_step else 1.0
        for i in range(n):
            q[i] = min(upper[i], max(lower[i], q[i] + scale * dq[i]))

    if have_sol:
        reason = _CONVERGED
        q_out[:] = q_sol
        info[_INFO_POS] = sol_pos
        info[_INFO_ROT] = sol_rot
    else:
        q_out[:] = q_best
        info[_INFO_POS] = best_pos
        info[_INFO_ROT] = best_rot
    info[_INFO_ITER] = it
    info[_INFO_RESTARTS] = restarts
    info[_INFO_REASON] = reason


@nb.njit(cache=True, nogil=True)
def _ik_single(
    frames: FloatArray,
    limits: FloatArray,
    Tt: FloatArray,
    q_start: FloatArray,
    use_start: bool,
    q_ref: FloatArray,
    use_ref: bool,
    fp: FloatArray,
    ip: npt.NDArray[np.int64],
    seed: np.uint64,
    q_out: FloatArray,
    info: FloatArray,
) -> int:
    """Check the inputs and solve by :func:`_solve_one`: 0, or 1 for a bad pose, 2 for a non-finite q0.

    ``limits`` (4, n) stacks lower, upper, and the sampling bounds of random configurations.
    """
    if check_pose_code(Tt, ROTATION_TOL) != POSE_OK:
        return 1
    if use_start:
        for i in range(q_start.shape[0]):
            if not math.isfinite(q_start[i]):
                return 2
    _solve_one(
        frames,
        limits[0],
        limits[1],
        limits[2],
        limits[3],
        Tt,
        q_start,
        use_start,
        q_ref,
        use_ref,
        fp,
        ip,
        _stream_start(seed, np.uint64(0)),
        q_out,
        info,
    )
    return 0


@nb.njit(cache=True, inline="always")
def _batch_item(
    b: int,
    frames: FloatArray,
    limits: FloatArray,
    Tt: FloatArray,
    Q0: FloatArray,
    use_start: bool,
    Qref: FloatArray,
    use_ref: bool,
    fp: FloatArray,
    ip: npt.NDArray[np.int64],
    seed: np.uint64,
    first: int,
    Qout: FloatArray,
    info: FloatArray,
) -> None:
    # Q0 and Qref have N rows, or one row shared by every target.
    _solve_one(
        frames,
        limits[0],
        limits[1],
        limits[2],
        limits[3],
        Tt[b],
        Q0[b] if Q0.shape[0] > 1 else Q0[0],
        use_start,
        Qref[b] if Qref.shape[0] > 1 else Qref[0],
        use_ref,
        fp,
        ip,
        _stream_start(seed, np.uint64(first + b)),
        Qout[b],
        info[b],
    )


@nb.njit(cache=True, parallel=True, nogil=True)
def _ik_batch_parallel(
    frames: FloatArray,
    limits: FloatArray,
    Tt: FloatArray,
    Q0: FloatArray,
    use_start: bool,
    Qref: FloatArray,
    use_ref: bool,
    fp: FloatArray,
    ip: npt.NDArray[np.int64],
    seed: np.uint64,
    first: int,
    Qout: FloatArray,
    info: FloatArray,
) -> None:
    """Every target of ``Tt`` (N, 4, 4) by :func:`_solve_one`, in parallel (targets already checked)."""
    for b in nb.prange(Tt.shape[0]):
        _batch_item(b, frames, limits, Tt, Q0, use_start, Qref, use_ref, fp, ip, seed, first, Qout, info)


@nb.njit(cache=True, nogil=True)
def _ik_batch_serial(
    frames: FloatArray,
    limits: FloatArray,
    Tt: FloatArray,
    Q0: FloatArray,
    use_start: bool,
    Qref: FloatArray,
    use_ref: bool,
    fp: FloatArray,
    ip: npt.NDArray[np.int64],
    seed: np.uint64,
    first: int,
    Qout: FloatArray,
    info: FloatArray,
) -> None:
    """:func:`_ik_batch_parallel` on the calling thread alone (for callers that parallelise above)."""
    for b in range(Tt.shape[0]):
        _batch_item(b, frames, limits, Tt, Q0, use_start, Qref, use_ref, fp, ip, seed, first, Qout, info)


@nb.njit(cache=True, parallel=True)
def _first_bad_pose(Tt: FloatArray, tol: float) -> int:
    """Index of the first target of (N, 4, 4) that is not a rigid transform, or -1."""
    N = Tt.shape[0]
    bad = np.zeros(N, dtype=np.bool_)
    for b in nb.prange(N):
        bad[b] = check_pose_code(Tt[b], tol) != POSE_OK
    for b in range(N):
        if bad[b]:
            return b
    return -1


# --- Python API ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class IKSettings:
    r"""Tuning of the position-IK iteration; the defaults were measured on the Panda, UR5 and Puma 560.

    Attributes:
        damping_gain: :math:`\lambda` of the damping :math:`\alpha = \lambda E + \alpha_0`
            (:math:`E = \frac12 e^T W_x^2 e`, so :math:`\lambda` has units 1 / m² for the position
            part when ``task_weights="unit"``) [dimensionless with the paper's weights].
        damping_floor: :math:`\alpha_0` > 0, the damping at zero error [m² per rad² of joint motion].
        limit_weight: Joint weight (the paper's :math:`w_{q0l}`) of a joint held at a limit, in [0, 1].
        task_weights: ``"unit"`` (Wx = I) or ``"paper"`` (equation (30): the position rows weighted by
            NORM = pi / reach).
        max_step: Largest joint motion of one step [rad or m]; a longer step is scaled down whole.
        stall_window: Iterations over which the error must fall by ``stall_factor``.
        stall_factor: An attempt whose E has not fallen below ``stall_factor`` times its value
            ``stall_window`` iterations before is abandoned for a random restart; in (0, 1].
        attempt_iters: Iterations of one attempt before a restart, however it progresses.
        secondary_gain: k of the secondary criterion's :math:`v = k (q_{ref} - q)`, in (0, 1].
        secondary_iters: Null-space steps of (18) after the tolerance is met.
        secondary_correct: Plain steps allowed to bring the error back within tolerance after each.
        secondary_improve: Stop the secondary criterion when a null-space step reduces
            :math:`\|q - q_{ref}\|^2` by less than this fraction.
    """

    damping_gain: float = 0.1
    damping_floor: float = 1e-9
    limit_weight: float = 0.0
    task_weights: Literal["unit", "paper"] = "paper"
    max_step: float = 1.0
    stall_window: int = 3
    stall_factor: float = 0.5
    attempt_iters: int = 60
    secondary_gain: float = 0.5
    secondary_iters: int = 50
    secondary_correct: int = 8
    secondary_improve: float = 1e-3

    def __post_init__(self) -> None:
        def check(ok: bool, what: str) -> None:
            if not ok:
                raise InvalidParameter(what)

        check(math.isfinite(self.damping_gain) and self.damping_gain >= 0, "damping_gain must be >= 0")
        check(
            math.isfinite(self.damping_floor) and self.damping_floor > 0,
            f"damping_floor must be finite and > 0, got {self.damping_floor}",
        )
        check(0.0 <= self.limit_weight <= 1.0, f"limit_weight must be in [0, 1], got {self.limit_weight}")
        check(
            self.task_weights in ("unit", "paper"),
            f"task_weights must be 'unit' or 'paper', got {self.task_weights!r}",
        )
        check(math.isfinite(self.max_step) and self.max_step > 0, "max_step must be finite and > 0")
        check(self.stall_window >= 1, "stall_window must be >= 1")
        check(0.0 < self.stall_factor <= 1.0, "stall_factor must be in (0, 1]")
        check(self.attempt_iters >= 1, "attempt_iters must be >= 1")
        check(0.0 < self.secondary_gain <= 1.0, "secondary_gain must be in (0, 1]")
        check(self.secondary_iters >= 0, "secondary_iters must be >= 0")
        check(self.secondary_correct >= 1, "secondary_correct must be >= 1")
        check(0.0 <= self.secondary_improve < 1.0, "secondary_improve must be in [0, 1)")


@dataclass(frozen=True)
class IKResult:
    """The answer of :func:`ik`.

    Attributes:
        q: (n,) joint positions [rad or m], always within the limits.
        success: True exactly when the pose of ``q`` is within ``tol_pos`` and ``tol_rot``.
        iterations: WDLS iterations spent, restarts and the secondary criterion included.
        restarts: Random restarts made.
        pos_error: Distance [m] between the tip position at ``q`` and the target's.
        rot_error: Angle [rad] of the rotation from the tip orientation at ``q`` to the target's.
        reason: ``"converged"``, ``"max_iter"`` or ``"timeout"``.
    """

    q: FloatArray
    success: bool
    iterations: int
    restarts: int
    pos_error: float
    rot_error: float
    reason: Reason


@dataclass(frozen=True)
class IKBatchResult:
    """The answer of :func:`ik_batch`: row i answers target i.

    Attributes:
        q: (N, n) joint positions, within the limits.
        success: (N,) bool, True where the pose of ``q[i]`` is within tolerance.
        pos_error: (N,) [m].
        rot_error: (N,) [rad].
        iterations: (N,) int.
        restarts: (N,) int.
        reason_code: (N,) int, an index into :data:`REASONS`.
    """

    q: FloatArray
    success: npt.NDArray[np.bool_]
    pos_error: FloatArray
    rot_error: FloatArray
    iterations: npt.NDArray[np.int64]
    restarts: npt.NDArray[np.int64]
    reason_code: npt.NDArray[np.int64] = field(repr=False)

    @property
    def errors(self) -> FloatArray:
        """(N, 2): ``pos_error`` [m] and ``rot_error`` [rad] side by side."""
        return np.stack([self.pos_error, self.rot_error], axis=1)

    @property
    def reasons(self) -> list[Reason]:
        """Why each solve stopped (see :data:`REASONS`)."""
        return [REASONS[int(c)] for c in self.reason_code]

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def __getitem__(self, i: int) -> IKResult:
        """Target ``i``'s answer as an :class:`IKResult`."""
        return IKResult(
            q=self.q[i].copy(),
            success=bool(self.success[i]),
            iterations=int(self.iterations[i]),
            restarts=int(self.restarts[i]),
            pos_error=float(self.pos_error[i]),
            rot_error=float(self.rot_error[i]),
            reason=REASONS[int(self.reason_code[i])],
        )

    @staticmethod
    def concatenate(parts: list[IKBatchResult]) -> IKBatchResult:
        """The results of consecutive chunks of a batch as one result, in order."""
        if not parts:
            raise InvalidInput("no results to concatenate")
        return IKBatchResult(
            q=np.concatenate([p.q for p in parts]),
            success=np.concatenate([p.success for p in parts]),
            pos_error=np.concatenate([p.pos_error for p in parts]),
            rot_error=np.concatenate([p.rot_error for p in parts]),
            iterations=np.concatenate([p.iterations for p in parts]),
            restarts=np.concatenate([p.restarts for p in parts]),
            reason_code=np.concatenate([p.reason_code for p in parts]),
        )


_DEFAULT_SETTINGS = IKSettings()
_U64_MASK = (1 << 64) - 1


def _seed_u64(seed: int | None) -> np.uint64:
    if seed is None:
        entropy = int(np.random.SeedSequence().entropy)  # type: ignore[arg-type]
        return np.uint64(entropy & _U64_MASK)  # type: ignore[no-any-return]
    if isinstance(seed, (bool, float)) or not isinstance(seed, (int, np.integer)):
        raise InvalidParameter(f"seed must be an int or None, got {seed!r}")
    return np.uint64(int(seed) & _U64_MASK)  # type: ignore[no-any-return]


_PARAMETER_CACHE: dict[tuple[object, ...], tuple[FloatArray, npt.NDArray[np.int64]]] = {}


def _parameters(
    robot: Robot,
    tol_pos: float,
    tol_rot: float,
    max_iter: int,
    timeout: float | None,
    settings: IKSettings,
) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """:func:`_pack_parameters`, memoised (a single solve is a few µs, so this matters)."""
    plain = (
        type(tol_pos) is float
        and type(tol_rot) is float
        and type(max_iter) is int
        and (timeout is None or type(timeout) is float)
        and type(settings) is IKSettings
    )
    if not plain:  # the validation says what is wrong, or converts (no caching of odd types)
        return _pack_parameters(robot, tol_pos, tol_rot, max_iter, timeout, settings)
    key = (robot.reach, tol_pos, tol_rot, max_iter, timeout, settings)
    cached = _PARAMETER_CACHE.get(key)
    if cached is None:
        cached = _pack_parameters(robot, tol_pos, tol_rot, max_iter, timeout, settings)
        if len(_PARAMETER_CACHE) > 256:
            _PARAMETER_CACHE.clear()
        _PARAMETER_CACHE[key] = cached
    return cached


def _pack_parameters(
    robot: Robot,
    tol_pos: float,
    tol_rot: float,
    max_iter: int,
    timeout: float | None,
    settings: IKSettings,
) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """Validate the run parameters and pack them for the kernel."""
    for name, tol in (("tol_pos", tol_pos), ("tol_rot", tol_rot)):
        if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
            raise InvalidParameter(f"{name} must be a finite number > 0, got {tol!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise InvalidParameter(f"max_iter must be an int >= 1, got {max_iter!r}")
    if timeout is not None and not (
        isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0
    ):
        raise InvalidParameter(f"timeout must be None or a finite number of seconds > 0, got {timeout!r}")
    if not isinstance(settings, IKSettings):
        raise InvalidParameter(f"settings must be an IKSettings, got {type(settings).__name__}")
    fp = np.empty(_NF)
    fp[_F_TOL_POS] = tol_pos
    fp[_F_TOL_ROT] = tol_rot
    fp[_F_LAMBDA] = settings.damping_gain
    fp[_F_FLOOR] = settings.damping_floor
    fp[_F_WLOCK] = settings.limit_weight
    fp[_F_STALL] = settings.stall_factor
    fp[_F_GAIN] = settings.secondary_gain
    fp[_F_TIMEOUT_NS] = 0.0 if timeout is None else max(1.0, timeout * 1e9)
    fp[_F_WX_POS] = math.pi / robot.reach if settings.task_weights == "paper" and robot.reach > 0 else 1.0
    fp[_F_WX_ROT] = 1.0
    fp[_F_MAX_STEP] = settings.max_step
    fp[_F_SEC_IMPROVE] = settings.secondary_improve
    ip = np.empty(_NI, dtype=np.int64)
    ip[_I_MAX_ITER] = int(max_iter)
    ip[_I_STALL_WINDOW] = settings.stall_window
    ip[_I_ATTEMPT] = settings.attempt_iters
    ip[_I_SEC_ITERS] = settings.secondary_iters
    ip[_I_SEC_CORRECT] = settings.secondary_correct
    fp.setflags(write=False)
    ip.setflags(write=False)
    return fp, ip


_LIMITS: weakref.WeakKeyDictionary[Robot, FloatArray] = weakref.WeakKeyDictionary()


def _limits(robot: Robot) -> FloatArray:
    """(4, n): lower, upper, and the bounds random configurations are drawn in (±pi if unlimited)."""
    try:
        cached = _LIMITS.get(robot)
    except TypeError:  # a robot that cannot be a weak key: no caching
        cached = None
    if cached is None:
        lo = np.where(np.isfinite(robot.lower), robot.lower, -math.pi)
        hi = np.where(np.isfinite(robot.upper), robot.upper, math.pi)
        cached = np.ascontiguousarray(np.stack([robot.lower, robot.upper, lo, hi]))
        cached.setflags(write=False)
        try:
            _LIMITS[robot] = cached
        except TypeError:
            pass
    return cached


def _joint_rows(robot: Robot, q: npt.ArrayLike | None, name: str, N: int | None) -> FloatArray | None:
    """``q`` as (n,) (single) or (N or 1, n) (batch) finite float64, or None."""
    if q is None:
        return None
    try:
        qa = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be numeric: {exc}") from None
    n = robot.n
    if N is None:
        if qa.shape != (n,):
            raise InvalidInput(f"{name} must have shape ({n},) for {robot.name}, got {qa.shape}")
    else:
        if qa.shape == (n,):
            qa = qa[None, :]
        if qa.ndim != 2 or qa.shape[1] != n or qa.shape[0] not in (1, N):
            raise InvalidInput(f"{name} must have shape ({n},) or ({N}, {n}), got {qa.shape}")
    if not np.all(np.isfinite(qa)):
        raise InvalidInput(f"{name} contains NaN or inf")
    return np.ascontiguousarray(qa)


def _reference(
    robot: Robot, secondary: Secondary, q0: FloatArray | None, batch: bool
) -> tuple[FloatArray, bool]:
    if secondary == "none":
        return (np.zeros((1, robot.n)) if batch else np.zeros(robot.n)), False
    if secondary == "q0":
        if q0 is None:
            raise InvalidParameter('secondary="q0" needs q0')
        ref = np.clip(q0, robot.lower, robot.upper)
        return np.ascontiguousarray(ref), True
    if secondary == "mid":
        mid = robot.mid_q()
        return (mid[None, :] if batch else mid), True
    raise InvalidParameter(f"secondary must be 'none', 'q0' or 'mid', got {secondary!r}")


def ik(
    robot: Robot,
    target: npt.ArrayLike,
    q0: npt.ArrayLike | None = None,
    *,
    tol_pos: float = 1e-5,
    tol_rot: float = 1e-5,
    max_iter: int = 2000,
    timeout: float | None = None,
    seed: int | None = None,
    secondary: Secondary = "none",
    settings: IKSettings = _DEFAULT_SETTINGS,
) -> IKResult:
    """Joint positions that put the tip at ``target``, by iterated WDLS with limits and restarts.

    See the module docstring for the algorithm. Never raises for a target that cannot be reached:
    the result then has ``success=False`` and the best configuration found.

    Args:
        robot: The chain.
        target: (4, 4) homogeneous pose of the tip in the base frame [m].
        q0: (n,) first guess [rad or m], clipped into the limits; ``None`` starts from a random
            configuration within the limits.
        tol_pos: Position tolerance [m], > 0.
        tol_rot: Orientation tolerance [rad], > 0.
        max_iter: Iterations in all, restarts included.
        timeout: Time budget [s], or ``None`` for none (then the result is a function of the inputs
            and ``seed`` alone).
        seed: Seed of the random restarts; ``None`` for fresh entropy. The same seed gives the same
            answer as target 0 of :func:`ik_batch`.
        secondary: A secondary criterion through the null space, for redundant arms: ``"q0"`` stay
            near ``q0``, ``"mid"`` near the middle of the joint ranges, ``"none"``.
        settings: Tuning of the iteration (:class:`IKSettings`).

    Returns:
        :class:`IKResult`.

    Raises:
        InvalidInput: a target that is not a (4, 4) rigid transform (NaN or inf, a rotation block
            that is not a rotation, a wrong bottom row or shape), or a bad ``q0``.
        InvalidParameter: a tolerance, ``max_iter``, ``timeout``, ``seed``, ``secondary`` or
            ``settings`` out of its domain.
    """
    fp, ip = _parameters(robot, tol_pos, tol_rot, max_iter, timeout, settings)
    if type(target) is np.ndarray and target.dtype == np.float64 and target.shape == (4, 4):
        Tt = target if target.flags.c_contiguous else np.ascontiguousarray(target)
    else:
        Tt = np.ascontiguousarray(validate_pose(target, "target"))
    if type(q0) is np.ndarray and q0.dtype == np.float64 and q0.shape == (robot.n,):
        q_start: FloatArray | None = q0  # finiteness is checked by the kernel
    else:
        q_start = _joint_rows(robot, q0, "q0", None)
    q_ref, use_ref = _reference(robot, secondary, q_start, batch=False)
    q = np.empty(robot.n)
    info = np.empty(_NINFO)
    code = _ik_single(
        robot._frames,
        _limits(robot),
        Tt,
        q_ref if q_start is None else q_start,
        q_start is not None,
        q_ref,
        use_ref,
        fp,
        ip,
        _seed_u64(seed),
        q,
        info,
    )
    if code == 1:
        validate_pose(Tt, "target")  # raises with the reason
        raise InvalidInput("target is not a rigid transform")  # pragma: no cover
    if code == 2:
        raise InvalidInput("q0 contains NaN or inf")
    pos, rot, iterations, restarts, reason_code = info.tolist()
    reason = REASONS[int(reason_code)]
    return IKResult(
        q=q,
        success=reason == "converged",
        iterations=int(iterations),
        restarts=int(restarts),
        pos_error=pos,
        rot_error=rot,
        reason=reason,
    )


def _as_targets(targets: npt.ArrayLike) -> FloatArray:
    try:
        Tt = np.asarray(targets, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"targets must be a numeric (N, 4, 4) array: {exc}") from None
    if Tt.ndim == 2 and Tt.shape == (4, 4):
        Tt = Tt[None]
    if Tt.ndim != 3 or Tt.shape[1:] != (4, 4):
        raise InvalidInput(f"targets must have shape (N, 4, 4), got {Tt.shape}")
    Tt = np.ascontiguousarray(Tt)
    if Tt.shape[0]:
        bad = _first_bad_pose(Tt, ROTATION_TOL)
        if bad >= 0:
            try:
                validate_pose(Tt[bad], f"target {bad}")
            except InvalidInput:
                raise
            raise InvalidInput(f"target {bad} is not a rigid transform")  # pragma: no cover
    return Tt


def ik_batch(
    robot: Robot,
    targets: npt.ArrayLike,
    q0: npt.ArrayLike | None = None,
    *,
    tol_pos: float = 1e-5,
    tol_rot: float = 1e-5,
    max_iter: int = 2000,
    timeout: float | None = None,
    seed: int | None = None,
    secondary: Secondary = "none",
    settings: IKSettings = _DEFAULT_SETTINGS,
    first_index: int = 0,
    parallel: bool = True,
) -> IKBatchResult:
    """:func:`ik` for every target of a batch, compiled and in parallel over the targets.

    Target i gets the random stream of ``(seed, first_index + i)``, so solving a batch in chunks
    (with each chunk's ``first_index``) gives the same answers as one call, on any number of threads.

    Args:
        robot: The chain.
        targets: (N, 4, 4) poses of the tip in the base frame.
        q0: (n,) first guess shared by all targets, (N, n) one per target, or ``None`` (random).
        tol_pos: As for :func:`ik`.
        tol_rot: As for :func:`ik`.
        max_iter: As for :func:`ik`, per target.
        timeout: As for :func:`ik`, per target.
        seed: As for :func:`ik`; ``None`` draws one seed for the whole batch.
        secondary: As for :func:`ik`.
        settings: As for :func:`ik`.
        first_index: Index of ``targets[0]`` in a larger batch that this call solves a chunk of.
        parallel: Use the cores (numba's threads); ``False`` solves on the calling thread, for
            callers that parallelise above (Dask workers).

    Returns:
        :class:`IKBatchResult`.

    Raises:
        InvalidInput: a target that is not a rigid transform (the message gives its index), wrong
            shapes, or a bad ``q0``.
        InvalidParameter: as for :func:`ik`, or a negative ``first_index``.
    """
    fp, ip = _parameters(robot, tol_pos, tol_rot, max_iter, timeout, settings)
    if isinstance(first_index, bool) or not isinstance(first_index, (int, np.integer)) or first_index < 0:
        raise InvalidParameter(f"first_index must be an int >= 0, got {first_index!r}")
    Tt = _as_targets(targets)
    N = Tt.shape[0]
    Q0 = _joint_rows(robot, q0, "q0", N)
    Qref, use_ref = _reference(robot, secondary, Q0, batch=True)
    Qout = np.empty((N, robot.n))
    info = np.empty((N, _NINFO))
    if N:
        kernel = _ik_batch_parallel if parallel else _ik_batch_serial
        kernel(
            robot._frames,
            _limits(robot),
            Tt,
            Qref if Q0 is None else Q0,
            Q0 is not None,
            Qref,
            use_ref,
            fp,
            ip,
            _seed_u64(seed),
            int(first_index),
            Qout,
            info,
        )
    reason = info[:, _INFO_REASON].astype(np.int64)
    return IKBatchResult(
        q=Qout,
        success=reason == _CONVERGED,
        pos_error=info[:, _INFO_POS].copy(),
        rot_error=info[:, _INFO_ROT].copy(),
        iterations=info[:, _INFO_ITER].astype(np.int64),
        restarts=info[:, _INFO_RESTARTS].astype(np.int64),
        reason_code=reason,
    )
