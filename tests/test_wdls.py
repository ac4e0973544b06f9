"""The WDLS solver against independent oracles: stacked lstsq, pinv, solve and an explicit LDL^T."""

from __future__ import annotations

import numba as nb
import numpy as np
import pytest

from oracles import wdls_backward_error, wdls_exact, wdls_forward_bound
from robustik.errors import InvalidInput, InvalidParameter, RobustikError, SolverError
from robustik.wdls import (
    DAMPING_FLOOR_REL,
    WDLS_BAD_INPUT,
    WDLS_BAD_PARAMETER,
    WDLS_BAD_SHAPE,
    WDLS_FLOORED,
    WDLS_OK,
    factor_measures,
    ldl_measures,
    ldl_measures_into,
    wdls,
    wdls_info,
    wdls_into,
    wdls_work_size,
)

EPS = np.finfo(float).eps
SHAPES = [(6, 7), (6, 6), (6, 5), (6, 9), (3, 7), (2, 2), (1, 4), (4, 1)]


def random_jacobian(rng: np.random.Generator, m: int, n: int, rank: int | None = None) -> np.ndarray:
    if rank is None:
        return rng.standard_normal((m, n))
    return rng.standard_normal((m, rank)) @ rng.standard_normal((rank, n))


def oracle(J, dx, wx, wq, damping, v=None):
    """Minimiser of ||Wx (dx - J dq)||^2 + damping ||Wq^-1 (dq - v)||^2 by lstsq of the stacked problem."""
    n = J.shape[1]
    v = np.zeros(n) if v is None else v
    A = np.vstack([wx[:, None] * J, np.sqrt(damping) * np.diag(1.0 / wq)])
    b = np.concatenate([wx * dx, np.sqrt(damping) * v / wq])
    return np.linalg.lstsq(A, b, rcond=None)[0]


def p_condition(J, wx, wq, damping):
    s = np.linalg.svd(wx[:, None] * J * wq, compute_uv=False)
    s_min = s[-1] if J.shape[1] >= J.shape[0] else 0.0
    return (s[0] ** 2 + damping) / (s_min**2 + damping)


def assert_close_cond(got, want, cond, factor=1e-9 / 1e5):
    """Relative agreement tied to the conditioning of P: tol = max(1e-12, factor * cond)."""
    tol = max(1e-12, factor * cond)
    err = np.linalg.norm(got - want) / max(np.linalg.norm(want), 1e-300)
    assert err <= tol, f"relative error {err:.3g} > {tol:.3g} (cond(P) = {cond:.3g})"


# --- the cost minimised --------------------------------------------------------------------------


@pytest.mark.parametrize(("m", "n"), SHAPES)
@pytest.mark.parametrize("rank_deficient", [False, True])
def test_minimises_weighted_damped_cost(rng, m, n, rank_deficient):
    for _ in range(25):
        rank = max(1, min(m, n) - 1) if rank_deficient else None
        J = random_jacobian(rng, m, n, rank)
        dx = rng.standard_normal(m)
        wx = rng.uniform(0.2, 2.0, m)
        wq = rng.uniform(0.1, 1.0, n)
        damping = float(rng.choice([1e-3, 1e-2, 0.1, 1.0]))
        cond = p_condition(J, wx, wq, damping)
        assert cond < 1e6  # keeps the 1e-9-ish tolerance meaningful
        dq = wdls(J, dx, wx, wq, damping)
        assert dq.shape == (n,)
        assert_close_cond(dq, oracle(J, dx, wx, wq, damping), cond)


def test_solution_is_a_stationary_point_of_the_cost(rng):
    # Gradient of the cost: -J^T Wx^2 (dx - J dq) + damping Wq^-2 dq = 0 (an oracle that needs no solver).
    J = rng.standard_normal((6, 7))
    dx, wx, wq = rng.standard_normal(6), rng.uniform(0.5, 2, 6), rng.uniform(0.2, 1, 7)
    dq = wdls(J, dx, wx, wq, 0.05)
    grad = -J.T @ (wx**2 * (dx - J @ dq)) + 0.05 * dq / wq**2
    np.testing.assert_allclose(grad, 0.0, atol=1e-12)


