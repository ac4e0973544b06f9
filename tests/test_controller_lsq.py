"""The controller's bounded solve against scipy's bounded least squares on the same problems."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from robustik import InvalidInput
from robustik.controller.lsq import AT_LOWER, AT_UPPER, FIXED, FREE, bounded_lsq


def _problem(rng, n, alpha, rank_deficient=False, width=1.0):
    G = rng.normal(size=(6, n)) * rng.uniform(0.1, 3.0, n)
    if rank_deficient:
        G[:, -1] = G[:, 0]
    b = rng.normal(size=6)
    A = np.vstack([G, np.sqrt(alpha) * np.eye(n)])
    rhs = np.concatenate([b, np.zeros(n)])
    free = np.linalg.lstsq(A, rhs, rcond=None)[0]
    size = np.abs(free).max()
    centre = free + rng.normal(size=n) * size * rng.uniform(0.0, 1.5)
    half = rng.uniform(0.05, 2.0, n) * size * width
    return G, b, A, rhs, centre - half, centre + half


def _cost(A, rhs, x):
    return float(np.sum((A @ x - rhs) ** 2))


@pytest.mark.parametrize("n", [3, 5, 6, 7, 8])
@pytest.mark.parametrize("alpha", [1e-3, 0.1])
def test_damped_minimiser_matches_scipy(n, alpha, rng):
    # With damping the minimiser is unique: the same point.
    for _ in range(150):
        G, b, A, rhs, lo, hi = _problem(rng, n, alpha)
        z, state, _ = bounded_lsq(G, b, alpha, lo, hi)
        ref = lsq_linear(A, rhs, bounds=(lo, hi), method="bvls", tol=1e-15)
        assert np.all(z >= lo) and np.all(z <= hi)
        np.testing.assert_allclose(z, ref.x, rtol=0, atol=1e-9 * (1 + np.abs(ref.x).max()))
        # The states say where each variable is.
        np.testing.assert_array_equal(z[state == AT_LOWER], lo[state == AT_LOWER])
        np.testing.assert_array_equal(z[state == AT_UPPER], hi[state == AT_UPPER])
        inside = state == FREE
        assert np.all((z[inside] > lo[inside]) & (z[inside] < hi[inside]))


@pytest.mark.parametrize("n", [3, 6, 7, 8])
@pytest.mark.parametrize("rank_deficient", [False, True])
def test_undamped_minimum_matches_scipy(n, rank_deficient, rng):
    # Without damping the minimiser need not be unique (n > 6, or a rank-deficient G): the same
    # minimum, to the accuracy that the damping floor leaves where G is rank deficient: the floor
    # epsilon (1e-12 of the largest diagonal entry, at most ||G||_F^2) costs at most epsilon ||z||^2.
    for _ in range(150):
        G, b, A, rhs, lo, hi = _problem(rng, n, 0.0, rank_deficient)
        z, _, _ = bounded_lsq(G, b, 0.0, lo, hi)
        ref = lsq_linear(A, rhs, bounds=(lo, hi), method="bvls", tol=1e-15)
        assert np.all(z >= lo) and np.all(z <= hi)
        floor = 1e-12 * max(1.0, float(np.sum(G * G)))
        assert _cost(A, rhs, z) <= _cost(A, rhs, ref.x) + 1e-14 * float(b @ b) + 2 * floor * float(z @ z)


def test_inside_the_box_it_is_the_paper_solution_and_one_solve(rng):
    from robustik.wdls import wdls

    G = rng.normal(size=(6, 7))
    b = rng.normal(size=6)
    expected = wdls(G, b, np.ones(6), np.ones(7), 0.0)  # (17), the least-norm solution
    z, state, solves = bounded_lsq(G, b, 0.0, expected - 1.0, expected + 1.0)
    np.testing.assert_allclose(z, expected, rtol=1e-12, atol=1e-14)
    assert solves == 1 and np.all(state == FREE)


def test_coinciding_bounds_fix_a_variable(rng):
    G, b = rng.normal(size=(6, 6)), rng.normal(size=6)
    lo, hi = -np.ones(6), np.ones(6)
    lo[2] = hi[2] = 0.25
    z, state, _ = bounded_lsq(G, b, 1e-3, lo, hi)
    assert state[2] == FIXED and z[2] == 0.25
    A = np.vstack([G, np.sqrt(1e-3) * np.eye(6)])
    keep = [0, 1, 3, 4, 5]
    rest = lsq_linear(
        A[:, keep],
        np.concatenate([b, np.zeros(6)]) - A[:, 2] * 0.25,
        bounds=(lo[keep], hi[keep]),
        method="bvls",
    )
    np.testing.assert_allclose(z[keep], rest.x, atol=1e-9)


def test_bad_input_is_refused():
    G = np.eye(6)
    with pytest.raises(InvalidInput):
        bounded_lsq(G, np.ones(6), 0.0, np.ones(6), np.zeros(6))  # empty box
    with pytest.raises(InvalidInput):
        bounded_lsq(G, np.ones(5), 0.0, -np.ones(6), np.ones(6))
    with pytest.raises(InvalidInput):
        bounded_lsq(G, np.ones(6), 0.0, np.full(6, -np.inf), np.ones(6))


@pytest.mark.parametrize("n", [7, 8])
@pytest.mark.parametrize("alpha", [0.0, 1e-3])
def test_a_factor_given_is_the_first_solves(n, alpha, rng):
    # The controller hands the solve the factor of G G^T + alpha I that its foresight formed; with
    # numpy's factor in its place the minimiser is scipy's, and a wrong factor is visibly used.
    from robustik.controller.lsq import bounded_lsq_into, lsq_work_size

    m = max(6, n)
    for _ in range(60):
        G, b, A, rhs, lo, hi = _problem(rng, n, alpha)
        ref = lsq_linear(A, rhs, bounds=(lo, hi), method="bvls", tol=1e-15)
        for scale, matches in ((1.0, True), (2.0, False)):
            work = np.zeros(lsq_work_size(6, n))
            L = np.linalg.cholesky(scale * (G @ G.T) + alpha * np.eye(6))
            work[m * m : m * m + 36] = L.ravel()
            z, state, index = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
            solves = bounded_lsq_into(G, b, alpha, lo, hi, z, state, index, work, True)
            assert solves >= 1 and np.all(z >= lo) and np.all(z <= hi)
            # (undamped, with more columns than rows, the minimum is unique but not the minimiser)
            excess = _cost(A, rhs, z) - _cost(A, rhs, ref.x)
            if matches:
                assert excess <= 1e-12 * (1.0 + float(b @ b))
                if alpha > 0.0:
                    np.testing.assert_allclose(z, ref.x, rtol=0, atol=1e-9 * (1 + np.abs(ref.x).max()))
            elif solves == 1:  # (a later solve forms its own factor)
                assert excess > 1e-6 * float(b @ b)


@pytest.mark.parametrize("k", [3, 5, 6])
def test_the_foresights_factor_is_the_one_the_solve_forms(k, rng):
    # The controller's redundant step hands the solve the factor that the foresight formed on the
    # same rows and weights (foresight._factor_rows): undamped, the solve must come out bit for bit
    # as when it forms its own (with a joint fixed, where it forms its own anyway).
    from robustik.controller.foresight import _factor_rows, foresight_work_size
    from robustik.controller.lsq import bounded_lsq_into, lsq_work_size

    n = 7
    m = max(k, n)
    for trial in range(80):
        J = rng.normal(size=(k, n))
        wx = rng.uniform(0.5, 2.0, k)
        wq = rng.uniform(0.2, 1.0, n) if trial % 2 else np.ones(n)
        if trial % 7 == 0:
            J[:, -1] = J[:, 0]  # rank deficient: the floor
        G = np.empty((k, n))
        for i in range(k):
            for j in range(n):
                G[i, j] = wx[i] * J[i, j] * wq[j]
        b = rng.normal(size=k)
        lo, hi = -rng.uniform(0.05, 1.0, n), rng.uniform(0.05, 1.0, n)
        if trial % 5 == 0:
            lo[3] = hi[3] = 0.1
        fw = np.zeros(foresight_work_size(n))
        _factor_rows(J, wx, wq, fw)
        results = []
        for factored in (False, True):
            work = np.zeros(lsq_work_size(k, n))
            if factored:
                work[m * m : m * m + k * k] = fw[k * n + k * k : k * n + 2 * k * k]
            z, state, index = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
            solves = bounded_lsq_into(G, b, 0.0, lo, hi, z, state, index, work, factored)
            results.append((z, state, solves))
        (z0, s0, n0), (z1, s1, n1) = results
        assert n0 == n1 and np.array_equal(s0, s1) and np.array_equal(z0, z1)


@pytest.mark.parametrize("n", [3, 6, 7, 8])
@pytest.mark.parametrize("alpha", [0.0, 1e-3, 0.1])
def test_a_warm_start_reaches_the_same_minimiser(n, alpha, rng):
    # The controller starts each cycle's search from the states the last one ended with: from any
    # states the search must reach scipy's minimiser (damped: unique) or its minimum (undamped).
    states = np.array([AT_LOWER, FREE, AT_UPPER, FIXED])
    searched = 0
    for _ in range(120):
        G, b, A, rhs, lo, hi = _problem(rng, n, alpha)
        fixed = rng.random() < 0.2
        if fixed:  # (a variable fixed now, whatever the warm states say of it)
            lo[0] = hi[0] = 0.5 * (lo[0] + hi[0])
            # (scipy takes no empty interval: the cold start, which matches it elsewhere)
            ref = SimpleNamespace(x=bounded_lsq(G, b, alpha, lo, hi)[0])
        else:
            ref = lsq_linear(A, rhs, bounds=(lo, hi), method="bvls", tol=1e-15)
        warm = rng.choice(states, size=n)
        z, state, solves = bounded_lsq(G, b, alpha, lo, hi, warm=warm)
        searched += solves > 1
        assert np.all(z >= lo) and np.all(z <= hi)
        if alpha > 0.0:
            np.testing.assert_allclose(z, ref.x, rtol=0, atol=1e-9 * (1 + np.abs(ref.x).max()))
        else:
            floor = 1e-12 * max(1.0, float(np.sum(G * G)))
            assert _cost(A, rhs, z) <= _cost(A, rhs, ref.x) + 1e-14 * float(b @ b) + 2 * floor * float(z @ z)
        np.testing.assert_array_equal(z[state == AT_LOWER], lo[state == AT_LOWER])
        np.testing.assert_array_equal(z[state == AT_UPPER], hi[state == AT_UPPER])
    assert searched > 60  # (most of these boxes hold the unconstrained minimiser out)


def test_a_warm_start_saves_free_solves_and_an_empty_one_is_the_cold_start(rng):
    # Started from the states of the solution itself the search takes fewer free solves on average
    # (on single problems it may take more: over 60 seeds the mean saving was at least 0.23 solves),
    # and from those of the problem with the task reversed (a command turning back) it still
    # reaches the same minimiser (damped: unique); a warm start that holds nothing (after a reset,
    # or after a cycle inside the box) is the cold start, bit for bit.
    cold, warm = [], []
    for trial in range(300):
        n = 6 + trial % 2
        G, b, _, _, lo, hi = _problem(rng, n, 1e-3)
        z0, state0, solves0 = bounded_lsq(G, b, 1e-3, lo, hi)
        if solves0 == 1:
            continue  # (inside the box: no search)
        z, _, solves = bounded_lsq(G, b, 1e-3, lo, hi, warm=state0)
        np.testing.assert_allclose(z, z0, rtol=0, atol=1e-12 * (1 + np.abs(z0).max()))
        cold.append(solves0)
        warm.append(solves)
        zr, _, _ = bounded_lsq(G, -b, 1e-3, lo, hi)
        z, _, _ = bounded_lsq(G, -b, 1e-3, lo, hi, warm=state0)
        np.testing.assert_allclose(z, zr, rtol=0, atol=1e-12 * (1 + np.abs(zr).max()))
        z, state, solves = bounded_lsq(G, b, 1e-3, lo, hi, warm=np.full(n, FREE))
        np.testing.assert_array_equal(z, z0)
        np.testing.assert_array_equal(state, state0)
        assert solves == solves0
    assert len(cold) > 100
    assert np.mean(warm) < np.mean(cold) - 0.1


def test_a_bad_warm_start_is_refused():
    G = np.eye(6)
    for warm in (np.zeros(5, dtype=np.int64), np.full(6, 3), np.zeros(6)):
        with pytest.raises(InvalidInput):
            bounded_lsq(G, np.ones(6), 0.0, -np.ones(6), np.ones(6), warm=warm)
    # (the kernel itself refuses warm states of another length)
    from robustik.controller.lsq import bounded_lsq_into, lsq_work_size

    z, state, index = np.empty(6), np.empty(6, dtype=np.int64), np.empty(6, dtype=np.int64)
    work = np.empty(lsq_work_size(6, 6))
    args = (G, np.ones(6), 0.0, -np.ones(6), np.ones(6), z, state, index, work, False)
    assert bounded_lsq_into(*args, np.zeros(5, dtype=np.int64)) == -1
    assert bounded_lsq_into(*args, np.zeros(6, dtype=np.int64)) >= 1
