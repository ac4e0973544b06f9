"""The recovery of a controller stuck at a still command: out of reach, the search's back-off, warm-up.

The case: an SO-101 (5 joints) through the tracking evaluation's hard run (out to 1.5x its reach and
back, a 2.5 rad tool twist, a hold). Its final pose is out of reach; on the way back the elbow stops
at its lower limit, a local minimum of the error far above the least one. The oracle of the least
error is scipy's bounded least squares of the same weighted residual from many starts.
"""

from __future__ import annotations

import subprocess
import sys
import threading

import numpy as np
import pytest
from scipy.optimize import least_squares

import robustik.controller.core as core
from robustik import Controller, robots
from robustik.sim.tracking import exact_paths, hard_run
from robustik.spatial import so3_exp, so3_log


@pytest.fixture(scope="module")
def so101_hard():
    robot = robots.get("so101")
    case = hard_run(robot, exact_paths(robot, 4, seed=0)[0].q0)
    return robot, case


def _run(robot, case, extra_hold=0, **kw):
    ctrl = Controller(robot, **kw)
    ctrl.reset(case.q0)
    targets = list(case.targets) + [case.targets[-1]] * extra_hold
    Q = np.array([ctrl.step(T) for T in targets])
    return ctrl, Q


def _residual(robot, wx, target):
    def f(q):
        T = robot.fk(q)
        e = np.concatenate([target[:3, 3] - T[:3, 3], so3_log(target[:3, :3] @ T[:3, :3].T)])
        return wx * e

    return f


def _least_cost(robot, wx, target, starts):
    f = _residual(robot, wx, target)
    best = np.inf
    for q0 in starts:
        sol = least_squares(f, q0, bounds=(robot.lower, robot.upper), xtol=1e-12, ftol=1e-12)
        best = min(best, float(np.sum(sol.fun**2)))
    return best


def test_a_command_out_of_reach_leaves_a_local_minimum_for_a_much_lower_one(so101_hard, monkeypatch):
    robot, case = so101_hard
    target = case.targets[-1]
    ctrl, Q = _run(robot, case)
    wx = np.array(ctrl.scheme.wx)
    f = _residual(robot, wx, target)
    rng = np.random.default_rng(0)
    starts = [Q[-1], case.q0, *rng.uniform(robot.lower, robot.upper, (30, robot.n))]
    least = _least_cost(robot, wx, target, starts)
    end = float(np.sum(f(Q[-1]) ** 2))
    assert end <= 1.05 * least + 1e-12, (end, least)
    # Safe on the way: within the limits, the speed and the acceleration limits.
    v = np.diff(np.vstack([case.q0, Q]), axis=0) / ctrl.dt
    a = np.diff(np.vstack([np.zeros(robot.n), v]), axis=0) / ctrl.dt
    assert np.all(Q >= robot.lower) and np.all(Q <= robot.upper)
    assert np.all(np.abs(v) <= ctrl.max_speed * (1 + 1e-9))
    assert np.all(np.abs(a) <= ctrl.max_acceleration * (1 + 1e-6))
    # Without moving to configurations that do not reach the command, the arm stays at the elbow's
    # limit, with many times the least error.
    monkeypatch.setattr(core, "_RECOVERY_GAIN", 0.0)
    _, Q_exact_only = _run(robot, case)
    stuck = float(np.sum(f(Q_exact_only[-1]) ** 2))
    assert stuck > 20 * least, (stuck, least)
    assert Q_exact_only[-1][2] == pytest.approx(robot.lower[2], abs=1e-9)


def test_searches_for_a_held_command_back_off_and_resume_when_it_moves(so101_hard):
    robot, case = so101_hard
    # From the third path's start the search finds nothing much lower: the arm stays stuck, and
    # held for 10 s more (about 120 stuck windows of 0.1 s) a search every window would be 120.
    case = hard_run(robot, exact_paths(robot, 4, seed=0)[2].q0)
    ctrl, _ = _run(robot, case, extra_hold=3000)
    assert ctrl.last.limit_clamped and ctrl.last.pos_error > 1e-3
    windows = (len(case.targets) - case.hold_start + 3000) / 30
    assert ctrl.recoveries <= np.log2(windows) + 3, ctrl.recoveries
    # A command moved by 5 mm is a new one: searched for within a few windows once it is still.
    before = ctrl.recoveries
    moved = case.targets[-1].copy()
    moved[:3, 3] += [0.005, 0.0, 0.0]
    for _ in range(300):
        ctrl.step(moved)
    assert ctrl.recoveries > before


