r"""Position IK: iterate the WDLS step to convergence, with joint limits and random restarts.

One compiled kernel, :func:`_solve_one`, solves one target; :func:`ik` calls it once,
:func:`ik_batch` calls it for every target of a batch in a parallel ``numba.prange`` loop, and
:mod:`robustik.distributed` runs :func:`ik_batch` on chunks of a batch on a Dask cluster. There is no
second copy of the equations.

The iteration (one target):

1. Forward kinematics and the 6 x n geometric Jacobian in one pass (the compiled chain kernel of
   :mod:`robustik.model.kinematics`), and the pose error
   :math:`e = [p^* - p;\ \log(R^* R^T)]`, position rows first (:func:`robustik.spatial.pose_error`);
   the norms and :math:`E` by :func:`_error_norms`.
2. Converged when :math:`\|e_p\| \le` ``tol_pos`` [m] and :math:`\|e_r\| \le` ``tol_rot`` [rad]
   (the acceptance, in :func:`_solve_one`'s loop, and :func:`_correct` after a null-space step).
3. Joint weights (the paper's limit weighting (24)-(26) with a region of zero width): a joint that
   sits at a limit while the descent direction :math:`g = J^T W_x^2 e` pushes it outward gets the
   weight ``limit_weight`` (the paper's :math:`w_{q0l}`); every other joint has weight 1
   (:func:`_limit_weights`).
4. Damping that follows the error, as in Chan and Lawrence's (21) and Sugihara's
   Levenberg-Marquardt method: :math:`\alpha = \lambda E + \alpha_0` with
   :math:`E = \tfrac12 e^T W_x^2 e`, ``damping_gain`` :math:`\lambda` and ``damping_floor``
   :math:`\alpha_0`. Far from the target the step is short and safe; near it
   :math:`\alpha \to \alpha_0` and the step becomes Gauss-Newton, which converges quadratically.
5. The step :math:`\delta q` of the paper's (17) by :func:`robustik.wdls.wdls_into` (Cholesky of the
   6 x 6 :math:`J_w J_w^T + \alpha I`), scaled uniformly so that no joint moves more than
   ``max_step`` [rad or m], then :math:`q \leftarrow \operatorname{clip}(q + \delta q, q_{lo},
   q_{hi})`: a configuration outside the limits is never formed, let alone returned (written in
   :func:`_solve_one`'s loop).
6. Restart from a random configuration within the limits when the attempt stalls (:math:`E` has not
   fallen by the factor ``stall_factor`` over the last ``stall_window`` iterations) or after
   ``attempt_iters`` iterations (stall detection: :func:`_stall`; the restart: :func:`_random_q`).

The solve stops at the tolerance, after ``max_iter`` iterations in all (restarts included), or when
``timeout`` [s] has passed (a monotonic clock read every 4 iterations from compiled code). On
failure it returns the configuration of smallest :math:`E` it met (within the limits).

Secondary criterion (redundant arms): with ``secondary="q0"`` or ``"mid"`` the solve goes on after it
has met the tolerance: a step of the general solution (18), :math:`\delta q = W_q J_w^T y + v` with
:math:`v = k (q_{ref} - q)` (``secondary_gain`` k), moves the arm towards :math:`q_{ref}` (``q0`` or
the middle of the joint ranges) mostly within the null space of J; plain steps then bring the error
back within the tolerance. The configuration of smallest :math:`\|q - q_{ref}\|` that meets the
tolerance is returned, so the secondary criterion never costs a solution.

Random streams: every random configuration of target ``i`` comes from a SplitMix64 stream seeded
with ``(seed, i)``, with ``i`` the target's index in the whole batch (``first_index`` + its row), so a
batch gives the same answers whether it is solved in one call, in chunks, on several threads or on a
cluster. A ``timeout`` that fires makes a result depend on the machine's speed; without one (the
default) the results are a function of the inputs and the seed alone.
"""

from __future__ import annotations

