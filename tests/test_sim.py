"""Scenarios, runner and metrics, and the paper's claims on the Puma 560 and the UR5.

Each behaviour test runs the scenario that shows it (the full script: a few seconds of commands at
300 Hz, about 0.1 s of compute) and asserts the claim. The paper's method meets every claim with
the library's defaults; where a default goes beyond the paper's literal text (the direction-aware
singular weights, the limit damping, the controller's correction budget and its braking), a test
also runs the literal variant and shows the failure the extension removes.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from robustik import Robot, robots
from robustik.schemes import (
    ChanLawrence,
    Constant,
    Mayorga,
    NakamuraHanafusa,
    Paper,
    SingularValues,
    Undamped,
)
from robustik.sim import (
    EXACT_TOL,
    SCENARIOS,
    Metrics,
    Run,
    Scenario,
    Workspace,
    build_scenario,
    compute_metrics,
    evaluate_claims,
    interpolate_poses,
    minimum_jerk,
    run_scenario,
    where_others_win,
)
from robustik.sim.claims import Claim
from robustik.sim.report import TABLE_COLUMNS, table_rows
from robustik.spatial import pose_error, so3_exp

ROBOTS = ("puma560", "ur5")
# The paper's claims are about its method: one solve per cycle, scaled to the speed limits.
PAPER_METHOD = {"solve": "scaled"}
ALL_SCHEMES = (Paper, Undamped, Constant, NakamuraHanafusa, Mayorga, ChanLawrence, SingularValues)


@cache
def _robot(name: str) -> Robot:
    return robots.get(name)


@cache
def _workspace(name: str) -> Workspace:
    return Workspace(_robot(name))


@cache
def _scenario(name: str, scenario: str, quick: bool = False) -> Scenario:
    return build_scenario(_workspace(name), scenario, quick=quick)


@cache
def _run(name: str, scenario: str, scheme: type, quick: bool = False) -> tuple[Run, Metrics]:
    run = run_scenario(_robot(name), scheme, _scenario(name, scenario, quick), **PAPER_METHOD)
    return run, compute_metrics(run)


class PaperLiteral(Paper):
    """The paper's scheme with the singular weights of (23) as printed (distance only)."""

    def __init__(self, robot: Robot) -> None:
        super().__init__(robot, directional_weights=False)


class PaperSingleDamping(Paper):
    """The paper's scheme with one alpha_0 for singularities and limits, as printed (0.02)."""

    def __init__(self, robot: Robot) -> None:
        super().__init__(robot, limit_damping_max=0.02)


# --- workspace and scenarios ------------------------------------------------------------------------


@pytest.mark.parametrize("name", ROBOTS)
def test_workspace_finds_the_singularities(name):
    ws = _workspace(name)
    robot = ws.robot
    q = ws.nominal_q
    assert robot.within_limits(q)
    assert ws.measure(q) >= 1.0  # outside every region
    assert ws.limit_margin(q) >= math.radians(30.0) - 1e-12
    # The wrist: joint 5 at a multiple of pi (axes 4 and 6 parallel); the elbow: the arm stretched.
    assert ws.wrist.joint == 4
    assert abs(math.sin(ws.wrist.q[4])) < 1e-6
    assert ws.distances(ws.wrist.q)[0] < 1e-6
    assert ws.elbow.joint == 2
    assert ws.distances(ws.elbow.q)[1] < 1e-6
    assert ws.sigma_min(ws.elbow.q) < 1e-6


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_scenarios_are_well_formed(name, scenario):
    robot = _robot(name)
    sc = _scenario(name, scenario, quick=True)
    N = sc.steps
    assert sc.name == scenario and sc.robot_name == robot.name and sc.rate_hz == 300.0
    assert sc.targets.shape == (N, 4, 4) and sc.targets.flags.c_contiguous
    R = sc.targets[:, :3, :3]
    np.testing.assert_allclose(
        R @ np.transpose(R, (0, 2, 1)), np.broadcast_to(np.eye(3), (N, 3, 3)), atol=1e-9
    )
    np.testing.assert_array_equal(sc.targets[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (N, 4)))
    assert robot.within_limits(sc.q0)
    # The arm starts on the first command.
    e = pose_error(sc.targets[0], robot.fk(sc.q0))
    assert np.max(np.abs(e)) < 1e-9
    # Phases cover every step, in order.
    assert sc.phases[0].start == 0 and sc.phases[-1].stop == N
    for a, b in zip(sc.phases[:-1], sc.phases[1:], strict=True):
        assert a.stop == b.start
    assert sc.reachable.shape == sc.free.shape == (N,)
    assert not np.any(sc.free & ~sc.reachable)
    # The commands are smooth: no jump larger than a fast hand would make in one period.
    step = np.linalg.norm(np.diff(sc.targets[:, :3, 3], axis=0), axis=1) * sc.rate_hz
    assert step.max() < 3.0  # [m/s]
    if scenario in ("track", "wrist", "elbow"):
        assert sc.reachable.all()
    if scenario == "unreachable":
        hold = sc.phase_mask("hold")
        assert hold.any() and not sc.reachable[hold].any()
        assert sc.reachable[0] and sc.reachable[-1] and len(sc.returns()) == 1
    if scenario == "limit":
        j = sc.limit_joint
        assert j == 0 and sc.limit_side == 1 and sc.leave is not None and sc.q_reference is not None
        assert np.max(sc.q_reference[:, j]) > robot.upper[j]  # the command asks to go beyond
        assert sc.leave.any() and np.all(sc.q_reference[sc.leave, j] < robot.upper[j])
        np.testing.assert_allclose(robot.fk(sc.q_reference), sc.targets, atol=1e-12)