def test_a_controller_is_ready_to_step_when_built():
    # The first call of a compiled function in a process loads it (tens of ms): construction does
    # it, for the step and for the recovery's IK, so that the first cycles of a loop do not wait.
    code = (
        "from robustik import Controller, robots\n"
        "from robustik.controller.step import control_cycle_at\n"
        "from robustik.ik import _ik_single\n"
        "assert not control_cycle_at.signatures and not _ik_single.signatures\n"
        "import threading\n"
        "Controller(robots.puma560())\n"
        "assert control_cycle_at.signatures and _ik_single.signatures\n"
        "assert any(t.name.startswith('robustik-recovery') for t in threading.enumerate())\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def test_a_built_controller_loads_no_kernel_in_its_loop():
    # What a teleoperation loop calls (steps, the distances the server reads for every reply, the
    # hold) must not load or compile a kernel after construction: on an empty cache that took over a
    # second, in the middle of a session (the server's watchdog fired).
    code = (
        "import sys, numpy as np, numba\n"
        "import robustik\n"
        "from robustik import Controller, robots\n"
        "def loaded():\n"
        "    out = {}\n"
        "    for name, module in list(sys.modules.items()):\n"
        "        if name.startswith('robustik'):\n"
        "            for key, value in vars(module).items():\n"
        "                if isinstance(value, numba.core.dispatcher.Dispatcher):\n"
        "                    out[name + '.' + key] = len(value.signatures)\n"
        "    return out\n"
        "robot = robots.ur5()\n"
        "ctrl = Controller(robot)\n"
        "q0 = robot.mid_q() + 0.1\n"
        "ctrl.reset(q0)\n"
        "before = loaded()\n"
        "T0 = robot.fk(q0)\n"
        "for i in range(50):\n"
        "    T = T0.copy()\n"
        "    T[0, 3] += 1e-3 * i\n"
        "    ctrl.step(T)\n"
        "    ctrl.scheme.distances.tolist()\n"
        "for i in range(20):\n"
        "    ctrl.hold()\n"
        "ctrl.state()\n"
        "after = loaded()\n"
        "new = {k: v for k, v in after.items() if v != before.get(k, 0)}\n"
        "assert not new, new\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


@pytest.mark.parametrize(
    ("mask", "frame", "change", "same"),
    [
        ((1, 1, 1, 1, 1, 0), "tool", "roll", True),  # a turn about the free axis is the same command
        ((1, 1, 1, 1, 1, 0), "tool", "tilt", False),
        ((1, 1, 1, 0, 0, 0), "base", "tilt", True),  # the rotation is free
        ((1, 1, 1, 0, 0, 0), "base", "shift", False),
        ((1, 1, 1, 1, 1, 1), "base", "roll", False),
        ((1, 1, 1, 1, 1, 1), "base", "small", True),
    ],
)
def test_a_search_backs_off_for_the_same_command_in_the_task_rows(mask, frame, change, same):
    # The commands the back-off counts as one: equal in the task's rows within 1 mm and 0.01 rad.
    robot = robots.puma560()
    T = robot.fk(np.radians([10, 30, -60, 10, 45, 10]))
    other = T.copy()
    if change == "roll":  # 0.5 rad about the tool's own z axis
        other[:3, :3] = T[:3, :3] @ so3_exp(np.array([0.0, 0.0, 0.5]))
    elif change == "tilt":  # 0.05 rad about the tool's x axis
        other[:3, :3] = T[:3, :3] @ so3_exp(np.array([0.05, 0.0, 0.0]))
    elif change == "shift":
        other[:3, 3] += [0.002, 0.0, 0.0]
    else:  # 0.5 mm and 5 mrad
        other[:3, 3] += [0.0005, 0.0, 0.0]
        other[:3, :3] = so3_exp(np.array([0.0, 0.005, 0.0])) @ T[:3, :3]
    assert core._same_command(T, other, np.array(mask, dtype=float), frame == "tool") is same


@pytest.mark.parametrize(("task", "start"), [("axis", 0), ("axis", 3)])
def test_a_masked_task_stuck_at_a_limit_recovers_to_its_command(task, start, monkeypatch):
    # Position and tool axis (roll free): after the hard run the SO-101 stops with its elbow at
    # the lower limit, 3-6 cm and 0.2-0.3 rad off a command that another configuration reaches.
    from robustik.sim.tracking import TASKS, task_case

    robot = robots.get("so101")
    case = task_case(hard_run(robot, exact_paths(robot, 4, seed=0)[start].q0), task, 0)
    mask, frame = TASKS[task]

    def end_error():
        ctrl = Controller(robot, task_mask=mask, task_frame=frame)
        ctrl.reset(case.q0)
        for T in case.targets:
            q = ctrl.step(T)
        e = core._task_error(robot.fk(q), case.targets[-1], np.array(mask), frame == "tool")
        return np.linalg.norm(e[:3]), np.linalg.norm(e[3:])

    pos, rot = end_error()
    assert pos < 1e-9 and rot < 1e-9
    monkeypatch.setattr(core.Controller, "_search_poses", lambda *args: [])
    pos, rot = end_error()
    assert pos > 0.01 and rot > 0.1


def test_a_redundant_arm_at_a_limit_moves_to_a_solution_sooner_than_its_nearest(monkeypatch):
    # The Panda through the hard run: the tool twist stops the wrist roll at its upper limit, 0.4 rad
    # short. IK from the stuck configuration lands on the nearest point of the self-motion, where
    # the roll turns 5.1 rad back (1.96 s at its speed limit: more than the 2 s hold leaves after the
    # 0.1 s the stuck detection waits); the search's other starts find one the joints reach sooner,
    # and the arm ends the hold exact.
    from robustik.ik import ik

    robot = robots.get("panda")
    case = hard_run(robot, exact_paths(robot, 5, seed=0, seconds=10.0)[0].q0)
    found = []
    search = core.Controller._search

    def recorded(self, target, q, *args):
        out = search(self, target, q, *args)
        found.append((target, q, out))
        return out

    monkeypatch.setattr(core.Controller, "_search", recorded)
    _, Q = _run(robot, case)
    target, q, best = found[0]
    assert best is not None
    T = robot.fk(best)
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 1e-5
    assert np.linalg.norm(so3_log(target[:3, :3] @ T[:3, :3].T)) < 1e-5
    nearest = ik(robot, target, q0=q, seed=0, max_iter=400, secondary="q0")
    assert nearest.success
    speed = np.asarray(robot.max_speed)
    assert np.max(np.abs(best - q) / speed) < np.max(np.abs(nearest.q - q) / speed) - 0.1
    T = robot.fk(Q[-1])
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 1e-9
    assert np.linalg.norm(so3_log(target[:3, :3] @ T[:3, :3].T)) < 1e-9


def test_the_search_runs_beside_the_loop_and_its_timing_changes_nothing(so101_hard, monkeypatch):
    # The search runs in a worker thread and its result is applied a fixed number of cycles after
    # it started: a search that takes 40 ms longer (the cycle waits for it) gives the same motion,
    # bit for bit, and the arm starts towards the new configuration at that cycle.
    import time

    from robustik.controller import RECOVERING

    robot, case = so101_hard

    def run():
        ctrl = Controller(robot)
        ctrl.reset(case.q0)
        Q, started = [], []
        for T in case.targets:
            before = ctrl.recoveries
            Q.append(ctrl.step(T))
            if ctrl.recoveries > before:
                started.append(len(Q) - 1)
        return np.array(Q), started, ctrl

    Q, started, _ = run()
    assert started, "the hard run searched"
    search = core.Controller._search

    def slow(self, *args):
        time.sleep(0.04)
        return search(self, *args)

    monkeypatch.setattr(core.Controller, "_search", slow)
    Q_slow, started_slow, _ = run()
    assert started_slow == started
    np.testing.assert_array_equal(Q_slow, Q)
    # The first search moved the arm: its recovery steps begin the configured number of cycles on.
    ctrl2 = Controller(robot)
    ctrl2.reset(case.q0)
    flags = []
    for T in case.targets[: started[0] + ctrl2._search_cycles + 2]:
        ctrl2.step(T)
        flags.append(bool(ctrl2.flags & RECOVERING))
    # Started after cycle k's step, applied after cycle k + cycles' step: the next one moves.
    assert flags.index(True) == started[0] + ctrl2._search_cycles + 1


def test_a_search_that_fails_leaves_the_loop_running(so101_hard, monkeypatch):
    # A search that raises one of the project's errors (say, a pose its IK refuses) found nothing:
    # the step goes on, as without the search.
    from robustik import InvalidInput

    robot, case = so101_hard

    def refuse(self, *args):
        raise InvalidInput("refused")

    monkeypatch.setattr(core.Controller, "_search", refuse)
    ctrl, Q = _run(robot, case)
    assert ctrl.recoveries > 0
    monkeypatch.setattr(core.Controller, "_search", lambda self, *args: None)
    _, Q_none = _run(robot, case)
    np.testing.assert_array_equal(Q, Q_none)


def test_a_process_makes_a_worker_of_its_own(so101_hard, monkeypatch):
    # A process forked after a controller was built has a copy of the worker's executor but no
    # thread behind it (GNU OpenMP, which the compiled kernels may use, refuses to run after a fork,
    # so this is what such a process would see): an executor recorded for another process is
    # replaced, not waited on, and a search started by another process is dropped.
    from concurrent.futures import Future, ThreadPoolExecutor

    robot, case = so101_hard
    ctrl, Q = _run(robot, case)
    dead = ThreadPoolExecutor(max_workers=1)
    dead.shutdown()
    monkeypatch.setattr(core, "_SEARCHER", [(-1, dead)])
    ctrl2, Q2 = _run(robot, case)
    assert ctrl2.recoveries == ctrl.recoveries > 0
    np.testing.assert_array_equal(Q2, Q)
    assert core._SEARCHER[0][1] is not dead
    # A search of another process never ends here; waited on, this one fails the step after 2 s.
    never: Future = Future()
    timer = threading.Timer(2.0, never.set_exception, (RuntimeError("waited on another process"),))
    timer.start()
    ctrl2._pending = (never, 1, ctrl2._pr.mask.copy(), -1)
    ctrl2.step(case.targets[-1])
    assert ctrl2._pending is None
    timer.cancel()