import math
import sys
import time
import weakref
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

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

# The kernel's parameters: one record of this dtype (a numpy structured array of length 1, read by
# field name in compiled code; dispatching on one array costs no more than on the plain vectors it
# replaced). Built and validated by _pack_parameters from IKSettings.
PARAMETERS = np.dtype(
    [
        ("tol_pos", np.float64),  # [m]
        ("tol_rot", np.float64),  # [rad]
        ("damping_gain", np.float64),  # lambda of alpha = lambda E + alpha_0
        ("damping_floor", np.float64),  # alpha_0
        ("limit_weight", np.float64),  # w_q0l of a joint held at a limit
        ("stall_factor", np.float64),
        ("secondary_gain", np.float64),  # k of v = k (q_ref - q)
        ("timeout_ns", np.float64),  # 0: no timeout
        ("wx_pos", np.float64),  # task weight of the position rows (NORM = pi / reach, or 1)
        ("wx_rot", np.float64),
        ("max_step", np.float64),  # [rad or m]
        ("secondary_improve", np.float64),
        ("max_iter", np.int64),
        ("stall_window", np.int64),
        ("attempt_iters", np.int64),
        ("secondary_iters", np.int64),
        ("secondary_correct", np.int64),
    ],
    align=True,
)
"""The record of run parameters the compiled solver reads (fields named as in :class:`IKSettings`)."""

TARGET_INFO = np.dtype(
    [
        ("pos_error", np.float64),  # [m], of the returned q
        ("rot_error", np.float64),  # [rad], of the returned q
        ("iterations", np.int64),
        ("restarts", np.int64),
        ("reason", np.int64),  # an index into REASONS
    ],
    align=True,
)
"""The record the compiled solver writes for each target."""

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


@nb.njit(cache=True)
def _mix64(z: np.uint64) -> np.uint64:
    """The SplitMix64 finaliser (a bijection of 64-bit integers with good avalanche)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))  # type: ignore[no-any-return]


@nb.njit(cache=True)
def _stream_start(seed: np.uint64, index: np.uint64) -> np.uint64:
    """The start of target ``index``'s stream for ``seed``."""
    return _mix64(_mix64(seed) + (index + np.uint64(1)) * _GOLDEN)