@pytest.mark.parametrize("n", [6, 7, 9])
def test_undamped_unit_weights_is_moore_penrose(rng, n):
    for _ in range(20):
        J = rng.standard_normal((6, n))
        dx = rng.standard_normal(6)
        dq = wdls(J, dx, np.ones(6), np.ones(n), 0.0)
        np.testing.assert_allclose(dq, np.linalg.pinv(J) @ dx, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(J @ dq, dx, atol=1e-9)


def test_square_invertible_is_solve(rng):
    for m in (1, 2, 6):
        J = rng.standard_normal((m, m)) + 3 * np.eye(m)
        dx = rng.standard_normal(m)
        info = wdls_info(J, dx, np.ones(m), np.ones(m), 0.0)
        assert not info.floored
        assert info.damping_used == 0.0
        np.testing.assert_allclose(info.dq, np.linalg.solve(J, dx), rtol=1e-10)


def test_undamped_weighted_redundant_is_weighted_min_norm(rng):
    # damping 0, full row rank: J dq = dx exactly, and among those dq the smallest ||Wq^-1 dq||.
    J = rng.standard_normal((6, 8))
    dx, wx, wq = rng.standard_normal(6), rng.uniform(0.5, 2, 6), rng.uniform(0.1, 1, 8)
    dq = wdls(J, dx, wx, wq, 0.0)
    np.testing.assert_allclose(J @ dq, dx, atol=1e-10)
    dqw = np.linalg.pinv(wx[:, None] * J * wq) @ (wx * dx)
    np.testing.assert_allclose(dq, wq * dqw, rtol=1e-9)


def test_damping_sweep_is_monotone(rng):
    J = random_jacobian(rng, 6, 7, rank=5) + 1e-3 * rng.standard_normal((6, 7))
    dx, wx, wq = rng.standard_normal(6), rng.uniform(0.5, 2, 6), rng.uniform(0.2, 1, 7)
    dampings = np.concatenate([[0.0], np.geomspace(1e-6, 1e3, 40)])
    size = []
    residual = []
    for a in dampings:
        dq = wdls(J, dx, wx, wq, float(a))
        size.append(np.linalg.norm(dq / wq))
        residual.append(np.linalg.norm(wx * (dx - J @ dq)))
    size, residual = np.array(size), np.array(residual)
    assert np.all(np.diff(size) <= 1e-12 * size[:-1])
    assert np.all(np.diff(residual) >= -1e-12 * residual[1:])
    assert size[-1] < 0.01 * size[0]  # the sweep really moved


def test_condition_number_of_p_is_equation_10(rng):
    # Read P = C C^T back from the kernel's work buffer: this checks the kernel's P, not a copy of it.
    m, n = 6, 7
    for damping in (0.0, 1e-4, 0.1, 10.0):
        J = rng.standard_normal((m, n))
        work = np.empty(wdls_work_size(m, n))
        out = np.empty(n)
        code = wdls_into(
            J, rng.standard_normal(m), np.ones(m), np.ones(n), damping, np.zeros(0), False, out, work
        )
        assert code == WDLS_OK
        C = np.tril(work[m * n : m * n + m * m].reshape(m, m))
        P = C @ C.T
        np.testing.assert_allclose(P, J @ J.T + damping * np.eye(m), rtol=1e-12, atol=1e-12)
        s = np.linalg.svd(J, compute_uv=False)
        kappa = (s[0] ** 2 + damping) / (s[-1] ** 2 + damping)
        np.testing.assert_allclose(np.linalg.cond(P), kappa, rtol=1e-8)
        assert work[wdls_work_size(m, n) - 1] == damping


def test_zero_joint_weight_gives_exactly_zero(rng):
    J = rng.standard_normal((6, 7))
    dx = rng.standard_normal(6)
    wq = rng.uniform(0.2, 1, 7)
    wq[[1, 4]] = 0.0
    dq = wdls(J, dx, np.ones(6), wq, 0.1)
    assert dq[1] == 0.0
    assert dq[4] == 0.0
    assert np.all(dq[[0, 2, 3, 5, 6]] != 0.0)
    v = rng.standard_normal(7)
    dqv = wdls(J, dx, np.ones(6), wq, 0.1, v=v)
    assert dqv[1] == v[1]
    assert dqv[4] == v[4]


def test_smaller_joint_weight_holds_the_joint_back(rng):
    J = rng.standard_normal((6, 7))
    dx = rng.standard_normal(6)
    wq = np.ones(7)
    prev = abs(wdls(J, dx, np.ones(6), wq, 0.1)[2])
    for w in (0.5, 0.2, 0.05, 0.01):
        wq[2] = w
        cur = abs(wdls(J, dx, np.ones(6), wq, 0.1)[2])
        assert cur <= prev + 1e-15
        prev = cur


# --- the general solution (18) -------------------------------------------------------------------


def test_null_space_form_reproduces_v_when_dx_is_j_v(rng):
    J = rng.standard_normal((6, 7))
    v = rng.standard_normal(7)
    for damping in (0.0, 0.1):
        dq = wdls(J, J @ v, rng.uniform(0.5, 2, 6), rng.uniform(0.2, 1, 7), damping, v=v)
        np.testing.assert_allclose(dq, v, atol=1e-12)


def test_null_space_form_undamped_meets_the_task(rng):
    J = rng.standard_normal((6, 7))
    dx, v = rng.standard_normal(6), rng.standard_normal(7)
    dq = wdls(J, dx, rng.uniform(0.5, 2, 6), rng.uniform(0.2, 1, 7), 0.0, v=v)
    np.testing.assert_allclose(J @ dq, dx, atol=1e-10)
    # Unit weights: dq = J^+ dx + (I - J^+ J) v, v projected on the null space of J.
    dq1 = wdls(J, dx, np.ones(6), np.ones(7), 0.0, v=v)
    Jp = np.linalg.pinv(J)
    np.testing.assert_allclose(dq1, Jp @ dx + (np.eye(7) - Jp @ J) @ v, atol=1e-10)


@pytest.mark.parametrize(("m", "n"), [(6, 7), (6, 6), (6, 5), (3, 8)])
def test_null_space_form_minimises_its_cost(rng, m, n):
    for _ in range(20):
        J = random_jacobian(rng, m, n)
        dx, v = rng.standard_normal(m), rng.standard_normal(n)
        wx, wq = rng.uniform(0.2, 2, m), rng.uniform(0.1, 1, n)
        damping = float(rng.choice([1e-3, 0.1, 1.0]))
        dq = wdls(J, dx, wx, wq, damping, v=v)
        assert_close_cond(dq, oracle(J, dx, wx, wq, damping, v), p_condition(J, wx, wq, damping))


# --- batches -------------------------------------------------------------------------------------


def test_batch_equals_single_row_by_row(rng):
    N, m, n = 17, 6, 7
    J = rng.standard_normal((N, m, n))
    dx = rng.standard_normal((N, m))
    wx = rng.uniform(0.5, 2, (N, m))
    wq = rng.uniform(0.1, 1, (N, n))
    damping = rng.uniform(0, 0.2, N)
    v = rng.standard_normal((N, n))
    got = wdls(J, dx, wx, wq, damping)
    got_v = wdls(J, dx, wx, wq, damping, v=v)
    assert got.shape == (N, n)
    for b in range(N):
        np.testing.assert_array_equal(got[b], wdls(J[b], dx[b], wx[b], wq[b], float(damping[b])))
        np.testing.assert_array_equal(got_v[b], wdls(J[b], dx[b], wx[b], wq[b], float(damping[b]), v=v[b]))


def test_batch_broadcasting(rng):
    m, n = 6, 7
    J = rng.standard_normal((2, 3, m, n))
    dx = rng.standard_normal((3, m))  # broadcasts over the first axis
    wx = rng.uniform(0.5, 2, m)  # shared
    wq = rng.uniform(0.1, 1, (2, 1, n))  # one per first index
    damping = np.array([0.0, 0.01, 0.1])  # one per second index
    info = wdls_info(J, dx, wx, wq, damping)
    assert info.dq.shape == (2, 3, n)
    assert info.floored.shape == (2, 3)
    assert not info.floored.any()
    np.testing.assert_array_equal(info.damping_used, np.broadcast_to(damping, (2, 3)))
    for i in range(2):
        for j in range(3):
            want = wdls(J[i, j], dx[j], wx, wq[i, 0], float(damping[j]))
            np.testing.assert_array_equal(info.dq[i, j], want)
    # One Jacobian, many steps; a scalar damping with a batch.
    dxs = rng.standard_normal((5, m))
    got = wdls(J[0, 0], dxs, wx, wq[0, 0], 0.1)
    for b in range(5):
        np.testing.assert_array_equal(got[b], wdls(J[0, 0], dxs[b], wx, wq[0, 0], 0.1))


def test_empty_batch(rng):
    dq = wdls(np.zeros((0, 6, 7)), np.zeros((0, 6)), np.ones(6), np.ones(7), 0.1)
    assert dq.shape == (0, 7)


def test_input_forms_agree_with_the_fast_path(rng):
    J = rng.standard_normal((7, 6)).T  # not C-contiguous
    dx, wx, wq = rng.standard_normal(6), np.ones(6), np.ones(7)
    want = wdls(np.ascontiguousarray(J), dx, wx, wq, 0.1)
    np.testing.assert_array_equal(wdls(J, dx, wx, wq, 0.1), want)
    np.testing.assert_array_equal(wdls(J.tolist(), dx.tolist(), [1] * 6, [1] * 7, np.float64(0.1)), want)
    np.testing.assert_array_equal(wdls(J, dx, wx, wq, np.array(0.1)), want)
    np.testing.assert_array_equal(wdls(np.ascontiguousarray(J), dx, wx, wq, 1), wdls(J, dx, wx, wq, 1.0))
    np.testing.assert_allclose(wdls(J.astype(np.float32), dx, wx, wq, 0.1), want, rtol=1e-6)
    strided = np.repeat(dx, 2)[::2]  # a non-contiguous view
    np.testing.assert_array_equal(wdls(np.ascontiguousarray(J), strided, wx, wq, 0.1), want)
    v = rng.standard_normal(14)[::2]
    np.testing.assert_array_equal(
        wdls(np.ascontiguousarray(J), dx, wx, wq, 0.1, v=v), wdls(J, dx, wx, wq, 0.1, v=v.copy())
    )


# --- matrices that are not positive definite -----------------------------------------------------


def test_exact_singularity_undamped_uses_the_floor(rng):
    J = random_jacobian(rng, 6, 7, rank=5)
    J[:, 3] = 0.0
    J[2] = 0.0  # an exactly zero row: P has an exact zero pivot
    dx, wx, wq = rng.standard_normal(6), rng.uniform(0.5, 2, 6), rng.uniform(0.2, 1, 7)
    info = wdls_info(J, dx, wx, wq, 0.0)
    assert info.floored
    assert np.all(np.isfinite(info.dq))
    jw = wx[:, None] * J * wq
    floor = DAMPING_FLOOR_REL * max(1.0, float(np.max(np.sum(jw**2, axis=1))))
    np.testing.assert_allclose(info.damping_used, floor, rtol=1e-12)
    # The floored solution is the solve with that damping, and the minimiser of its cost.
    np.testing.assert_array_equal(info.dq, wdls(J, dx, wx, wq, info.damping_used))
    # With a damping of about 1e-12, P has a condition number near 1e12: the step is as close to the
    # exact one (rational arithmetic) as a backward-stable solve of it can be (tests/oracles.py).
    assert wdls_backward_error(J, dx, wx, wq, info.damping_used, info.dq) <= 4.0
    exact = wdls_exact(J, dx, wx, wq, info.damping_used)
    assert np.linalg.norm(info.dq - exact) <= wdls_forward_bound(J, dx, wx, wq, info.damping_used, info.dq)
    assert info.dq[3] == 0.0  # a zero column gets no motion


def test_fewer_joints_than_rows_undamped(rng):
    for _ in range(10):
        J = rng.standard_normal((6, 5))
        dx, wx, wq = rng.standard_normal(6), rng.uniform(0.5, 2, 6), rng.uniform(0.2, 1, 5)
        info = wdls_info(J, dx, wx, wq, 0.0)
        assert info.floored
        assert 0.0 < info.damping_used < 1e-9
        np.testing.assert_array_equal(info.dq, wdls(J, dx, wx, wq, info.damping_used))
        # The exact step of the floor's damping, to what a backward-stable solve of P allows: P is
        # singular but for the floor, and y's component along the null space of Jw^T, |r| / floor,
        # rounds away in Jw^T y (errors of about 1e-5 of the step here, bounds of about 1e-2) ...
        exact = wdls_exact(J, dx, wx, wq, info.damping_used)
        assert np.linalg.norm(info.dq - exact) <= wdls_forward_bound(
            J, dx, wx, wq, info.damping_used, info.dq
        )
        # ... which is the weighted least-squares solution to within the floor's damping (it moves
        # the minimiser by about damping / sigma_min^2 relative), with a residual as small.
        ls = np.linalg.lstsq(wx[:, None] * J, wx * dx, rcond=None)[0]
        sigma_min = np.linalg.svd(wx[:, None] * J * wq, compute_uv=False)[-1]
        assert np.linalg.norm(exact - ls) <= 4 * info.damping_used / sigma_min**2 * np.linalg.norm(ls) + 1e-14
        r_ls = np.linalg.norm(wx * (dx - J @ ls))
        assert np.linalg.norm(wx * (dx - J @ info.dq)) <= r_ls * (1 + 1e-8)


# A finding of the property tests: for n < m, P = Jw Jw^T is singular by construction, yet the pivot
# test (a pivot not above 1e-12 max P_ii counts as zero) missed it when the leading block is
# ill-conditioned: the last pivot's rounding residue, about u ||P|| cond, passed for a positive pivot,
# and the step used 1 / (that residue) where the floor was meant. For n < m the floor is now taken
# at once.
OPEN_N_BELOW_M = (
    [
        [44.864705724357002, -0.77090960034705558, -22.131631155861925, 51.064993761967727],
        [-46.984512822384133, -73.539827666374336, -3.7527726329933895, 14.072303133409580],
        [-72.280193293291831, -29.981537229451821, 21.612674948446138, -57.636651015537900],
        [-5.8165093073953118, 17.262052618660736, 0.49999459057455903, 9.7540912309915413],
        [-37.566063767868982, -10.840398359874458, -0.011149647643789768, 4.0482108074873864],
        [-45.764909964094940, -69.134841688395994, -86.745806606063027, -46.140841244939828],
    ],
    [73.083474682883832, -7.4207184278859870, 47.189017151456532, -94.295495782114457, 46.444640842273856,
     -11.115370984300265],  # the fifth column
    [-0.03608580371340101, -0.3750546347704213, 0.34240288025363425, -0.126329185744784, 0.09779525607439965,
     -0.41740539478331984],
)  # fmt: skip


def test_fewer_joints_than_rows_always_take_the_floor():
    J = np.column_stack([np.array(OPEN_N_BELOW_M[0]), OPEN_N_BELOW_M[1]])
    dx = np.array(OPEN_N_BELOW_M[2])
    ones6, ones5 = np.ones(6), np.ones(5)
    info = wdls_info(J, dx, ones6, ones5, 0.0)
    ls = np.linalg.lstsq(J, dx, rcond=None)[0]
    assert info.floored
    # The floored step is the least-squares one to the damping's bias, floor / sigma_min^2, plus the
    # rounding of J^T y along the direction P nearly loses: y's part there is the residual over the
    # floor, and J^T cancels it only to about u sigma_max (the factor that passed the pivot test by
    # rounding was 21 % off).
    s = np.linalg.svd(J, compute_uv=False)
    floor = info.damping_used
    residual = np.linalg.norm(dx - J @ ls)
    bound = (
        4 * floor / s[-1] ** 2 * np.linalg.norm(ls) + 6 * 5 * np.finfo(float).eps * s[0] * residual / floor
    )
    assert np.linalg.norm(info.dq - ls) <= bound < 0.01 * np.linalg.norm(ls)


def test_floor_for_a_zero_jacobian():
    info = wdls_info(np.zeros((6, 7)), np.ones(6), np.ones(6), np.ones(7), 0.0)
    assert info.floored
    np.testing.assert_array_equal(info.dq, 0.0)
    assert info.damping_used == DAMPING_FLOOR_REL


def test_floor_in_a_batch_is_reported_per_item(rng):
    J = rng.standard_normal((3, 6, 7))
    J[1, :, 2:] = 0.0  # rank 2
    info = wdls_info(J, rng.standard_normal((3, 6)), np.ones(6), np.ones(7), 0.0)
    np.testing.assert_array_equal(info.floored, [False, True, False])
    assert np.all(np.isfinite(info.dq))
    assert info.damping_used[0] == 0.0
    assert info.damping_used[1] > 0.0


def test_positive_damping_is_not_floored_near_singularity(rng):
    J = random_jacobian(rng, 6, 7, rank=5)
    info = wdls_info(J, rng.standard_normal(6), np.ones(6), np.ones(7), 1e-6)
    assert not info.floored
    assert info.damping_used == 1e-6


def test_zero_joint_weight_without_damping_is_rejected(rng):
    wq = np.ones(7)
    wq[3] = 0.0
    with pytest.raises(InvalidParameter, match="zero joint weight"):
        wdls(rng.standard_normal((6, 7)), np.ones(6), np.ones(6), wq, 0.0)
    with pytest.raises(InvalidParameter, match="zero joint weight"):
        ldl_measures(rng.standard_normal((6, 7)), np.ones(6), wq, 0.0)


def test_overflow_raises_solver_error():
    with pytest.raises(SolverError):
        wdls(np.full((6, 7), 1e200), np.ones(6), np.ones(6), np.ones(7), 0.0)


# --- bad input -----------------------------------------------------------------------------------


@pytest.mark.parametrize("where", ["J", "dx", "v"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_input_is_invalid_input(rng, where, bad):
    args = {"J": rng.standard_normal((6, 7)), "dx": rng.standard_normal(6), "v": rng.standard_normal(7)}
    args[where].flat[3] = bad
    with pytest.raises(InvalidInput, match=f"{where} contains NaN or inf"):
        wdls(args["J"], args["dx"], np.ones(6), np.ones(7), 0.1, v=args["v"])


@pytest.mark.parametrize(
    ("J", "dx", "wx", "wq", "v", "names"),
    [
        ((6, 7), (5,), (6,), (7,), None, "dx.*\\(5,\\)"),
        ((6, 7), (6,), (7,), (7,), None, "wx.*\\(7,\\)"),
        ((6, 7), (6,), (6,), (6,), None, "wq.*\\(6,\\)"),
        ((6, 7), (6,), (6,), (7,), (6,), "v.*\\(6,\\)"),
        ((7,), (6,), (6,), (7,), None, "J.*\\(7,\\)"),
        ((2, 6, 7), (3, 6), (6,), (7,), None, "\\(2, 6, 7\\).*\\(3, 6\\)"),
        ((6, 7), (), (6,), (7,), None, "dx"),
    ],
)
def test_wrong_shapes_are_invalid_input(J, dx, wx, wq, v, names):
    vv = None if v is None else np.zeros(v)
    with pytest.raises(InvalidInput, match=names):
        wdls(np.ones(J), np.ones(dx), np.ones(wx), np.ones(wq), 0.1, v=vv)


def test_batch_damping_shape_mismatch():
    with pytest.raises(InvalidInput, match="damping \\(3,\\)"):
        wdls(np.ones((2, 6, 7)), np.ones(6), np.ones(6), np.ones(7), np.ones(3))


@pytest.mark.parametrize(
    ("wx", "wq", "damping", "what"),
    [
        (1.0, 1.0, -0.1, "damping"),
        (1.0, 1.0, np.nan, "damping"),
        (1.0, 1.0, np.inf, "damping"),
        (0.0, 1.0, 0.1, "task weights"),
        (-1.0, 1.0, 0.1, "task weights"),
        (np.nan, 1.0, 0.1, "task weights"),
        (1.0, -0.5, 0.1, "joint weights"),
        (1.0, np.nan, 0.1, "joint weights"),
        (1.0, np.inf, 0.1, "joint weights"),
    ],
)
def test_bad_parameters_are_invalid_parameter(rng, wx, wq, damping, what):
    wxa, wqa = np.ones(6), np.ones(7)
    wxa[2] = wx
    wqa[5] = wq
    with pytest.raises(InvalidParameter, match=what):
        wdls(rng.standard_normal((6, 7)), rng.standard_normal(6), wxa, wqa, damping)


def test_batch_error_names_the_item(rng):
    J = rng.standard_normal((2, 3, 6, 7))
    J[1, 2, 0, 0] = np.nan
    with pytest.raises(InvalidInput, match=r"batch item \(1, 2\): J contains NaN"):
        wdls(J, np.ones(6), np.ones(6), np.ones(7), 0.1)
    with pytest.raises(InvalidParameter, match=r"batch item \(1,\): damping"):
        wdls(J[0], np.ones(6), np.ones(6), np.ones(7), np.array([0.1, -1.0, 0.1]))


def test_non_numeric_input():
    with pytest.raises(InvalidInput, match="J must be a numeric array"):
        wdls([["a"] * 7] * 6, np.ones(6), np.ones(6), np.ones(7), 0.1)


def test_errors_share_the_base_class():
    for exc in (InvalidInput, InvalidParameter, SolverError):
        assert issubclass(exc, RobustikError)


def test_kernel_codes(rng):
    J = rng.standard_normal((6, 7))
    dx, wx, wq, nov = np.ones(6), np.ones(6), np.ones(7), np.zeros(0)
    work = np.empty(wdls_work_size(6, 7))
    out = np.full(7, np.nan)
    assert wdls_into(J, dx, wx, wq, 0.1, nov, False, out, work[:-1]) == WDLS_BAD_SHAPE
    np.testing.assert_array_equal(out, 0.0)  # never garbage
    assert wdls_into(J, dx, wx, wq, 0.1, nov, True, out, work) == WDLS_BAD_SHAPE  # v too short
    assert wdls_into(J, dx, wx, wq, -0.1, nov, False, out, work) == WDLS_BAD_PARAMETER
    Jn = J.copy()
    Jn[1, 1] = np.nan
    out[:] = np.nan
    assert wdls_into(Jn, dx, wx, wq, 0.1, nov, False, out, work) == WDLS_BAD_INPUT
    np.testing.assert_array_equal(out, 0.0)
    # n < m at damping 0 is floored; its transpose (full row rank) is not.
    assert wdls_into(J[:, :4].copy(), dx, wx, wq[:4], 0.0, nov, False, out[:4], work) == WDLS_FLOORED
    assert wdls_into(J[:, :4].T.copy(), dx[:4], wx[:4], wq[:6], 0.0, nov, False, out[:6], work) == WDLS_OK


# --- L D L^T figures of equation (20) ------------------------------------------------------------


def explicit_ldl(P):
    C = np.linalg.cholesky(P)
    d = np.diag(C)
    L = C / d[None, :]
    D = d**2
    np.testing.assert_allclose(L @ np.diag(D) @ L.T, P, rtol=1e-12, atol=1e-12)
    return np.max(np.sum(np.abs(L), axis=1)), D.max(), D.min()


@pytest.mark.parametrize(("m", "n"), [(6, 7), (6, 6), (3, 5), (6, 4)])
def test_ldl_measures_match_an_explicit_factorisation(rng, m, n):
    for _ in range(10):
        J = rng.standard_normal((m, n))
        wx, wq = rng.uniform(0.5, 2, m), rng.uniform(0.2, 1, n)
        damping = float(rng.choice([1e-2, 0.1, 1.0]))
        Jw = wx[:, None] * J * wq
        want = explicit_ldl(Jw @ Jw.T + damping * np.eye(m))
        np.testing.assert_allclose(ldl_measures(J, wx, wq, damping), want, rtol=1e-10)
    # Unit weights: the paper's J J^T + alpha I.
    J = rng.standard_normal((m, n))
    np.testing.assert_allclose(
        ldl_measures(J, np.ones(m), np.ones(n), 0.3), explicit_ldl(J @ J.T + 0.3 * np.eye(m)), rtol=1e-10
    )


def test_factor_measures_are_a_byproduct_of_the_solve(rng):
    m, n = 6, 7
    J = rng.standard_normal((m, n))
    wx, wq = rng.uniform(0.5, 2, m), rng.uniform(0.2, 1, n)
    work = np.empty(wdls_work_size(m, n))
    out, meas, meas2 = np.empty(n), np.empty(3), np.empty(3)
    assert wdls_into(J, rng.standard_normal(m), wx, wq, 0.05, np.zeros(0), False, out, work) == WDLS_OK
    factor_measures(work, m, n, meas)
    assert ldl_measures_into(J, wx, wq, 0.05, np.empty(wdls_work_size(m, n)), meas2) == WDLS_OK
    np.testing.assert_array_equal(meas, meas2)
    np.testing.assert_array_equal(meas, ldl_measures(J, wx, wq, 0.05))


def test_ldl_measures_at_a_singularity_are_finite(rng):
    J = random_jacobian(rng, 6, 7, rank=4)
    zeta, d_g, d_s = ldl_measures(J, np.ones(6), np.ones(7), 0.0)
    assert np.isfinite(zeta)
    assert 0.0 < d_s < 1e-9 * d_g  # floor-damped: tiny but positive


def test_ldl_measures_bad_input(rng):
    with pytest.raises(InvalidInput, match="J \\(6, 7\\), wx \\(5,\\)"):
        ldl_measures(np.ones((6, 7)), np.ones(5), np.ones(7), 0.1)
    J = np.ones((6, 7))
    J[0, 0] = np.inf
    with pytest.raises(InvalidInput, match="J contains NaN or inf"):
        ldl_measures(J, np.ones(6), np.ones(7), 0.1)
    with pytest.raises(InvalidParameter, match="damping"):
        ldl_measures(np.ones((6, 7)), np.ones(6), np.ones(7), -1.0)


# --- calling the kernel from other compiled code -------------------------------------------------


@nb.njit(cache=False)
def _many_steps(J, dxs, wx, wq, damping, out, work):
    nov = np.zeros(0)
    worst = 0
    for b in range(dxs.shape[0]):
        code = wdls_into(J, dxs[b], wx, wq, damping, nov, False, out[b], work)
        worst = min(worst, code)
    return worst


def test_kernel_is_callable_from_njit_code(rng):
    J = rng.standard_normal((6, 7))
    dxs = rng.standard_normal((4, 6))
    wx, wq = np.ones(6), rng.uniform(0.2, 1, 7)
    out = np.empty((4, 7))
    assert _many_steps(J, dxs, wx, wq, 0.1, out, np.empty(wdls_work_size(6, 7))) == 0
    np.testing.assert_array_equal(out, wdls(J, dxs, wx, wq, 0.1))


def test_package_exports():
    import importlib

    import robustik

    # The package attribute robustik.wdls is the function; the module is reached through importlib
    # (or `from robustik.wdls import ...`).
    wdls_module = importlib.import_module("robustik.wdls")
    assert robustik.wdls is wdls_module.wdls
    for name in ("wdls", "wdls_info", "ldl_measures", "WdlsInfo"):
        assert name in robustik.__all__
        assert getattr(robustik, name) is getattr(wdls_module, name)
