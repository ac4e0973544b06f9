"""Damping and weighting schemes: the paper's (22)-(29), SingularValues, and the classic (19)-(21)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import pytest

from robustik import InvalidInput, InvalidParameter, Robot, robots
from robustik.model.kinematics import chain_single
from robustik.robots.singularities import puma560_regions
from robustik.schemes import (
    AxisAngle,
    ChanLawrence,
    Constant,
    Mayorga,
    NakamuraHanafusa,
    Paper,
    Scheme,
    SingularityRegion,
    SingularValues,
    Undamped,
    combine_into,
    default_task_weights,
    manipulability,
    region_distances,
    scheme_update_into,
)
from robustik.wdls import wdls
from singular_sets import SINGULAR

ALPHA0 = 0.02
WQ0S = 0.1
WQ0L = 0.01

# --- helpers ------------------------------------------------------------------------------------


def limit_margin(robot: Robot, q: np.ndarray) -> np.ndarray:
    return np.minimum(robot.upper - q, q - robot.lower)


def free_configurations(scheme: Paper, rng: np.random.Generator, count: int, skip: str | None = None):
    """Configurations well outside every region (except ``skip``) and every limit region."""
    robot = scheme.robot
    edges = np.array([r.edge for r in scheme.regions])
    keep = np.array([r.name != skip for r in scheme.regions])
    out = []
    while len(out) < count:
        q = robot.random_q(rng)
        if skip is not None:
            q = SINGULAR[robot.name](q, skip)
        d = region_distances(robot, scheme.regions, q)
        if np.all(d[keep] > 1.5 * edges[keep]) and np.all(limit_margin(robot, q) > 2 * math.radians(10)):
            out.append(q)
    return out


class PaperOracle:
    """Equations (22)-(29) written again, plainly, from the paper's text.

    With ``directional`` the weights of (23) use the direction-aware ramp u_s (the extension of
    :func:`robustik.schemes.equations.singular_ramp`) instead of d / d0s; ``alpha0l`` is the damping
    of (27) at a limit (the paper uses alpha0 for both); ``rise`` the limit ramps' rise per step as a
    fraction of du (the paper's: 1).
    """

    def __init__(
        self,
        robot,
        edges,
        sets,
        d0l,
        du,
        alpha0=ALPHA0,
        wq0s=WQ0S,
        wq0l=WQ0L,
        directional=False,
        alpha0l=None,
        rise=1.0,
    ):
        self.lo, self.hi = robot.lower, robot.upper
        self.edges, self.sets, self.d0l, self.du = edges, sets, d0l, du
        self.alpha0, self.wq0s, self.wq0l = alpha0, wq0s, wq0l
        self.alpha0l = alpha0 if alpha0l is None else alpha0l
        self.directional = directional
        self.rise = rise
        self.u = np.ones(robot.n)
        self.us = np.ones(len(edges))
        self.d_prev = [None] * len(edges)

    def step(self, q, dq_old, distances):
        n = len(q)
        alphas = [0.0]
        w = np.ones(n)
        for j, (d, d0, joints) in enumerate(zip(distances, self.edges, self.sets, strict=True)):
            ratio = min(d / d0, 1.0)
            if self.directional and self.d_prev[j] is not None:
                if d < self.d_prev[j] - 1e-9 * d0:  # approaching (beyond a deadband of 1e-9 d0s)
                    self.us[j] = max(self.us[j] - self.du, ratio)
                else:  # receding or standing still
                    self.us[j] = max(min(self.us[j] + self.du, 1.0), ratio)
            else:
                self.us[j] = ratio
            self.d_prev[j] = d
            if d < d0:
                alphas.append(self.alpha0 * (1 - (d / d0) ** 2))
            if self.us[j] < 1.0:
                for i in joints:
                    w[i] = min(w[i], self.wq0s + (1 - self.wq0s) * self.us[j])
        for i in range(n):
            dl = self.hi[i] - q[i] if dq_old[i] >= 0 else q[i] - self.lo[i]
            dl = max(dl, 0.0)
            if dl < self.d0l:
                self.u[i] = max(self.u[i] - self.du, dl / self.d0l)
            else:
                self.u[i] = min(self.u[i] + self.rise * self.du, 1.0)
            alphas.append(self.alpha0l * (1 - self.u[i] ** 2))
            w[i] = min(w[i], self.wq0l + (1 - self.wq0l) * self.u[i])
        return max(alphas), w


def weighted_dls(J, dx, wx, wq, alpha):
    """Independent oracle: the minimiser of ||Wx (dx - J dq)||^2 + alpha ||Wq^-1 dq||^2 by lstsq."""
    n = J.shape[1]
    A = np.vstack([wx[:, None] * J, math.sqrt(alpha) * np.diag(1.0 / wq)])
    b = np.concatenate([wx * dx, np.zeros(n)])
    return np.linalg.lstsq(A, b, rcond=None)[0]


# --- the paper's scheme: the promises of section 6.1 --------------------------------------------


@pytest.mark.parametrize("make", [robots.puma560, robots.ur5])
def test_paper_is_exact_away_from_singularities_and_limits(make, rng):
    robot = make()
    scheme = Paper(robot)
    for q in free_configurations(scheme, rng, 20):
        J = robot.jacobian(q)
        damping, wq = scheme.update(q, J, np.zeros(6), rng.normal(size=6))
        assert damping == 0.0
        assert np.all(wq == 1.0)
        dx = J @ rng.normal(scale=0.01, size=6)  # a reachable task step
        dq = wdls(J, dx, scheme.wx, wq, damping)
        np.testing.assert_allclose(J @ dq, dx, rtol=0, atol=1e-12 * max(1.0, np.abs(dx).max()))


@pytest.mark.parametrize("make", [robots.puma560, robots.ur5])
@pytest.mark.parametrize("which", ["wrist", "elbow", "shoulder"])
def test_paper_at_each_singularity(make, which, rng):
    robot = make()
    scheme = Paper(robot)
    region = next(r for r in scheme.regions if r.name == which)
    others = [i for i in range(robot.n) if i not in region.joints]
    for q in free_configurations(scheme, rng, 5, skip=which):
        scheme.reset()
        damping, wq = scheme.update(q, robot.jacobian(q), np.zeros(6))
        assert damping == pytest.approx(ALPHA0, rel=1e-12)
        np.testing.assert_allclose(wq[list(region.joints)], WQ0S, atol=1e-10)
        assert np.all(wq[others] == 1.0)
        # The damped, weighted step stays bounded: at most 1 / (2 sqrt(alpha0)) per weighted unit.
        dx = rng.normal(size=6)
        dq = wdls(robot.jacobian(q), dx, scheme.wx, wq, damping)
        assert np.linalg.norm(dq / wq) <= np.linalg.norm(scheme.wx * dx) / (2 * math.sqrt(ALPHA0)) + 1e-9


@pytest.mark.parametrize("which, joint", [("wrist", 4), ("elbow", 2), ("shoulder", 1)])
def test_paper_changes_continuously_across_a_region_edge(which, joint, rng):
    robot = robots.puma560()
    scheme = Paper(robot)
    r = scheme.region_names.index(which)
    region = scheme.regions[r]
    q0 = free_configurations(scheme, rng, 1, skip=which)[0]
    # Sweep the crossing joint so that the distance goes from 0 through the edge to 1.6 edges.
    sweep = np.linspace(0.0, 0.6, 3001)
    d, alpha, w = [], [], []
    for t in sweep:
        q = q0.copy()
        q[joint] += t
        scheme.reset()
        scheme.update(q, None, None)
        # This region's own terms; the step's are their max / min with the others (also continuous).
        d.append(scheme.distances[r])
        alpha.append(scheme.region_damping[r])
        w.append(scheme.region_weights[r, region.joints[0]])
    d, alpha, w = np.array(d), np.array(alpha), np.array(w)
    assert d.min() < 1e-9 and d.max() > 1.2 * region.edge
    # Inside: equations (22) and (23); outside: exactly 0 and 1.
    inside = d < region.edge
    np.testing.assert_allclose(alpha[inside], ALPHA0 * (1 - (d[inside] / region.edge) ** 2), rtol=1e-12)
    np.testing.assert_allclose(w[inside], WQ0S + (1 - WQ0S) * d[inside] / region.edge, rtol=1e-12)
    assert np.all(alpha[~inside] == 0.0) and np.all(w[~inside] == 1.0)
    # Continuity: neighbouring samples differ by at most the slope bound times the distance step.
    dd = np.abs(np.diff(d))
    assert np.all(np.abs(np.diff(alpha)) <= 2 * ALPHA0 / region.edge * dd + 1e-15)
    assert np.all(np.abs(np.diff(w)) <= (1 - WQ0S) / region.edge * dd + 1e-15)
    crossings = np.flatnonzero(np.diff(inside.astype(int)))
    assert len(crossings) >= 1

    def terms(t):
        q = q0.copy()
        q[joint] += t
        scheme.update(q, None, None)
        return scheme.distances[r], scheme.region_damping[r], scheme.region_weights[r, region.joints[0]]

    for k in crossings:
        # Bisect for the joint value where the distance crosses the edge; the terms agree on both sides.
        a, b = sweep[k], sweep[k + 1]
        inside_at_a = terms(a)[0] < region.edge
        for _ in range(60):
            mid = 0.5 * (a + b)
            if (terms(mid)[0] < region.edge) == inside_at_a:
                a = mid
            else:
                b = mid
        _, alpha_a, w_a = terms(a)
        _, alpha_b, w_b = terms(b)
        assert abs(alpha_a - alpha_b) < 1e-12 and abs(w_a - w_b) < 1e-12
        assert max(alpha_a, alpha_b) < 1e-12 and min(w_a, w_b) > 1 - 1e-12


@pytest.mark.parametrize("directional", [False, True], ids=["literal-23", "directional"])
def test_paper_matches_an_independent_implementation_along_a_random_walk(directional, rng):
    robot = robots.puma560()
    regions = puma560_regions()
    scheme = Paper(
        robot,
        regions,
        limit_region=0.3,
        ramp_step=0.1,
        directional_weights=directional,
        limit_damping_max=0.07,
    )
    oracle = PaperOracle(
        robot,
        [r.edge for r in regions],
        [r.joints for r in regions],
        0.3,
        0.1,
        directional=directional,
        alpha0l=0.07,
        rise=0.5,
    )
    # Start next to the limits, so that ramps fall and rise, and regions are entered and left.
    q = np.where(rng.random(6) < 0.5, robot.lower + 0.05, robot.upper - 0.05)
    q[4] = 0.05  # near the wrist singularity
    dq = None
    seen_inside, seen_ramp, seen_above = False, False, False
    for _ in range(400):
        damping, wq = scheme.update(q, None, None, dq)
        expected_damping, expected_wq = oracle.step(
            q, np.zeros(6) if dq is None else dq, region_distances(robot, regions, q)
        )
        assert damping == pytest.approx(expected_damping, rel=1e-12, abs=1e-16)
        np.testing.assert_allclose(wq, expected_wq, rtol=1e-12)
        np.testing.assert_allclose(scheme.ramps, oracle.u, rtol=1e-12)
        # The weights of (23) are never below the printed ones, and differ from them only with the
        # direction-aware ramp.
        ratio = np.minimum(scheme.distances / [r.edge for r in regions], 1.0)
        literal = np.where(ratio < 1.0, WQ0S + (1 - WQ0S) * ratio, 1.0)
        for r, region in enumerate(regions):
            got = scheme.region_weights[r, list(region.joints)]
            assert np.all(got >= literal[r] - 1e-15)
            seen_above |= bool(np.any(got > literal[r] + 1e-9))
        seen_inside |= bool(np.any(scheme.region_damping > 0))
        seen_ramp |= bool(np.any((scheme.ramps > 0) & (scheme.ramps < 1)))
        dq = rng.normal(scale=0.08, size=6)
        q = np.clip(q + dq, robot.lower, robot.upper)
    assert seen_inside and seen_ramp
    assert seen_above == directional


def test_directional_weights_follow_the_distance_down_and_ramp_back_up(planar_2r):
    edge, du = 0.2, 0.05
    region = SingularityRegion("elbow", lambda q: abs(q[1]), edge, (0, 1))
    scheme = Paper(planar_2r, [region], ramp_step=du, limit_region=0.01)
    literal = Paper(planar_2r, [region], ramp_step=du, limit_region=0.01, directional_weights=False)

    def update(d):
        q = np.array([0.0, d])
        a = scheme.update(q, None, None)
        b = literal.update(q, None, None)
        u = scheme.region_ramps[0]
        assert a[0] == b[0]  # the damping (22) is a function of the distance alone
        assert scheme.region_damping[0] == (ALPHA0 * (1 - (d / edge) ** 2) if d < edge else 0.0)
        np.testing.assert_allclose(scheme.joint_weights, WQ0S + (1 - WQ0S) * u if u < 1 else 1.0, rtol=1e-15)
        assert np.all(scheme.joint_weights >= literal.joint_weights)  # never below the printed (23)
        return u

    # First update after a reset: the printed (23), u_s = d / d0s.
    assert update(0.15) == pytest.approx(0.75)
    # Approaching: u_s = max(u_s - du, d / d0s), so it follows the distance down.
    expected = 0.75
    for d in np.linspace(0.14, 0.02, 13):
        expected = max(expected - du, d / edge)
        assert update(d) == pytest.approx(expected, abs=1e-12)
    assert expected == pytest.approx(0.1)
    # Standing still (an arm converged onto the singularity): u_s rises by du per update to exactly 1,
    # the weights to exactly 1, while the damping stays that of the distance.
    for k in range(1, 25):
        u = update(0.02)
        assert u == pytest.approx(min(0.1 + k * du, 1.0), abs=1e-12)
    assert u == 1.0 and np.all(scheme.joint_weights == 1.0) and scheme.damping > 0.0
    # Approaching again: it falls, by du per update, never below d / d0s.
    assert update(0.019) == pytest.approx(0.95)
    # Receding: it rises by du per update; outside the region everything is exactly 1 and 0.
    for d in (0.05, 0.1, 0.15):
        update(d)
    assert scheme.region_ramps[0] == 1.0
    update(0.25)
    assert scheme.damping == 0.0 and np.all(scheme.joint_weights == 1.0)
    # A jump away faster than du per update: u_s is never below d / d0s.
    scheme.reset()
    update(0.01)
    assert update(0.19) == pytest.approx(0.95)
    # The printed (23) stays available: standing still keeps the weights of the distance.
    literal.reset()
    for _ in range(30):
        literal.update(np.array([0.0, 0.02]), None, None)
    np.testing.assert_allclose(literal.joint_weights, WQ0S + (1 - WQ0S) * 0.1, rtol=1e-15)


def test_limit_damping_default_is_derived_from_the_joint_stiffness():
    from robustik.schemes.base import typical_joint_stiffness

    for make in (robots.puma560, robots.ur5):
        robot = make()
        scheme = Paper(robot)
        wx = default_task_weights(robot)
        # Independent oracle: c_perp_i^2 = 1 / (H^-1)_ii, H = J^T Wx^2 J, median over joints and samples.
        Q = robot.random_q(np.random.default_rng(0), 256)
        G = wx[None, :, None] * robot.jacobian(Q)
        H = np.einsum("bki,bkj->bij", G, G)
        c2 = 1.0 / np.diagonal(np.linalg.inv(H), axis1=1, axis2=2)
        assert typical_joint_stiffness(robot, wx) == pytest.approx(np.median(c2), rel=1e-9)
        assert scheme.limit_damping_max == pytest.approx(max(ALPHA0, np.median(c2) / 3.0), rel=1e-9)
        assert 0.05 < scheme.limit_damping_max < 0.5
        assert SingularValues(robot).limit_damping_max == scheme.limit_damping_max
        assert Paper(robot, limit_damping_max=0.3).limit_damping_max == 0.3
    # A redundant arm: the other joints can take over any joint's motion; the paper's alpha0.
    assert typical_joint_stiffness(robots.panda(), default_task_weights(robots.panda())) == 0.0
    assert SingularValues(robots.panda()).limit_damping_max == ALPHA0
    # Task weights other than the six of (30): not derived.
    assert Paper(robots.planar((1.0, 0.7)), regions=(), task_weights=np.ones(2)).limit_damping_max == ALPHA0


def test_limit_and_singularity_damping_are_separate(arm):
    region = SingularityRegion("elbow", lambda q: abs(q[1]), 0.2, (1,))
    scheme = Paper(arm, [region], limit_region=0.2, damping_max=0.01, limit_damping_max=0.3)
    for _ in range(30):  # joint 0 at its upper limit, moving up; the elbow at its singularity
        damping, wq = scheme.update(np.array([1.0, 0.0]), None, None, np.array([1.0, 0.0]))
    assert scheme.limit_damping[0] == 0.3 and scheme.region_damping[0] == 0.01
    assert damping == 0.3 and wq[0] == WQ0L


# --- the joint-limit ramps -----------------------------------------------------------------------


@pytest.fixture
def arm() -> Robot:
    return robots.planar((1.0, 0.7), limit=1.0)


@pytest.mark.parametrize("rise", [1.0, 0.5])
def test_ramp_falls_towards_a_limit_and_rises_away(arm, rise):
    scheme = Paper(
        arm, regions=(), limit_region=0.2, ramp_step=0.05, ramp_rise=rise, limit_damping_max=ALPHA0
    )
    q = np.array([1.0 - 0.1, 0.0])  # joint 0 halfway into its upper limit region: d / d0l = 0.5
    up = np.array([1e-3, 0.0])
    expected = 1.0
    for _ in range(15):
        expected = max(expected - 0.05, 0.5)
        damping, wq = scheme.update(q, None, None, up)
        assert scheme.ramps[0] == pytest.approx(expected, abs=1e-12)
        assert wq[0] == pytest.approx(WQ0L + (1 - WQ0L) * expected, abs=1e-12)
        assert damping == pytest.approx(ALPHA0 * (1 - expected**2), abs=1e-15)
        assert scheme.limit_damping[0] == damping
        assert scheme.ramps[1] == 1.0 and wq[1] == 1.0  # joint 1 is far from its limits
    assert expected == pytest.approx(0.5)
    # Moving away: the distance is to the lower limit, far away; u rises by ramp_rise * du per step
    # (the paper's du with ramp_rise = 1) to exactly 1.
    for _ in range(round(12 / rise)):
        expected = min(expected + rise * 0.05, 1.0)
        damping, wq = scheme.update(q, None, None, -up)
        assert scheme.ramps[0] == pytest.approx(expected, abs=1e-12)
    assert scheme.ramps[0] == 1.0 and damping == 0.0 and np.all(wq == 1.0)


def test_ramp_settles_down_when_the_direction_alternates(arm):
    # A joint next to its limit whose solution points towards it and away on alternate cycles: with
    # the paper's equal steps its ramp (and so its weight and damping) swings by du every cycle for
    # as long as that lasts; with a slower rise it drifts down to d / d0l and stays there.
    q = np.array([1.0 - 0.01, 0.0])  # d / d0l = 0.05
    ramps = {}
    for rise in (1.0, 0.5):
        scheme = Paper(arm, regions=(), limit_region=0.2, ramp_step=0.05, ramp_rise=rise)
        history = []
        for k in range(120):  # (1 - 0.05) / (0.05 - 0.025) = 38 pairs of cycles to the floor
            scheme.update(q, None, None, np.array([1e-3 if k % 2 == 0 else -1e-3, 0.0]))
            history.append(scheme.ramps[0])
        ramps[rise] = np.array(history[-10:])
    assert np.all(np.abs(np.diff(ramps[1.0])) == pytest.approx(0.05))  # swinging: 0.95, 1, 0.95, ...
    assert np.min(ramps[0.5]) == pytest.approx(0.05) and np.max(ramps[0.5]) <= 0.05 + 0.025 + 1e-12


def test_ramp_is_symmetric_between_the_limits(arm):
    a = Paper(arm, regions=(), limit_region=0.2)
    b = Paper(arm, regions=(), limit_region=0.2)
    for d in (0.15, 0.1, 0.05, 0.0, 0.0):
        da, wa = a.update(np.array([1.0 - d, 0.0]), None, None, np.array([1.0, 0.0]))
        db, wb = b.update(np.array([-1.0 + d, 0.0]), None, None, np.array([-1.0, 0.0]))
        assert da == db and np.array_equal(wa, wb)


def test_ramp_jumps_up_to_the_distance_ratio_as_printed(arm):
    scheme = Paper(arm, regions=(), limit_region=0.2, ramp_step=0.05)
    up = np.array([1.0, 0.0])
    for _ in range(30):
        scheme.update(np.array([1.0 - 0.02, 0.0]), None, None, up)
    assert scheme.ramps[0] == pytest.approx(0.1)
    # Farther from the limit but still inside and still moving towards it: u = max(u - du, d / d0l).
    scheme.update(np.array([1.0 - 0.15, 0.0]), None, None, up)
    assert scheme.ramps[0] == pytest.approx(0.75)


def test_a_joint_beyond_its_limit_counts_as_at_it(arm):
    scheme = Paper(arm, regions=(), ramp_step=0.25, limit_damping_max=ALPHA0)
    for _ in range(5):
        damping, wq = scheme.update(np.array([1.05, 0.0]), None, None, np.array([1.0, 0.0]))
    assert scheme.ramps[0] == 0.0
    assert wq[0] == WQ0L and damping == ALPHA0


def test_continuous_joints_have_no_ramp(rng):
    robot = Robot.from_dh(
        a=[1.0, 0.7],
        d=[0.0, 0.0],
        alpha=[0.0, 0.0],
        joint_types=["continuous", "revolute"],
        lower=[0, -1],
        upper=[0, 1],
    )
    scheme = Paper(robot, regions=())
    for _ in range(50):
        q = np.array([rng.uniform(-10, 10), 0.99])
        _, wq = scheme.update(q, None, None, rng.normal(size=2))
        assert scheme.ramps[0] == 1.0 and wq[0] == 1.0
    assert scheme.limit_damping[0] == 0.0


def simulate(scheme, robot, q, target, steps, max_step=0.05):
    """A minimal teleoperation loop: position error, scheme, WDLS, clipping to the limits."""
    dq_prev = None
    history = []
    for _ in range(steps):
        T, J6 = robot.fk_jacobian(q)
        J = J6[:2]
        e = target - T[:2, 3]
        norm = np.linalg.norm(e)
        dx = e if norm <= max_step else e * (max_step / norm)
        damping, wq = scheme.update(q, J, dx, dq_prev)
        dq = wdls(J, dx, scheme.wx, wq, damping)
        command = q + dq
        q = np.clip(command, robot.lower, robot.upper)
        history.append((q.copy(), command.copy(), damping, wq.copy(), scheme.ramps.copy(), norm))
        dq_prev = dq
    return history


def test_a_joint_at_its_limit_leaves_it_when_the_solution_points_away(arm):
    scheme = Paper(arm, regions=(), task_weights=np.ones(2))
    hi = arm.upper[0]
    q = np.array([hi, 0.8])
    # Ramp joint 0 fully down, as if it had been pushed into its limit.
    for _ in range(25):
        scheme.update(q, None, None, np.array([1e-3, 0.0]))
    assert scheme.ramps[0] == 0.0 and scheme.joint_weights[0] == WQ0L
    target = arm.fk(np.array([0.4, 0.8]))[:2, 3]  # needs joint 0 to move down by 0.6 rad
    history = simulate(scheme, arm, q, target, 200)
    q0 = np.array([h[0][0] for h in history])
    assert q0[0] < hi  # the very first step already points away from the limit
    # No sticking: it leaves the limit within the time the ramp needs to rise (1 / du steps).
    left = int(np.argmax(q0 < hi - 0.01))
    assert 0 < left <= 25
    assert history[-1][4][0] == 1.0 and history[-1][2] == 0.0  # ramp back up, damping off
    assert history[-1][5] < 1e-9  # and the target is reached exactly


def test_a_joint_pushed_into_its_limit_stays_at_it(arm):
    scheme = Paper(arm, regions=(), task_weights=np.ones(2))
    hi = arm.upper[0]
    target = arm.fk(np.array([1.5, 0.8]))[:2, 3]  # out of reach: joint 0 would have to pass its limit
    history = simulate(scheme, arm, np.array([0.3, 0.8]), target, 300)
    q0 = np.array([h[0][0] for h in history])
    command0 = np.array([h[1][0] for h in history])
    assert np.all(q0 <= hi)
    reached = int(np.argmax(q0 >= hi - 1e-6))
    assert reached > 0
    # Once there, the joint stays at its limit, its ramp down, and the solution hardly uses it.
    assert np.all(q0[reached + 30 :] >= hi - 1e-6)
    assert np.all(np.array([h[4][0] for h in history[reached + 30 :]]) == 0.0)
    # The solution's step of the limited joint is tiny (the weight is 0.01): the clipping discards it.
    assert np.all(command0[reached + 30 :] - hi < 1e-3)
    # The other joint keeps doing what it can: the error settles without oscillation.
    errors = np.array([h[5] for h in history[reached + 30 :]])
    assert np.all(np.diff(errors) <= 1e-9)


# --- user-supplied distances, diagnostics, the compiled entry point -------------------------------


def test_paper_with_a_callable_region(planar_2r, rng):
    calls = []

    def distance(q):
        calls.append(q.copy())
        return abs(math.sin(q[1]))

    region = SingularityRegion("elbow", distance, 0.3, (0, 1))
    scheme = Paper(planar_2r, [region], directional_weights=False, limit_damping_max=ALPHA0)
    assert len(scheme.callables) == 1 and not Paper(planar_2r, ()).callables
    for q in rng.uniform(-0.5, 0.5, size=(30, 2)):
        damping, wq = scheme.update(q, None, None)
        s = abs(math.sin(q[1]))
        if s < 0.3:
            assert damping == pytest.approx(ALPHA0 * (1 - (s / 0.3) ** 2), rel=1e-12)
            np.testing.assert_allclose(wq, WQ0S + (1 - WQ0S) * s / 0.3, rtol=1e-12)
        else:
            assert damping == 0.0 and np.all(wq == 1.0)
        assert scheme.distances[0] == s
    assert len(calls) == 30
    bad = Paper(planar_2r, [SingularityRegion("bad", lambda q: math.nan, 0.3, (0,))])
    with pytest.raises(InvalidInput):
        bad.update(np.zeros(2), None, None)


def test_diagnostics_are_read_only_views_and_reset_restores_the_ramps(arm):
    scheme = Paper(arm, regions=[SingularityRegion("elbow", lambda q: abs(q[1]), 0.2, (1,))])
    assert np.all(np.isnan(scheme.distances)) and np.all(scheme.ramps == 1.0)
    damping, wq = scheme.update(np.array([0.95, 0.1]), None, None, np.array([1.0, 0.0]))
    assert scheme.damping == damping and scheme.joint_weights is wq
    assert scheme.distances[0] == pytest.approx(0.1)
    assert scheme.region_damping[0] == pytest.approx(ALPHA0 * 0.75)
    np.testing.assert_allclose(scheme.region_weights[0], [1.0, WQ0S + (1 - WQ0S) * 0.5])
    assert scheme.ramps[0] < 1.0 and scheme.limit_weights[0] < 1.0
    for view in (wq, scheme.distances, scheme.region_damping, scheme.region_weights, scheme.ramps, scheme.wx):
        with pytest.raises(ValueError):
            view[0] = 0.5
    scheme.reset(np.zeros(2))
    assert np.all(scheme.ramps == 1.0) and np.all(np.isnan(scheme.distances)) and scheme.damping == 0.0
    with pytest.raises(InvalidInput):
        scheme.reset(np.zeros(3))


@nb.njit(cache=False)
def _fused(frames, q, dq_prev, T, A, J, e, wx, ints, floats):
    chain_single(frames, q, T, J, A)
    return scheme_update_into(ints, floats, q, J, A, T[:3, 3], e, wx, dq_prev)


def test_the_compiled_update_can_be_called_from_compiled_code(rng):
    robot = robots.ur5()
    a, b = Paper(robot), Paper(robot)
    T, A, J = np.empty((4, 4)), np.empty((6, 6)), np.empty((6, 6))
    q = robot.random_q(rng)
    dq = np.zeros(6)
    for _ in range(30):
        damping, wq = a.update(q, None, None, dq)
        fused = _fused(robot._frames, q, dq, T, A, J, np.zeros(6), b.wx, *b.kernel)
        assert fused == damping
        np.testing.assert_array_equal(b.joint_weights, wq)
        np.testing.assert_array_equal(b.distances, a.distances)
        dq = rng.normal(scale=0.3, size=6)
        q = q + dq


def test_combination_is_max_damping_and_min_weight():
    # Rows [d, alpha_s, u_s, d_prev, w_1, w_2, w_3].
    region_state = np.array([[0.1, 0.005, 0.4, 0.1, 1.0, 0.4, 1.0], [0.2, 0.012, 0.7, 0.2, 0.7, 1.0, 1.0]])
    joint_state = np.array([[1.0, 0.5, 1.0], [0.0, 0.0075, 0.0], [1.0, 0.5, 1.0], [9.0, 9.0, 9.0]])
    assert combine_into(region_state, joint_state) == 0.012
    np.testing.assert_array_equal(joint_state[3], [0.7, 0.4, 1.0])
    assert combine_into(np.empty((0, 7)), joint_state) == 0.0075


# --- SingularValues -------------------------------------------------------------------------------


def sv_oracle(J, wx, edge, t, alpha0=ALPHA0, wq0s=WQ0S):
    _, s, Vt = np.linalg.svd(wx[:, None] * J, full_matrices=False)
    alphas, w = [0.0], np.ones(J.shape[1])
    for sr, v in zip(s, Vt, strict=True):
        if sr < edge:
            alphas.append(alpha0 * (1 - (sr / edge) ** 2))
            W = wq0s + (1 - wq0s) * sr / edge
            m = np.clip((np.abs(v) - t / 2) / (t / 2), 0, 1)
            w = np.minimum(w, 1 - m * (1 - W))
    return max(alphas), w


def test_singular_values_default_edge_is_relative_to_the_typical_largest_singular_value():
    robot = robots.puma560()
    scheme = SingularValues(robot)
    Q = robot.random_q(np.random.default_rng(0), 256)
    s1 = np.linalg.svd(default_task_weights(robot)[None, :, None] * robot.jacobian(Q), compute_uv=False)[:, 0]
    assert scheme.edge == pytest.approx(0.05 * np.median(s1), rel=1e-12)
    assert SingularValues(robot, edge=0.2).edge == 0.2
    assert SingularValues(robot, edge_ratio=0.1).edge == pytest.approx(2 * scheme.edge)
    assert scheme.region_names == tuple(f"sigma_{i}" for i in range(1, 7))


@pytest.mark.parametrize("make", [robots.puma560, robots.panda])
def test_singular_values_matches_its_definition(make, rng):
    robot = make()
    scheme = SingularValues(robot, edge=0.3)  # a wide edge, so that many samples are inside
    inside = 0
    for q in robot.mid_q() + 0.5 * (robot.random_q(rng, 40) - robot.mid_q()):
        J = robot.jacobian(q)
        scheme.reset()
        damping, wq = scheme.update(q, J, None)
        expected_damping, expected_wq = sv_oracle(J, scheme.wx, 0.3, 0.3)
        assert damping == pytest.approx(expected_damping, rel=1e-9, abs=1e-15)
        np.testing.assert_allclose(wq, expected_wq, rtol=1e-9)
        inside += damping > 0
    assert inside > 5


def test_singular_values_away_and_at_a_singularity(rng):
    robot = robots.puma560()
    scheme = SingularValues(robot)
    count = 0
    for q in robot.random_q(rng, 200):
        J = robot.jacobian(q)
        s = np.linalg.svd(scheme.wx[:, None] * J, compute_uv=False)
        if s[-1] > 1.5 * scheme.edge and np.all(limit_margin(robot, q) > 0.4):
            damping, wq = scheme.update(q, J, None)
            assert damping == 0.0 and np.all(wq == 1.0)
            dx = J @ rng.normal(scale=0.01, size=6)
            np.testing.assert_allclose(J @ wdls(J, dx, scheme.wx, wq, damping), dx, atol=1e-12)
            count += 1
    assert count > 10
    # At the wrist singularity the null motion is joints 4 and 6 only (components 0.71 each).
    paper = Paper(robot)
    q = free_configurations(paper, rng, 1, skip="wrist")[0]
    J = robot.jacobian(q)
    assert np.linalg.svd(scheme.wx[:, None] * J, compute_uv=False)[-2] > scheme.edge  # one small sigma
    scheme.reset()  # the first update after a reset has the weights of (23) as printed
    damping, wq = scheme.update(q, J, None)
    assert damping == pytest.approx(ALPHA0)
    np.testing.assert_allclose(wq, [1, 1, 1, WQ0S, 1, WQ0S], atol=1e-9)


def test_singular_values_membership_is_soft_and_continuous():
    n = 3
    robot = robots.planar((1.0, 0.7, 0.4))
    scheme = SingularValues(
        robot, edge=0.1, task_weights=np.ones(n), limit_region=0.01, directional_weights=False
    )
    q = np.zeros(n)  # far from the limits (+-pi)
    weights = []
    components = np.linspace(0.0, 0.5, 501)
    for c in components:
        # J = U diag(2, 1, 0) V^T: only the zero singular value is inside the edge; its vector is v3.
        v3 = np.array([c, math.sqrt(1 - c * c), 0.0])
        v2 = np.array([-v3[1], v3[0], 0.0])
        V = np.column_stack([[0.0, 0.0, 1.0], v2, v3])
        J = np.diag([2.0, 1.0, 0.0]) @ V.T
        damping, wq = scheme.update(q, J, None)
        assert damping == pytest.approx(ALPHA0)
        weights.append(wq[0])
        np.testing.assert_allclose(wq[1], WQ0S, atol=1e-9)  # component >= 0.87
        assert wq[2] == 1.0
    weights = np.array(weights)
    assert np.all(weights[components <= 0.15 - 1e-9] == 1.0)
    np.testing.assert_allclose(weights[components >= 0.3 + 1e-9], WQ0S, atol=1e-9)
    inner = (components > 0.15) & (components < 0.3)
    np.testing.assert_allclose(weights[inner], 1 - (components[inner] / 0.15 - 1) * (1 - WQ0S), atol=1e-9)
    assert np.max(np.abs(np.diff(weights))) < 0.01  # no jump as the component crosses the thresholds


@pytest.mark.parametrize("shape", [(6, 6), (6, 7), (6, 3), (2, 2)])
def test_jacobi_svd_matches_numpy(shape, rng):
    from robustik.schemes.singular_values import jacobi_svd_into

    k, n = shape
    for scale in (1.0, 1e-8):
        A = rng.normal(size=shape)
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        s[-1] *= scale  # one small singular value: it must come out with a small relative error
        A = (U * s) @ Vt
        G, V, out = A.copy(), np.empty((n, n)), np.empty(n)
        assert jacobi_svd_into(G, V, out) < 40
        order = np.argsort(out)[::-1][: min(k, n)]
        np.testing.assert_allclose(out[order], s, rtol=1e-9 if scale == 1.0 else 1e-6)
        np.testing.assert_allclose(V.T @ V, np.eye(n), atol=1e-13)
        np.testing.assert_allclose(np.abs(V[:, order].T @ Vt.T), np.eye(min(k, n)), atol=1e-6)
        np.testing.assert_allclose(G, A @ V, atol=1e-13)


def test_jacobi_svd_warm_started_along_a_path_matches_numpy(rng):
    """The control cycle's SVD (warm start, early stop, floor) tracks numpy's singular values."""
    from robustik.schemes.kernel import _FLOOR, _SETTLED
    from robustik.schemes.singular_values import jacobi_svd_into

    for n in (6, 7):
        A0, A1 = rng.normal(size=(6, n)), rng.normal(size=(6, n))
        U, s0, Vt = np.linalg.svd(A0, full_matrices=False)
        V, out, sweeps = np.eye(n), np.empty(n), []
        for i, t in enumerate(np.linspace(0.0, 1.0, 400)):
            # a smooth path whose smallest singular value passes 1e-9 of the largest half way
            s = s0.copy()
            s[-1] = s0[-1] * (abs(t - 0.5) + 1e-9)
            A = (U * s) @ Vt + 0.3 * math.sin(3.0 * t) * A1 * (1.0 - 4.0 * (t - 0.5) ** 2)
            ref = np.linalg.svd(A, compute_uv=False)
            floor = _FLOOR * 0.005 * ref[0]
            G = A.copy()
            sweeps.append(jacobi_svd_into(G, V, out, i > 0, floor, _SETTLED))
            mine = np.sort(out)[::-1][:6]
            np.testing.assert_allclose(mine, ref, rtol=1e-5, atol=2.0 * floor)
            np.testing.assert_allclose(V.T @ V, np.eye(n), atol=1e-12)
            np.testing.assert_allclose(G, A @ V, atol=1e-12)
        assert np.mean(sweeps) < 2.5  # the warm start: a sweep or two a cycle, not five to eight


@pytest.mark.parametrize("shape", [(6, 6), (6, 7), (3, 6), (6, 5), (2, 2)])
def test_the_certificate_of_the_smallest_singular_value_against_numpy(shape, rng):
    from robustik.schemes.kernel import singular_values_above

    k, n = shape
    m = min(k, n)
    M = np.empty(m * m)
    for scale in (1.0, 1e-2, 1e-5):
        A = rng.normal(size=shape)
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        s[-1] = scale * s[0]
        A = (U * s) @ Vt
        smallest = np.linalg.svd(A, compute_uv=False)[-1]
        # within a rounding margin of 1e-12 of the trace (the squares' sum) the answer is no
        below = 0.999 if scale > 1e-4 else 0.9
        for factor, expected in ((below, True), (0.0, True), (1.001, False), (2.0, False)):
            assert singular_values_above(A, factor * smallest, M) == expected, (scale, factor)
    A[0, 0] = np.nan
    assert not singular_values_above(A, 0.0, M)


@pytest.mark.parametrize("shape", [(6, 6), (6, 7), (3, 6), (6, 5), (2, 2), (1, 4)])
def test_the_smallest_singular_value_by_inverse_iteration_against_numpy(shape, rng):
    """Where it answers, sigma_min^2 to within 1e-6 of itself plus twice the rounding margin (1e-12 of
    the trace); -1 (the caller then takes the SVD) only where the next singular value is within a
    factor of 3 (10 from a start orthogonal to the vector sought, which it still finds; near a
    singularity, where it is used, the gap is far wider)."""
    from robustik.schemes.kernel import smallest_singular_value

    k, n = shape
    m = min(k, n)
    M, gram, y = np.empty(m * m), np.empty(m * m), np.empty(m)
    answered = attempts = 0
    for scale in (1.0, 0.3, 1e-2, 1e-5, 1e-9, 0.0):
        for pair in (None, 1.0001, 1.5):
            if pair is not None and m < 2:
                continue
            A = rng.normal(size=shape)
            U, s, Vt = np.linalg.svd(A, full_matrices=False)
            s[-1] = scale * s[0]
            if pair is not None:
                s[-2] = min(pair * s[-1], s[0]) if scale > 0.0 else 1e-3 * s[0]
            A = (U * s) @ Vt
            values = np.linalg.svd(A, compute_uv=False)
            exact = values[-1]
            gap = values[-2] / max(exact, 1e-300) if m > 1 else math.inf
            margin = 1e-12 * np.sum(values**2)
            orthogonal = (U[:, -2] if k <= n else Vt[-2]) if m > 1 else np.ones(m)
            for start, close in ((np.zeros(m), 3.0), (orthogonal, 10.0)):
                x = start.copy()
                d = smallest_singular_value(A, M, gram, x, y)
                attempts += 1
                if d < 0.0:
                    assert d == -1.0 and gap < close, (scale, pair)  # only the next one close above
                    continue
                answered += 1
                assert abs(d**2 - exact**2) <= 1e-6 * d**2 + 2.0 * margin, (scale, pair)
    assert answered >= attempts / 2


def test_the_conditioning_scheme_damps_as_the_smallest_singular_value_says_without_its_svd():
    """The controller's default (no region weights a joint): through and out of the UR5's wrist
    singularity its conditioning damping is (22) of numpy's smallest singular value, while the damped
    updates leave every singular value to a read (so no SVD ran); read, the distances and each
    region's damping are numpy's and (22) of each."""
    from robustik.schemes.kernel import P_DEFERRED

    robot = robots.get("ur5")
    scheme = SingularValues.conditioning(robot)
    edge = scheme.edge
    alpha0 = edge * edge
    q0 = np.array([0.3, -1.2, 1.4, -0.8, 0.6, 0.4])
    damped = 0
    for x in np.concatenate([np.linspace(0.0, 0.62, 200), np.linspace(0.62, 0.0, 200)]):
        q = q0 - np.array([0.0, 0.0, 0.0, 0.0, x, 0.0])  # the wrist's fifth joint to 0 and back
        J = robot.jacobian(q)
        scheme.update(q, J, None)
        s = np.linalg.svd(scheme.wx[:, None] * J, compute_uv=False)
        expected = alpha0 * (1 - (s[-1] / edge) ** 2) if s[-1] < edge else 0.0
        assert scheme.conditioning_damping == pytest.approx(expected, rel=1e-9, abs=1e-12 * alpha0)
        if expected > 0.0:
            damped += 1
            assert scheme._views.params[P_DEFERRED] != 0.0  # the SVD was left out
        np.testing.assert_allclose(scheme.distances, s, rtol=1e-6, atol=1e-3 * edge)
        each = np.where(s < edge, alpha0 * (1 - (np.minimum(s, edge) / edge) ** 2), 0.0)
        np.testing.assert_allclose(scheme.region_damping, each, rtol=1e-6, atol=1e-9 * alpha0)
    assert damped > 20


@pytest.mark.parametrize(
    "name, scale, rows, weight",
    [
        ("ur5", 1.0, "all", 1.0),
        ("panda", 1.0, "all", 1.0),
        ("ur5", 40.0, "all", 1.0),
        ("so101", 1.0, "all", 1.0),  # more rows than joints: the Gram matrix J^T J
        ("panda", 1.0, "changing", 1.0),  # 6, 3 and 5 rows in turn, on the same work
        ("ur5", 1.0, "all", 0.1),  # the weights of (23): the full SVD near the edge
    ],
)
def test_the_certificates_anchor_leaves_out_only_factorizations_that_would_pass(
    name, scale, rows, weight, rng
):
    """Along random walks through singular configurations (a larger scale: longer steps), the update
    with the anchor (Weyl's bound from the last factored certificate) gives what the update that
    factors the certificate every time gives, bit for bit: damping, deferral, every region's row,
    the joint state; the anchor's bound is below numpy's smallest singular value of its matrix and
    clears the certificate's shift; and it leaves out most factorizations where the steps are short
    (planted, a drift of 0 fails four of the six cases, a bound three times the factor's all six)."""
    from robustik.schemes.kernel import _A_BOUND, _A_ROWS, _ANCHOR, _CERTIFIED, P_DEFERRED, scheme_update_into

    robot = robots.get(name)
    n = robot.n

    def build():
        if weight == 1.0:
            return SingularValues.conditioning(robot)
        return SingularValues(robot, weight_min_singular=weight, edge=SingularValues.conditioning(robot).edge)

    a, b = build(), build()
    wx = np.asarray(a.wx)
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    q = np.clip(np.array([0.3, -1.2, 1.4, -0.8, 0.6, 0.4, 0.2])[:n], lo, hi)
    target = np.zeros(n)
    dq = np.zeros(n)
    skipped = factored = certified = damped = 0
    for i in range(1500):
        if i % 150 == 0:  # a new goal: every fifth a singular one (the UR5's wrist, q5 = 0)
            target = rng.uniform(lo, hi) * 0.8
            if i % 750 == 0 and name == "ur5":
                target[4] = 0.0
        step = scale * 0.004 * np.tanh(target - q) + scale * 1e-4 * rng.normal(size=n)
        dq = np.clip(q + step, lo, hi) - q
        q = q + dq
        tasks = ([0, 1, 2, 3, 4, 5], [0, 1, 2], [0, 1, 2, 3, 5])
        task = tasks[0] if rows == "all" else tasks[i // 100 % 3]
        J = np.ascontiguousarray(robot.jacobian(q)[task])
        k = len(task)
        w = np.ascontiguousarray(wx[task])
        b._views.work[_A_ROWS - _ANCHOR] = 0.0  # the reference forgets its anchor
        before = a._views.work[-_ANCHOR:].copy()
        out = []
        for scheme in (a, b):
            ints, floats = scheme.kernel
            A, tip, e = np.zeros((n, 6)), np.zeros(3), np.zeros(k)
            out.append(scheme_update_into(ints, floats, q, J, A, tip, e, w, dq))
        assert out[0] == out[1]
        va, vb = a._views, b._views
        assert va.params[P_DEFERRED] == vb.params[P_DEFERRED]
        np.testing.assert_array_equal(va.region_state, vb.region_state)
        np.testing.assert_array_equal(va.joint_state, vb.joint_state)
        after = va.work[-_ANCHOR:]
        if np.all(vb.region_state[: min(k, n), 3] == _CERTIFIED * b.edge):  # (PREVIOUS: the certified bound)
            certified += 1
            if np.array_equal(after, before) and before[_A_ROWS] == k:
                skipped += 1
            else:
                factored += 1
        damped += out[0] > 0.0
        rows_kept = int(after[_A_ROWS])
        if rows_kept:
            Ga = va.work[-_ANCHOR - rows_kept * n : -_ANCHOR].reshape(rows_kept, n)
            smallest = np.linalg.svd(Ga, compute_uv=False)[-1]
            assert _CERTIFIED * a.edge <= after[_A_BOUND] <= smallest * (1 + 1e-12)
    assert certified > 300 and (damped > 0 or name == "so101")
    if scale == 1.0:
        assert skipped > 0.5 * certified
    else:  # steps 40 times longer: the anchor is left behind much more often
        assert factored > 0.3 * certified and skipped > 0


def test_the_conditioning_scheme_takes_the_svd_where_the_smallest_two_are_close(rng):
    """Where the smallest two singular values are close (inverse iteration does not settle) the
    update takes the full SVD, also right after updates that computed the smallest alone (their
    Gram matrix in the SVD's vectors must not seed it); read first, each region's damping is (22)
    of its own singular value whichever way the update went, two of them inside the edge."""
    from robustik.schemes.kernel import P_DEFERRED

    robot = robots.get("ur5")
    scheme = SingularValues.conditioning(robot)
    edge = scheme.edge
    wx = np.asarray(scheme.wx)
    q = np.array([0.3, -1.2, 1.4, -0.8, 0.6, 0.4])
    U = np.linalg.qr(rng.normal(size=(6, 6)))[0]
    V = np.linalg.qr(rng.normal(size=(6, 6)))[0]
    cases = [(0.6, 0.55, False), (0.8, 0.1, True), (0.9, 0.05, True), (0.62, 0.6, False), (3.0, 0.3, True)]
    for fifth, sixth, alone in cases:
        s = np.array([2.0, 1.5, 1.0, 0.7, fifth * edge, sixth * edge])
        J = (U * s) @ V.T / wx[:, None]
        scheme.update(q, J, None)
        assert (scheme._views.params[P_DEFERRED] != 0.0) == alone, (fifth, sixth)
        each = np.where(s < edge, edge**2 * (1 - (np.minimum(s, edge) / edge) ** 2), 0.0)
        np.testing.assert_allclose(scheme.region_damping, each, rtol=1e-6, atol=1e-12)  # read first
        assert scheme.conditioning_damping == pytest.approx(each.max(), rel=1e-9)
        np.testing.assert_allclose(scheme.distances, s, rtol=1e-6)


def _ramp_oracle(d: float, d_prev: float, edge: float, u: float, step: float) -> float:
    """The direction-aware ramp of a region as documented (the exact previous distance)."""
    r = min(d / edge, 1.0)
    if math.isnan(d_prev):
        return r
    if d < d_prev - 1e-9 * edge:
        return max(u - step, r)
    return max(min(u + step, 1.0), r)


@pytest.mark.parametrize("directional", [True, False])
def test_singular_values_with_the_svd_left_out_follow_the_definition_through_a_singularity(directional):
    """Away from the edge the update proves every singular value outside and skips the SVD; its
    damping, weights, ramps and (read afterwards) distances stay those of (22)-(23) with the
    direction-aware ramps computed from the exact distances, into and out of the wrist singularity,
    and on a jump from far outside to deep inside in one update (where the ramp falls by one step
    from the previous distance, not to the literal ratio)."""
    from robustik.schemes.kernel import P_DEFERRED

    robot = robots.puma560()
    scheme = SingularValues(robot, directional_weights=directional)
    edge, t, step = scheme.edge, scheme.component_threshold, scheme.ramp_step
    q0 = np.array([0.3, 0.6, -0.8, 0.8, 0.9, -0.5])
    path = [q0 + np.array([0.0, 0.0, 0.0, 0.0, -1.0, 0.0]) * x for x in np.linspace(0.0, 1.8, 361)]
    path += path[::-1]  # out again, the ramps rising
    path += [q0, q0 + np.array([0.0, 0.0, 0.0, 0.0, 0.02 - q0[4], 0.0])]  # the jump
    u = np.ones(6)
    previous = np.full(6, np.nan)
    dq = np.zeros(6)
    skipped = inside = 0
    for i, q in enumerate(path):
        J = robot.jacobian(q)
        damping, wq = scheme.update(q, J, None, dq)
        skipped += scheme._views.params[P_DEFERRED] != 0.0
        _, s, Vt = np.linalg.svd(scheme.wx[:, None] * J, full_matrices=False)
        expected_w = np.ones(6)
        expected_damping = 0.0
        for r in range(6):
            u[r] = _ramp_oracle(s[r], previous[r], edge, u[r], step) if directional else min(s[r] / edge, 1.0)
            previous[r] = s[r]
            if s[r] < edge:
                expected_damping = max(expected_damping, ALPHA0 * (1 - (s[r] / edge) ** 2))
            W = WQ0S + (1 - WQ0S) * u[r] if u[r] < 1.0 else 1.0
            membership = np.clip(2 * np.abs(Vt[r]) / t - 1, 0, 1)
            expected_w = np.minimum(expected_w, 1 - membership * (1 - W))
        assert np.all(limit_margin(robot, q) > 0.3)  # no limit ramp: the regions alone
        assert damping == pytest.approx(expected_damping, rel=1e-6, abs=1e-12), i
        np.testing.assert_allclose(wq, expected_w, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(scheme.region_ramps, u, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(scheme.distances, s, rtol=1e-6, atol=1e-3 * edge)  # (the floor)
        inside += damping > 0.0
        if i + 1 < len(path):
            dq = path[i + 1] - q
    assert skipped > 200 and inside > 50  # both kinds of update were taken
    if directional:
        assert 0.0 < scheme.region_ramps[-1] - scheme.distances[-1] / edge  # the jump: one step down


def test_a_refused_update_keeps_the_singular_values_of_the_last_one():
    robot = robots.puma560()
    scheme = SingularValues(robot)
    q = np.array([0.3, 0.6, -0.8, 0.8, 0.9, -0.5])
    J = robot.jacobian(q)
    scheme.update(q, J, None)  # far from every edge: the SVD is left out
    bad = robot.jacobian(q + 0.5)
    bad[3, 2] = np.nan
    with pytest.raises(InvalidInput):
        scheme.update(q + 0.5, bad, None)
    expected = np.linalg.svd(scheme.wx[:, None] * J, compute_uv=False)
    np.testing.assert_allclose(scheme.distances, expected, rtol=1e-9)


# --- the classic schemes of section 6.2 -----------------------------------------------------------


def test_nakamura_hanafusa_on_a_planar_arm(planar_2r):
    l1, l2 = 1.0, 0.7
    scheme = NakamuraHanafusa(planar_2r, damping_max=0.1, manipulability_edge=0.3, task_weights=np.ones(2))
    for q2 in (0.0, 0.1, 0.2, 0.4, 1.0, 2.0, math.pi):
        q = np.array([0.3, q2])
        damping, wq = scheme.update(q, planar_2r.jacobian(q)[:2], None)
        w = l1 * l2 * abs(math.sin(q2))
        assert scheme.distances[0] == pytest.approx(w, abs=1e-12)
        assert damping == pytest.approx(0.1 * (1 - w / 0.3) ** 2 if w < 0.3 else 0.0, abs=1e-12)
        assert np.all(wq == 1.0)
    assert scheme.update(np.array([0.3, 0.0]), planar_2r.jacobian(np.array([0.3, 0.0]))[:2], None)[
        0
    ] == pytest.approx(0.1)


def test_manipulability_is_sqrt_det_j_jt(rng):
    for k, n in ((2, 3), (6, 7), (6, 6)):
        J = rng.normal(size=(k, n))
        assert manipulability(J) == pytest.approx(math.sqrt(np.linalg.det(J @ J.T)), rel=1e-10)
    J = rng.normal(size=(3, 2))  # fewer joints than rows: det(J J^T) = 0; the product of the sigmas
    assert manipulability(J) == pytest.approx(math.sqrt(np.linalg.det(J.T @ J)), rel=1e-10)
    with pytest.raises(InvalidInput):
        manipulability(np.ones(3))


def test_nakamura_hanafusa_default_edge(planar_2r):
    robot = robots.puma560()
    scheme = NakamuraHanafusa(robot)
    Q = robot.random_q(np.random.default_rng(0), 256)
    w = np.abs(np.linalg.det(robot.jacobian(Q)))
    assert scheme.manipulability_edge == pytest.approx(0.5 * np.median(w), rel=1e-9)


def ldl_oracle(P):
    C = np.linalg.cholesky(P)
    D = np.diag(C) ** 2
    L = C / np.diag(C)
    return np.abs(L).sum(axis=1).max(), D.max(), D.min()


def test_mayorga_follows_the_printed_formula_clipped_to_alpha0(planar_2r):
    J = np.diag([2.0, 0.1])  # P = diag(4 + alpha, 0.01 + alpha): L = I, zeta = 1
    q = np.zeros(2)
    scheme = Mayorga(planar_2r, damping_max=0.1, condition_bound=500.0, task_weights=np.ones(2))
    damping, wq = scheme.update(q, J, None)  # l = 2 * 4 / 0.01 = 800: (1 - 1.6)^2 = 0.36
    assert scheme.distances[0] == pytest.approx(800.0)
    assert damping == pytest.approx(0.1 * 0.36) and np.all(wq == 1.0)
    # Next step: P is factored with the damping just returned.
    damping = scheme.update(q, J, None)[0]
    ell = 2 * (4.036) / (0.01 + 0.036)
    assert scheme.distances[0] == pytest.approx(ell)
    assert damping == 0.0  # l = 175 <= l0
    # Far beyond l0 the printed (1 - l/l0)^2 exceeds 1; the damping is clipped to alpha0.
    tight = Mayorga(planar_2r, damping_max=0.1, condition_bound=100.0, task_weights=np.ones(2))
    assert tight.update(q, J, None)[0] == 0.1  # (1 - 8)^2 = 49 -> clipped
    tight.reset()
    assert tight.damping == 0.0 and np.isnan(tight.distances[0])


def test_mayorga_on_a_general_matrix(rng):
    robot = robots.puma560()
    scheme = Mayorga(robot, condition_bound=1e3, bound_factor=3.0)
    for q in robot.random_q(rng, 10):
        J = robot.jacobian(q)
        previous = scheme.damping
        damping = scheme.update(q, J, None)[0]
        Jw = scheme.wx[:, None] * J
        zeta, dg, ds = ldl_oracle(Jw @ Jw.T + previous * np.eye(6))
        ell = 3.0 * zeta**4 * dg / ds
        assert scheme.distances[0] == pytest.approx(ell, rel=1e-6)
        assert damping == pytest.approx(
            0.0 if ell <= 1e3 else ALPHA0 * min(1.0, (1 - ell / 1e3) ** 2), rel=1e-6
        )


def test_chan_lawrence_uses_the_weighted_error(rng):
    robot = robots.ur5()
    scheme = ChanLawrence(robot, damping_gain=2.0)
    norm = math.pi / robot.reach
    np.testing.assert_allclose(scheme.wx, [norm] * 3 + [1.0] * 3)
    dx = rng.normal(size=6)
    damping, wq = scheme.update(robot.mid_q(), None, dx)
    assert damping == pytest.approx(2.0 * (norm**2 * np.sum(dx[:3] ** 2) + np.sum(dx[3:] ** 2)))
    assert np.all(wq == 1.0)
    plain = ChanLawrence(robot, damping_gain=2.0, task_weights=np.ones(6))
    assert plain.update(robot.mid_q(), None, dx)[0] == pytest.approx(2.0 * np.sum(dx**2))
    assert plain.update(robot.mid_q(), None, np.zeros(6))[0] == 0.0
    with pytest.raises(InvalidInput):
        scheme.update(robot.mid_q(), None, np.ones(5))
    with pytest.raises(InvalidInput):
        scheme.update(robot.mid_q(), None, np.full(6, np.nan))


def test_constant_and_undamped(planar_2r):
    q = np.zeros(2)  # stretched: the 2-D position Jacobian is singular
    J = planar_2r.jacobian(q)[:2]
    assert np.linalg.matrix_rank(J) == 1
    constant = Constant(planar_2r, 0.05, task_weights=np.ones(2))
    damping, wq = constant.update(q, J, None)
    assert damping == 0.05 and np.all(wq == 1.0)
    undamped = Undamped(planar_2r, task_weights=np.ones(2))
    damping, wq = undamped.update(q, J, None)
    assert damping == 0.0 and np.all(wq == 1.0)
    # At the exact singularity the solver's damping floor keeps the pseudoinverse step finite, but huge.
    dx = np.array([0.0, 1e-3])  # along the reachable direction
    np.testing.assert_allclose(wdls(J, dx, undamped.wx, wq, damping), np.linalg.pinv(J) @ dx, atol=1e-9)
    dx_lost = np.array([1e-3, 0.0])  # the lost direction (along the stretched arm)
    assert np.all(np.isfinite(wdls(J, dx_lost, undamped.wx, wq, damping)))
    near = planar_2r.jacobian(np.array([0.0, 1e-4]))[:2]
    assert np.abs(wdls(near, dx_lost, undamped.wx, wq, 0.0)).max() > 1.0  # 1 mm asks for radians
    assert np.abs(wdls(near, dx_lost, constant.wx, wq, 0.05)).max() < 0.01


def test_weighted_dls_oracle_agrees_with_the_solver(rng):
    J = rng.normal(size=(6, 6))
    wx, wq = rng.uniform(0.5, 2, 6), rng.uniform(0.01, 1, 6)
    dx = rng.normal(size=6)
    np.testing.assert_allclose(wdls(J, dx, wx, wq, 0.02), weighted_dls(J, dx, wx, wq, 0.02), atol=1e-10)


# --- the common shape, validation -------------------------------------------------------------------


def all_schemes(robot):
    return [
        Paper(robot),
        SingularValues(robot),
        NakamuraHanafusa(robot),
        Mayorga(robot),
        ChanLawrence(robot),
        Constant(robot),
        Undamped(robot),
    ]


def test_every_scheme_has_the_common_shape(rng):
    robot = robots.puma560()
    q = robot.random_q(rng)
    J = robot.jacobian(q)
    for scheme in all_schemes(robot):
        assert isinstance(scheme, Scheme)
        assert scheme.robot is robot
        np.testing.assert_allclose(scheme.wx, default_task_weights(robot))
        damping, wq = scheme.update(q, J, np.full(6, 0.01), np.zeros(6))
        assert damping >= 0.0 and wq.shape == (6,) and np.all((wq > 0) & (wq <= 1))
        assert scheme.damping == damping
        assert len(scheme.distances) == len(scheme.region_damping) == len(scheme.region_names)
        assert scheme.ramps.shape == (6,)
        scheme.reset(q)
        with pytest.raises(InvalidInput):
            scheme.update(np.zeros(5), J, np.zeros(6))


@pytest.mark.parametrize(
    "build",
    [
        lambda r: Paper(r, damping_max=-0.1),
        lambda r: Paper(r, weight_min_singular=0.0),
        lambda r: Paper(r, weight_min_limit=1.5),
        lambda r: Paper(r, limit_region=0.0),
        lambda r: Paper(r, limit_region=(0.1, 0.2)),
        lambda r: Paper(r, ramp_step=0.0),
        lambda r: Paper(r, ramp_step=1.5),
        lambda r: Paper(r, ramp_rise=0.0),
        lambda r: Paper(r, ramp_rise=1.5),
        lambda r: Paper(r, limit_damping_max=-0.1),
        lambda r: Paper(r, limit_damping_max=math.inf),
        lambda r: Paper(r, [SingularityRegion("x", AxisAngle(0, 6), 0.1, ())]),
        lambda r: Paper(r, [SingularityRegion("x", AxisAngle(0, 1), 0.1, (6,))]),
        lambda r: Paper(r, [SingularityRegion("x", AxisAngle(0, 1), 0.1, ())] * 2),
        lambda r: Paper(r, ["not a region"]),
        lambda r: Paper(r, task_weights=[1.0, -1.0]),
        lambda r: Paper("not a robot"),
        lambda r: SingularValues(r, edge=-1.0),
        lambda r: SingularValues(r, edge_ratio=0.0),
        lambda r: SingularValues(r, component_threshold=0.0),
        lambda r: SingularValues(r, task_weights=np.ones(3)),
        lambda r: NakamuraHanafusa(r, damping_max=-1.0),
        lambda r: NakamuraHanafusa(r, manipulability_edge=0.0),
        lambda r: Mayorga(r, condition_bound=0.0),
        lambda r: Mayorga(r, bound_factor=-1.0),
        lambda r: Mayorga(r, damping_max=math.nan),
        lambda r: ChanLawrence(r, damping_gain=-1.0),
        lambda r: Constant(r, -0.01),
    ],
)
def test_invalid_parameters_are_refused(build):
    with pytest.raises(InvalidParameter):
        build(robots.puma560())


def test_invalid_inputs_are_refused():
    robot = robots.puma560()
    paper = Paper(robot)
    q = robot.mid_q()
    for bad in (np.full(6, np.nan), np.zeros(5), "abc"):
        with pytest.raises(InvalidInput):
            paper.update(bad, None, None)
    with pytest.raises(InvalidInput):
        paper.update(q, None, None, np.full(6, np.inf))
    with pytest.raises(InvalidInput):
        paper.update(q, None, None, np.zeros(3))
    for scheme in (SingularValues(robot), NakamuraHanafusa(robot), Mayorga(robot)):
        with pytest.raises(InvalidInput):
            scheme.update(q, np.zeros((6, 5)), None)
        with pytest.raises(InvalidInput):
            scheme.update(q, np.full((6, 6), np.nan), None)
    # Lists are accepted where arrays are expected.
    assert paper.update(list(q), None, None, [0.0] * 6)[0] >= 0.0


def test_more_input_and_parameter_errors(planar_2r):
    robot = robots.puma560()
    sv = SingularValues(robot)
    J = robot.jacobian(robot.mid_q())
    with pytest.raises(InvalidInput, match="q contains"):
        sv.update(np.full(6, np.nan), J, None)
    with pytest.raises(InvalidInput, match="dq_prev"):
        sv.update(robot.mid_q(), J, None, np.full(6, np.nan))
    with pytest.raises(InvalidInput):
        sv.update(robot.mid_q(), "J", None)
    with pytest.raises(InvalidInput):
        sv.update(robot.mid_q(), J, None, "dq")
    assert sv.update(robot.mid_q(), J.tolist(), None)[0] >= 0.0
    with pytest.raises(InvalidInput):
        ChanLawrence(robot).update(robot.mid_q(), None, "dx")
    with pytest.raises(InvalidInput):
        region_distances(planar_2r, [], np.full(2, np.nan))
    with pytest.raises(InvalidInput):
        region_distances(planar_2r, [], np.zeros((3, 2)))
    from robustik.schemes import PlaneDistance

    with pytest.raises(InvalidParameter):
        PlaneDistance(point=0, joint=1, towards=1)
    # Two joints on one axis: the manipulability is 0 everywhere, so no default edge exists.
    with pytest.raises(InvalidParameter, match="manipulability_edge"):
        NakamuraHanafusa(robots.planar((0.0, 1.0)))
    assert NakamuraHanafusa(robots.planar((0.0, 1.0)), manipulability_edge=0.1).manipulability_edge == 0.1