@nb.njit(cache=True)
def _uniform(state: npt.NDArray[np.uint64]) -> float:
    """Next double in [0, 1) of the SplitMix64 stream whose state is ``state[0]``."""
    state[0] += _GOLDEN
    return float(_mix64(state[0]) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


# --- the compiled solver, in stages ---------------------------------------------------------------
#
# One solve (_solve_one) walks a loop whose state is named: the configuration and its arrays
# (_Workspace), the attempt from the last start (_Attempt, for the stall test), the best
# configuration met and the solution kept (_Kept), and where the secondary criterion stands
# (_Secondary). Each stage below is one step of the algorithm in the module docstring.

_Record = Any
"""A numpy record (one element of a structured array of dtype PARAMETERS or TARGET_INFO)."""

# Phases of a solve: solving; a null-space step of (18) is next; correcting after one.
_SOLVING, _NULL_STEP, _CORRECTING = 0, 1, 2


class _Run(NamedTuple):
    """The run parameters as scalars, read once from the record of :data:`PARAMETERS`."""

    tol_pos: float
    tol_rot: float
    damping_gain: float
    damping_floor: float
    limit_weight: float
    stall_factor: float
    secondary_gain: float
    timeout_ns: float
    wx_pos: float
    wx_rot: float
    max_step: float
    secondary_improve: float
    max_iter: int
    stall_window: int
    attempt_iters: int
    secondary_iters: int
    secondary_correct: int


@nb.njit(cache=True)
def _run_of(p: _Record) -> _Run:
    """The record ``p`` as scalars (kept in registers, where loads from a record would repeat)."""
    return _Run(
        p.tol_pos,
        p.tol_rot,
        p.damping_gain,
        p.damping_floor,
        p.limit_weight,
        p.stall_factor,
        p.secondary_gain,
        p.timeout_ns,
        p.wx_pos,
        p.wx_rot,
        p.max_step,
        p.secondary_improve,
        p.max_iter,
        p.stall_window,
        p.attempt_iters,
        p.secondary_iters,
        p.secondary_correct,
    )


class _Workspace(NamedTuple):
    """The arrays of one solve, allocated once: what one iteration reads and writes."""

    q: FloatArray  # (n,) the current configuration
    q_best: FloatArray  # (n,) the configuration of smallest E met
    q_sol: FloatArray  # (n,) the solution kept (within tolerance)
    T: FloatArray  # (4, 4) tip pose at q
    J: FloatArray  # (6, n) geometric Jacobian at q
    no_a: FloatArray  # (0, 6): the chain walk skips the joint axes
    e: FloatArray  # (6,) pose error, position rows first
    wx: FloatArray  # (6,) task weights, the diagonal of Wx
    wx2: FloatArray  # (6,) their squares
    wq: FloatArray  # (n,) joint weights, the diagonal of Wq
    dq: FloatArray  # (n,) the step
    v: FloatArray  # (n,) the joint-space term v of (18)
    work: FloatArray  # the solver's scratch (wdls_work_size(6, n))
    stream: npt.NDArray[np.uint64]  # (1,) state of the target's random stream


class _Attempt(NamedTuple):
    """The attempt from the last start: its iterations, its smallest E, E at its window's start."""

    iterations: int
    best_E: float
    window_E: float


class _Kept(NamedTuple):
    """A configuration kept for the answer (its array is in the workspace): score, errors [m], [rad]."""

    score: float  # E for the best configuration, |q - q_ref|^2 for the solution
    pos: float
    rot: float


class _Answer(NamedTuple):
    """One target's answer from the compiled solver (the fields of :data:`TARGET_INFO`)."""

    pos_error: float  # [m], of the returned q
    rot_error: float  # [rad], of the returned q
    iterations: int
    restarts: int
    reason: int  # an index into REASONS


class _Secondary(NamedTuple):
    """Where the secondary criterion stands: the phase, null-space steps made, correcting steps."""

    phase: int
    steps: int
    correcting: int


@nb.njit(cache=True)
def _random_q(lo: FloatArray, hi: FloatArray, state: npt.NDArray[np.uint64], q: FloatArray) -> None:
    for i in range(q.shape[0]):
        q[i] = lo[i] + (hi[i] - lo[i]) * _uniform(state)


@nb.njit(cache=True)
def _workspace(n: int, p: _Run, stream: np.uint64) -> _Workspace:
    """The arrays of a solve for ``n`` variables, the task weights set from ``p``."""
    ws = _Workspace(
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty((4, 4)),
        np.empty((6, n)),
        np.empty((0, 6)),
        np.empty(6),
        np.empty(6),
        np.empty(6),
        np.ones(n),
        np.empty(n),
        np.zeros(n),
        np.empty(wdls_work_size(6, n)),
        np.empty(1, dtype=np.uint64),
    )
    for r in range(3):
        ws.wx[r] = p.wx_pos
        ws.wx[r + 3] = p.wx_rot
    for r in range(6):
        ws.wx2[r] = ws.wx[r] * ws.wx[r]
    ws.stream[0] = stream
    return ws


@nb.njit(cache=True)
def _start(
    q: FloatArray,
    q_start: FloatArray,
    use_start: bool,
    lower: FloatArray,
    upper: FloatArray,
    sample_lo: FloatArray,
    sample_hi: FloatArray,
    stream: npt.NDArray[np.uint64],
) -> None:
    """The first configuration: ``q_start`` clipped into the limits, or a random one within them."""
    if use_start:
        for i in range(q.shape[0]):
            q[i] = min(upper[i], max(lower[i], q_start[i]))
    else:
        _random_q(sample_lo, sample_hi, stream, q)


@nb.njit(cache=True)
def _error_norms(e: FloatArray, wx2: FloatArray) -> tuple[float, float, float]:
    """Of the pose error ``e`` (6,): the position error [m], the angle [rad], and E (``wx2``: Wx²)."""
    pos = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    rot = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
    E = 0.0
    for r in range(6):
        E += wx2[r] * e[r] * e[r]
    return pos, rot, 0.5 * E


@nb.njit(cache=True)
def _timed_out(it: int, t0: int, timeout_ns: float) -> bool:
    """Whether ``timeout_ns`` has passed since ``t0`` (the clock is read every 4 iterations)."""
    return timeout_ns > 0.0 and (it & 3) == 0 and it > 0 and _monotonic_ns() - t0 > timeout_ns  # type: ignore[call-arg]


@nb.njit(cache=True)
def _copy(src: FloatArray, dst: FloatArray) -> None:
    """``dst[:] = src`` for two arrays of one length, without the slice assignment's shape check.

    The check's error path (a message formatted in compiled code) adds seconds to a first start.
    """
    for i in range(src.shape[0]):
        dst[i] = src[i]


@nb.njit(cache=True)
def _distance2(q: FloatArray, q_ref: FloatArray) -> float:
    r""":math:`\|q - q_{ref}\|^2`, the secondary criterion's cost."""
    cost = 0.0
    for i in range(q.shape[0]):
        cost += (q[i] - q_ref[i]) ** 2
    return cost


@nb.njit(cache=True)
def _stall(attempt: _Attempt, E: float, p: _Run) -> tuple[bool, _Attempt]:
    """Stall detection: whether to restart, and the attempt after this iteration.

    The test reads the attempt's smallest E, so that an oscillating but converging attempt (near a
    singularity) is kept: restart when it has not fallen below ``stall_factor`` times its value at
    the start of the window, or after ``attempt_iters`` iterations.
    """
    it = attempt.iterations + 1
    best_E = min(attempt.best_E, E)
    window_E = attempt.window_E
    restart = it > p.attempt_iters
    window = p.stall_window
    if it == 1:
        window_E = E
    elif not restart and it % window == 1 % window:
        restart = best_E > p.stall_factor * window_E
        window_E = best_E
    if restart:
        return True, _Attempt(0, np.inf, window_E)
    return False, _Attempt(it, best_E, window_E)


@nb.njit(cache=True)
def _correct(
    sec: _Secondary,
    sol: _Kept,
    within: bool,
    pos: float,
    rot: float,
    q: FloatArray,
    q_ref: FloatArray,
    q_sol: FloatArray,
    p: _Run,
) -> tuple[bool, _Secondary, _Kept]:
    """Acceptance after a null-space step: whether the solve is done, the phase, the solution kept.

    Back within tolerance, the configuration replaces the solution if it is nearer ``q_ref`` by more
    than ``secondary_improve`` (another null-space step follows), else the solve is done; outside,
    plain steps correct it, ``secondary_correct`` of them at most.
    """
    if within:
        cost = _distance2(q, q_ref)
        if cost < sol.score * (1.0 - p.secondary_improve):
            _copy(q, q_sol)
            return False, _Secondary(_NULL_STEP, sec.steps, 0), _Kept(cost, pos, rot)
        return True, sec, sol
    if sec.correcting + 1 > p.secondary_correct:
        return True, sec, sol
    return False, _Secondary(sec.phase, sec.steps, sec.correcting + 1), sol


@nb.njit(cache=True)
def _limit_weights(
    q: FloatArray,
    J: FloatArray,
    e: FloatArray,
    wx2: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    p: _Run,
    q_ref: FloatArray,
    use_v: bool,
    wq: FloatArray,
    v: FloatArray,
) -> None:
    """Joint weights (24)-(26) with a region of zero width, and the null-space term ``v``.

    A joint at a limit while the descent direction :math:`g = J^T W_x^2 e` pushes it outward gets the
    weight ``limit_weight``; every other joint 1: into ``wq``. With ``use_v``, ``v`` receives
    :math:`k (q_{ref} - q)` on the free joints.
    """
    held = p.limit_weight
    gain = p.secondary_gain
    for i in range(q.shape[0]):
        g = 0.0
        for r in range(6):
            g += J[r, i] * wx2[r] * e[r]
        wq[i] = 1.0
        if (q[i] <= lower[i] and g < 0.0) or (q[i] >= upper[i] and g > 0.0):
            wq[i] = held
        if use_v:
            v[i] = gain * (q_ref[i] - q[i]) if wq[i] == 1.0 else 0.0


@nb.njit(cache=True)
def _solve_one(
    frames: FloatArray,
    limits: FloatArray,
    Tt: FloatArray,
    q_start: FloatArray,
    use_start: bool,
    q_ref: FloatArray,
    use_ref: bool,
    record: _Record,
    stream: np.uint64,
    q_out: FloatArray,
) -> _Answer:
    """Solve one target ``Tt`` (4, 4): the configuration into ``q_out`` (n,), its :class:`_Answer`.

    ``limits`` (4, n) stacks lower, upper, and the box random configurations are drawn in;
    ``record`` is of :data:`PARAMETERS`; ``stream`` starts the target's random stream. The errors of
    the answer are those of ``q_out`` itself. The algorithm is in the module docstring; each of its
    steps is a stage above.
    """
    p = _run_of(record)
    # The workspace's arrays as locals: read through the tuple, each access would count references.
    n = limits.shape[1]  # the chain's variables (fewer than its joints with mimic joints)
    q, q_best, q_sol, T, J, no_a, e, wx, wx2, wq, dq, v, work, state = _workspace(n, p, stream)
    lower, upper, sample_lo, sample_hi = limits[0], limits[1], limits[2], limits[3]
    _start(q, q_start, use_start, lower, upper, sample_lo, sample_hi, state)
    t0 = _monotonic_ns() if p.timeout_ns > 0.0 else 0  # type: ignore[call-arg]
    best = sol = _Kept(np.inf, np.inf, np.inf)
    found = False
    attempt = _Attempt(0, np.inf, np.inf)
    sec = _Secondary(_SOLVING, 0, 0)
    reason, restarts, it = _MAX_ITER, 0, 0
    while it < p.max_iter:
        if _timed_out(it, t0, p.timeout_ns):
            reason = _TIMEOUT
            break
        it += 1
        _chain(frames, q, T, J, no_a)  # the tip pose and the Jacobian in one pass
        pose_error_into(Tt, T, e)
        pos, rot, E = _error_norms(e, wx2)
        if E < best.score:
            best = _Kept(E, pos, rot)
            _copy(q, q_best)
        within = pos <= p.tol_pos and rot <= p.tol_rot
        if sec.phase == _SOLVING:
            if within:
                found = True
                sol = _Kept(_distance2(q, q_ref), pos, rot)
                _copy(q, q_sol)
                if not use_ref or p.secondary_iters == 0:
                    break
                sec = _Secondary(_NULL_STEP, 0, 0)
            else:
                restart, attempt = _stall(attempt, E, p)
                if restart:
                    restarts += 1
                    _random_q(sample_lo, sample_hi, state, q)
                    continue
        elif sec.phase == _CORRECTING:
            done, sec, sol = _correct(sec, sol, within, pos, rot, q, q_ref, q_sol, p)
            if done:
                break
        use_v = sec.phase == _NULL_STEP
        if use_v:
            if sec.steps >= p.secondary_iters:
                break
            sec = _Secondary(_CORRECTING, sec.steps + 1, 0)
        _limit_weights(q, J, e, wx2, lower, upper, p, q_ref, use_v, wq, v)
        # The step (17), or (18) with v, scaled whole to max_step, then clipped into the limits; here
        # rather than a stage of its own, whose inlining measured 2-3 % slower per solve.
        if wdls_into(J, e, wx, wq, p.damping_gain * E + p.damping_floor, v, use_v, dq, work) < 0:
            attempt = _Attempt(p.attempt_iters, attempt.best_E, attempt.window_E)  # restart next
            continue
        big = 0.0
        for i in range(n):
            big = max(big, abs(dq[i]))
        scale = p.max_step / big if big > p.max_step else 1.0
        for i in range(n):
            q[i] = min(upper[i], max(lower[i], q[i] + scale * dq[i]))
    kept = sol if found else best
    _copy(q_sol if found else q_best, q_out)
    return _Answer(kept.pos, kept.rot, it, restarts, _CONVERGED if found else reason)


@nb.njit(cache=True, nogil=True)
def _ik_single(
    frames: FloatArray,
    limits: FloatArray,
    Tt: FloatArray,
    q_start: FloatArray,
    use_start: bool,
    q_ref: FloatArray,
    use_ref: bool,
    params: npt.NDArray[np.void],
    seed: np.uint64,
    q_out: FloatArray,
) -> tuple[int, _Answer]:
    """Check the inputs and solve by :func:`_solve_one`: (code, answer).

    The code is 0, or 1 for a bad pose, 2 for a non-finite q0 (the answer is then meaningless).
    ``limits`` (4, n) stacks lower, upper, and the sampling bounds of random configurations;
    ``params`` (1,) is of :data:`PARAMETERS`. The answer comes back as a tuple: boxing it costs less
    than a record array allocated and read for each call.
    """
    nothing = _Answer(np.nan, np.nan, 0, 0, _MAX_ITER)
    if check_pose_code(Tt, ROTATION_TOL) != POSE_OK:
        return 1, nothing
    if use_start:
        for i in range(q_start.shape[0]):
            if not math.isfinite(q_start[i]):
                return 2, nothing
    answer = _solve_one(
        frames,
        limits,
        Tt,
        q_start,
        use_start,
        q_ref,
        use_ref,
        params[0],
        _stream_start(seed, np.uint64(0)),
        q_out,
    )
    return 0, answer


@nb.njit(cache=True)
def _batch_item(
    b: int,
    frames: FloatArray,
    limits: FloatArray,
    Tt: FloatArray,
    Q0: FloatArray,
    use_start: bool,
    Qref: FloatArray,
    use_ref: bool,
    params: npt.NDArray[np.void],
    seed: np.uint64,
    first: int,
    Qout: FloatArray,
    info: npt.NDArray[np.void],
) -> None:
    # Q0 and Qref have N rows, or one row shared by every target. (A record taken outside a prange
    # loop does not pass into it: params[0] is taken here, per target.)
    q_start = Q0[b] if Q0.shape[0] > 1 else Q0[0]
    q_ref = Qref[b] if Qref.shape[0] > 1 else Qref[0]
    stream = _stream_start(seed, np.uint64(first + b))
    answer = _solve_one(frames, limits, Tt[b], q_start, use_start, q_ref, use_ref, params[0], stream, Qout[b])
    out = info[b]
    out.pos_error = answer.pos_error
    out.rot_error = answer.rot_error
    out.iterations = answer.iterations
    out.restarts = answer.restarts
    out.reason = answer.reason


@nb.njit(cache=True, parallel=True, nogil=True)
def _ik_batch_parallel(
    frames: FloatArray,
    limits: FloatArray,
    Tt: FloatArray,
    Q0: FloatArray,
    use_start: bool,
    Qref: FloatArray,
    use_ref: bool,
    params: npt.NDArray[np.void],
    seed: np.uint64,
    first: int,
    Qout: FloatArray,
    info: npt.NDArray[np.void],
) -> None:
    """Every target of ``Tt`` (N, 4, 4) by :func:`_solve_one`, in parallel (targets already checked)."""
    for b in nb.prange(Tt.shape[0]):
        _batch_item(b, frames, limits, Tt, Q0, use_start, Qref, use_ref, params, seed, first, Qout, info)


@nb.njit(cache=True, nogil=True)
def _ik_batch_serial(
    frames: FloatArray,
    limits: FloatArray,
    Tt: FloatArray,
    Q0: FloatArray,
    use_start: bool,
    Qref: FloatArray,
    use_ref: bool,
    params: npt.NDArray[np.void],
    seed: np.uint64,
    first: int,
    Qout: FloatArray,
    info: npt.NDArray[np.void],
) -> None:
    """:func:`_ik_batch_parallel` on the calling thread alone (for callers that parallelise above)."""
    for b in range(Tt.shape[0]):
        _batch_item(b, frames, limits, Tt, Q0, use_start, Qref, use_ref, params, seed, first, Qout, info)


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


_PARAMETER_CACHE: dict[tuple[object, ...], npt.NDArray[np.void]] = {}


def _parameters(
    robot: Robot,
    tol_pos: float,
    tol_rot: float,
    max_iter: int,
    timeout: float | None,
    settings: IKSettings,
) -> npt.NDArray[np.void]:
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
) -> npt.NDArray[np.void]:
    """Validate the run parameters; the (1,) record of :data:`PARAMETERS` the kernel reads."""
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
    params = np.zeros(1, dtype=PARAMETERS)
    p = params[0]
    p["tol_pos"] = tol_pos
    p["tol_rot"] = tol_rot
    p["timeout_ns"] = 0.0 if timeout is None else max(1.0, timeout * 1e9)
    p["wx_pos"] = math.pi / robot.reach if settings.task_weights == "paper" and robot.reach > 0 else 1.0
    p["wx_rot"] = 1.0
    p["max_iter"] = int(max_iter)
    for name in (
        "damping_gain",
        "damping_floor",
        "limit_weight",
        "stall_factor",
        "secondary_gain",
        "max_step",
        "secondary_improve",
        "stall_window",
        "attempt_iters",
        "secondary_iters",
        "secondary_correct",
    ):
        p[name] = getattr(settings, name)
    params.setflags(write=False)
    return params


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
    params = _parameters(robot, tol_pos, tol_rot, max_iter, timeout, settings)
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
    code, (pos, rot, iterations, restarts, reason_code) = _ik_single(
        robot._frames,
        _limits(robot),
        Tt,
        q_ref if q_start is None else q_start,
        q_start is not None,
        q_ref,
        use_ref,
        params,
        _seed_u64(seed),
        q,
    )
    if code == 1:
        validate_pose(Tt, "target")  # raises with the reason
        raise InvalidInput("target is not a rigid transform")  # pragma: no cover
    if code == 2:
        raise InvalidInput("q0 contains NaN or inf")
    reason = REASONS[reason_code]
    return IKResult(
        q=q,
        success=reason == "converged",
        iterations=iterations,
        restarts=restarts,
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
    params = _parameters(robot, tol_pos, tol_rot, max_iter, timeout, settings)
    if isinstance(first_index, bool) or not isinstance(first_index, (int, np.integer)) or first_index < 0:
        raise InvalidParameter(f"first_index must be an int >= 0, got {first_index!r}")
    Tt = _as_targets(targets)
    N = Tt.shape[0]
    Q0 = _joint_rows(robot, q0, "q0", N)
    Qref, use_ref = _reference(robot, secondary, Q0, batch=True)
    Qout = np.empty((N, robot.n))
    info = np.empty(N, dtype=TARGET_INFO)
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
            params,
            _seed_u64(seed),
            int(first_index),
            Qout,
            info,
        )
    reason = info["reason"].copy()
    return IKBatchResult(
        q=Qout,
        success=reason == _CONVERGED,
        pos_error=info["pos_error"].copy(),
        rot_error=info["rot_error"].copy(),
        iterations=info["iterations"].copy(),
        restarts=info["restarts"].copy(),
        reason_code=reason,
    )