def test_paths():
    s = minimum_jerk(50)
    assert s[-1] == pytest.approx(1.0) and np.all(np.diff(s) > 0) and s[0] < 1e-3
    T0 = np.eye(4)
    T1 = np.eye(4)
    T1[:3, :3] = so3_exp([0.0, 0.0, 1.2])
    T1[:3, 3] = [0.3, -0.2, 0.1]
    path = interpolate_poses(T0, T1, np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(path[0], T0, atol=1e-12)
    np.testing.assert_allclose(path[2], T1, atol=1e-12)
    np.testing.assert_allclose(path[1, :3, :3], so3_exp([0.0, 0.0, 0.6]), atol=1e-12)
    np.testing.assert_allclose(path[1, :3, 3], [0.15, -0.1, 0.05], atol=1e-12)


def test_unknown_scenario_lists_the_known_ones():
    with pytest.raises(ValueError, match="wrist"):
        build_scenario(_workspace("puma560"), "moonwalk")


# --- the runner and the metrics ----------------------------------------------------------------------


def test_run_records_every_step():
    run, m = _run("puma560", "wrist", Undamped)
    sc = run.scenario
    N, n = sc.steps, 6
    for field in ("q", "dq", "dq_requested", "joint_weights", "ramps"):
        assert getattr(run, field).shape == (N, n)
    assert run.damping.shape == run.pos_error.shape == run.step_ns.shape == (N,)
    # The post-step error is recomputed from the recorded q by batch FK.
    k = N // 2
    e = pose_error(sc.targets[k], _robot("puma560").fk(run.q[k]))
    assert run.pos_error[k] == pytest.approx(np.linalg.norm(e[:3]), abs=1e-15)
    # q integrates dq from q0.
    np.testing.assert_allclose(np.cumsum(run.dq, axis=0) + sc.q0, run.q, atol=1e-9)
    # Undamped through the wrist: the safety layer scaled, and its direction is kept.
    k = int(np.argmax(run.speed_limited))
    assert run.speed_limited[k]
    cos = run.dq[k] @ run.dq_requested[k] / np.linalg.norm(run.dq[k]) / np.linalg.norm(run.dq_requested[k])
    assert cos == pytest.approx(1.0, abs=1e-9)
    assert m.speed_ratio == pytest.approx(1.0)
    assert m.scaling_deviation_pos > 0.0
    assert np.all(run.step_ns > 0) and m.compute_us_p50 > 0


def test_metrics_json_ready_and_table_rows():
    _, m = _run("puma560", "unreachable", PaperLiteral)  # it never recovers (see below)
    d = m.to_dict()
    import json

    json.dumps(d, allow_nan=False)
    assert d["recovered"] is False and d["recovery_time"] is None  # never recovered: inf -> None
    rows = table_rows([m])
    assert len(rows[0]) == len(TABLE_COLUMNS) and rows[0][9] == "never"


# --- the paper's claims, measured -------------------------------------------------------------------


@pytest.mark.parametrize("name", ROBOTS)
def test_paper_tracks_exactly_away_from_singularities_and_limits(name):
    run, m = _run(name, "track", Paper)
    assert run.scenario.free.all()
    assert np.all(run.damping == 0.0) and np.all(run.joint_weights == 1.0)
    assert np.max(run.pos_error) < EXACT_TOL and np.max(run.rot_error) < EXACT_TOL
    assert m.exact_fraction == 1.0 and m.speed_limited_fraction == 0.0


@pytest.mark.parametrize("name", ROBOTS)
def test_wrist_paper_damps_the_rates_that_undamped_spikes(name):
    _, paper = _run(name, "wrist", Paper)
    _, undamped = _run(name, "wrist", Undamped)
    # The exact solution swings the wrist rolls: Undamped asks for many times the speed limits. (The
    # exact solution of the command's own motion at the closest approach, 2.5 degrees from the
    # singularity, needs 7.7 x the limits on the Puma 560 and 5.6 x on the UR5; the controller's
    # correction budget keeps the correction of the lag from adding to it, as it did, to over 10 x,
    # when the lag was corrected at the task-step bound.)
    assert undamped.speed_ratio_requested > 5.0
    # The paper's scheme asks for far less, and the scaling then costs far less task-space motion.
    assert paper.speed_ratio_requested < undamped.speed_ratio_requested / 2.0
    assert paper.scaling_deviation_pos < undamped.scaling_deviation_pos / 3.0
    assert paper.reachable_pos_max < undamped.reachable_pos_max / 3.0
    # The task error stays bounded through the region.
    assert paper.reachable_pos_max < 0.05 and paper.reachable_rot_max < math.radians(10.0)
    assert paper.limit_violations == 0 and paper.nonfinite == 0


@pytest.mark.parametrize("name", ROBOTS)
def test_wrist_paper_requests_stay_below_the_speed_limits(name):
    run, paper = _run(name, "wrist", Paper)
    assert paper.speed_ratio_requested <= 1.0
    # Where they peak: as the arm leaves the wrist region, correcting the orientation error built up
    # inside. The correction takes at most the controller's budget (0.9 of the limits) ...
    assert paper.speed_ratio_requested <= 0.9 + 1e-9
    # ... and the joints' own limit is not what holds them: the safety layer never had to scale.
    assert paper.speed_limited_fraction == 0.0
    # Without the budget and the braking (the correction at the task-step bound) the same scheme asks
    # for several times the limits there: about 2 rad/s / sin(10 degrees) on the wrist rolls.
    unbudgeted = compute_metrics(
        run_scenario(
            _robot(name),
            Paper,
            run.scenario,
            correction_budget=None,
            correction_brake_time=None,
            **PAPER_METHOD,
        )
    )
    assert unbudgeted.speed_ratio_requested > 2.0


@pytest.mark.parametrize("name", ROBOTS)
def test_wrist_error_returns_to_zero_after_the_region(name):
    run, _ = _run(name, "wrist", Paper)
    after = run.scenario.phase_mask("after")
    assert np.max(run.pos_error[after][-30:]) < EXACT_TOL and np.max(run.rot_error[after][-30:]) < EXACT_TOL


@pytest.mark.parametrize("scenario", ["wrist", "unreachable"])
@pytest.mark.parametrize("name", ROBOTS)
def test_braking_smooths_the_end_of_a_correction(name, scenario):
    # Leaving the wrist region, and coming back within reach, the error built up is corrected at up
    # to the budget's speed; without braking the joints stop from that speed within a cycle, the
    # largest accelerations of the run (Puma 560 314 and 301 rad/s^2, UR5 610 and 710). Braked:
    # 40 and 102, 69 and 173; the error still returns to zero.
    run, paper = _run(name, scenario, Paper)
    unbraked = compute_metrics(
        run_scenario(_robot(name), Paper, run.scenario, correction_brake_time=None, **PAPER_METHOD)
    )
    assert paper.peak_accel_max < 0.5 * unbraked.peak_accel_max
    assert paper.final_pos_error < EXACT_TOL and paper.final_rot_error < EXACT_TOL
    assert paper.reachable_pos_max < unbraked.reachable_pos_max + 0.002  # at most 2 mm more error


@pytest.mark.parametrize("name", ROBOTS)
def test_braking_costs_nothing_where_the_damping_fades(name):
    # The elbow pass: the error is left by damped steps and taken up by the next step's dx = e, not
    # braked (braking it there let a larger error build up: UR5 1.2 against 0.7 mm, 59 against
    # 14 rad/s^2).
    run, paper = _run(name, "elbow", Paper)
    unbraked = compute_metrics(
        run_scenario(_robot(name), Paper, run.scenario, correction_brake_time=None, **PAPER_METHOD)
    )
    assert paper.peak_accel_max <= 1.1 * unbraked.peak_accel_max
    assert paper.reachable_pos_max <= unbraked.reachable_pos_max + 0.0015


def test_slower_limit_ramp_rise_ends_the_chatter_next_to_a_limit():
    # The UR5's wander script holds joint 6 a few mrad from its limit while the command is out of
    # reach. With the paper's equal fall and rise of the limit ramp (ramp_rise=1) the joint's solution
    # alternates direction and the ramp, weight and limit damping swing every cycle, rocking the
    # wrist (880 rad/s^2 measured); with the default 0.5 the ramp settles (146).
    run, paper = _run("ur5", "wander", Paper)
    robot = _robot("ur5")
    literal = compute_metrics(run_scenario(robot, Paper(robot, ramp_rise=1.0), run.scenario, **PAPER_METHOD))
    assert paper.peak_accel_max < 0.3 * literal.peak_accel_max
    assert paper.limit_violations == 0 and paper.nonfinite == 0


@pytest.mark.parametrize("name", ROBOTS)
def test_unreachable_command_settles_at_the_nearest_pose_without_oscillating(name):
    run, paper = _run(name, "unreachable", Paper)
    sc = run.scenario
    hold = np.flatnonzero(sc.phase_mask("hold"))
    assert paper.limit_violations == 0 and paper.nonfinite == 0
    # The joint speeds decay to about 0, with no velocity reversal: no oscillation.
    assert paper.settle_speed < 0.01 and paper.settle_reversals == 0
    tail = np.abs(run.speed[hold[-len(hold) // 5 :]])
    assert tail.max() < 0.01
    # It settles where the weighted error is (locally) smallest: where every scheme settles.
    wx = run.task_weights[0]
    settled = {}
    for scheme in ALL_SCHEMES:
        r, _ = _run(name, "unreachable", scheme)
        settled[r.scheme] = math.hypot(wx * r.pos_error[hold[-1]], r.rot_error[hold[-1]])
    assert settled["Paper"] <= 1.001 * min(settled.values())
    # Undamped, for contrast, keeps oscillating against the boundary.
    _, undamped = _run(name, "unreachable", Undamped)
    assert undamped.settle_reversals > 10


@pytest.mark.parametrize("name", ROBOTS)
def test_unreachable_then_back_within_reach_recovers(name):
    _, paper = _run(name, "unreachable", Paper)
    assert paper.recovered
    # The trap the direction-aware weights remove: during the hold the arm converges onto the
    # stretched-arm singularity, and with the weights of (23) set from the distance alone the elbow
    # joints stay held back when the returning command asks them to move: the Puma 560 stays there
    # (86 mm left), the UR5 takes twice as long to get away (1.5 s against 0.8 s).
    run, literal = _run(name, "unreachable", PaperLiteral)
    assert literal.recovery_time > 1.5 * paper.recovery_time
    elbow = run.region_names.index("elbow")
    hold = run.scenario.phase_mask("hold")
    assert np.min(run.distances[hold, elbow]) < 0.01  # [m], deep inside the elbow region


@pytest.mark.parametrize("name", ROBOTS)
def test_limited_joint_stops_at_its_limit_and_leaves_it(name):
    run, paper = _run(name, "limit", Paper)
    sc = run.scenario
    j = sc.limit_joint
    upper = _robot(name).upper[j]
    assert paper.limit_violations == 0 and np.all(run.q[:, j] <= upper)
    # While the command is held beyond the limit the joint stands still at or before it ...
    beyond = sc.phase_mask("beyond")
    assert np.max(np.abs(run.speed[beyond, j])) < 0.01
    # ... and the other joints take over part of the task (the paper's approximate solution).
    assert np.max(np.abs(run.dq[beyond][:, [i for i in range(6) if i != j]])) > 0.0
    _, undamped = _run(name, "limit", Undamped)
    assert paper.unreachable_weighted_mean < undamped.unreachable_weighted_mean
    # No sticking: once the command is back within the range the joint follows it at once.
    assert paper.limit_stuck_time == 0.0
    assert paper.limit_leave_delay < 0.05
    leave = np.flatnonzero(sc.leave)
    assert run.q[leave[-1], j] < upper - math.radians(20.0)
    assert paper.recovered


@pytest.mark.parametrize("name", ROBOTS)
def test_limited_joint_slows_down_before_its_limit(name):
    _, paper = _run(name, "limit", Paper)
    _, undamped = _run(name, "limit", Undamped)
    assert paper.limit_arrival_speed < 0.5 * undamped.limit_arrival_speed
    # With the paper's single small alpha_0 (0.02) the limit weight only bites in the last degree of
    # the region (the penalty on the joint is alpha / w^2): the joint arrives nearly at full speed.
    _, single = _run(name, "limit", PaperSingleDamping)
    assert single.limit_arrival_speed > 0.5 * undamped.limit_arrival_speed
    assert paper.limit_arrival_speed < 0.5 * single.limit_arrival_speed


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("scheme", ALL_SCHEMES, ids=lambda s: s.__name__)
def test_no_limit_violation_and_no_nan_in_any_scheme_or_scenario(name, scheme):
    robot = _robot(name)
    for scenario in SCENARIOS:
        run, m = _run(name, scenario, scheme, True)
        assert m.limit_violations == 0 and m.nonfinite == 0, scenario
        assert np.all(np.isfinite(run.q)) and robot.within_limits(run.q)
        assert m.speed_ratio <= 1.0 + 1e-9, scenario


# --- robots without built-in regions (URDF) ---------------------------------------------------------


def test_scenarios_build_and_run_for_a_robot_from_urdf():
    from robustik.errors import ModelError
    from robustik.robots.external import example_robot_data_urdf

    try:
        path = example_robot_data_urdf("ur_description/urdf/ur5_robot.urdf")
    except ModelError:
        pytest.skip("example-robot-data is not installed")
    robot = Robot.from_urdf(path, base="base_link", tip="tool0")
    ws = Workspace(robot, builtin_regions=False)
    assert ws.region_names[0] == "sigma_1"
    assert ws.sigma_min(ws.wrist.q) < 1e-6  # found numerically, without built-in regions
    for scenario in SCENARIOS:
        sc = build_scenario(ws, scenario, quick=True)
        run = run_scenario(robot, SingularValues, sc, **PAPER_METHOD)
        m = compute_metrics(run)
        assert m.limit_violations == 0 and m.nonfinite == 0, scenario
        if scenario == "track":
            assert m.exact_fraction == 1.0


# --- claims -----------------------------------------------------------------------------------------


def test_claims_are_evaluated_from_the_numbers():
    table = {}
    for scenario in SCENARIOS:
        for scheme in ALL_SCHEMES:
            _, m = _run("puma560", scenario, scheme, True)
            table.setdefault(scenario, {})[m.scheme] = m
    claims = evaluate_claims(table, "Paper")
    assert [c.key for c in claims] == [
        "exact",
        "rates",
        "task",
        "smooth",
        "limit",
        "unreachable",
        "realtime",
        "safety",
    ]
    assert all(isinstance(c, Claim) and c.verdict in ("holds", "partly", "fails") for c in claims)
    verdict = {c.key: c.verdict for c in claims}
    assert verdict["exact"] == "holds" and verdict["safety"] == "holds" and verdict["realtime"] == "holds"
    # A verdict follows from the numbers: the unreachable claim holds when the arm settles without
    # oscillating and recovers (in the shortened script the Puma 560 has 0.3 s to recover, not enough).
    m = table["unreachable"]["Paper"]
    settles = m.settle_speed < 0.01 and m.settle_reversals == 0 and m.limit_violations == 0
    expected = "holds" if settles and m.recovered else "partly" if settles else "fails"
    assert verdict["unreachable"] == expected
    wins = where_others_win(table, "Paper")
    assert any(w.startswith("elbow:") and "Undamped" in w for w in wins)
    # A missing scenario is reported as such.
    assert evaluate_claims({}, "Paper")[0].verdict == "not run"
