"""The console's control loop without a browser: owner, deadman, hold, e-stop, scripts, settings, a server."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from robustik import Controller, InvalidInput, InvalidParameter, robots
from robustik.viz.teleop import ControlRefused, LocalBackend, ServerBackend, TeleopLoop, limit_nearness


def wait_until(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


@pytest.fixture
def loop():
    robot = robots.get("puma560")
    from robustik.sim.workspace import Workspace

    lp = TeleopLoop(LocalBackend(robot), Workspace(robot).nominal_q)
    lp.start()
    yield lp
    lp.stop()


def shifted(T, dx):
    T = T.copy()
    T[0, 3] += dx
    return T


def test_the_arm_follows_the_device_only_while_it_is_held_or_the_deadman_is_on(loop):
    assert loop.take_control(1) and not loop.take_control(2)
    T0 = loop.command_pose
    target = shifted(T0, 0.05)
    loop.set_device(1, target)
    time.sleep(0.2)
    np.testing.assert_allclose(loop.robot.fk(loop.q)[:3, 3], T0[:3, 3], atol=1e-9)  # not held: it holds
    loop.grab(1, True)
    assert loop.mode == "follow"
    assert wait_until(lambda: np.linalg.norm(loop.robot.fk(loop.q)[:3, 3] - target[:3, 3]) < 1e-6)
    further = shifted(target, 0.05)
    loop.set_device(1, further)
    time.sleep(0.01)
    loop.grab(1, False)  # released mid-motion: the arm stops where it is
    assert loop.mode == "hold"
    time.sleep(0.3)  # the controller brakes
    q = loop.q
    time.sleep(0.2)
    np.testing.assert_allclose(loop.q, q, atol=1e-9)  # and holds where it stopped, short of the target
    assert np.linalg.norm(loop.robot.fk(q)[:3, 3] - further[:3, 3]) > 0.01
    loop.set_deadman(1, True)
    loop.set_device(1, target)
    assert wait_until(lambda: np.linalg.norm(loop.robot.fk(loop.q)[:3, 3] - target[:3, 3]) < 1e-6)
    assert loop.mode == "follow"


def test_only_the_owner_commands_and_anyone_stops(loop):
    assert loop.take_control(1)
    with pytest.raises(ControlRefused, match="client 2 does not have control"):
        loop.set_device(2, np.eye(4))
    with pytest.raises(ControlRefused):
        loop.grab(2, True)
    with pytest.raises(ControlRefused):
        loop.hand_over(2)
    loop.estop()  # any client may
    q = loop.q
    time.sleep(0.1)
    np.testing.assert_array_equal(loop.q, q)
    with pytest.raises(ControlRefused):
        loop.release_estop(2)
    with pytest.raises(ControlRefused, match="e-stop"):
        loop.play(1, "x", np.repeat(loop.command_pose[None], 3, axis=0))
    loop.release_estop(1)
    assert loop.mode == "hold"
    loop.hand_over(1)
    assert loop.owner is None and loop.take_control(2)
    loop.disconnect(2)
    assert loop.owner is None


def test_a_script_plays_then_the_arm_holds_at_its_end(loop):
    loop.take_control(1)
    T0 = loop.command_pose
    script = np.stack([shifted(T0, 0.0005 * k) for k in range(60)])
    loop.play(1, "line", script)
    assert loop.mode == "play" and loop.script[0] == "line"
    assert wait_until(lambda: loop.mode == "hold", timeout=3)
    # It holds at the script's last pose (reached within the controller's braking).
    assert wait_until(lambda: np.linalg.norm(loop.robot.fk(loop.q)[:3, 3] - script[-1, :3, 3]) < 1e-6)
    with pytest.raises(InvalidInput):
        loop.play(1, "bad", np.zeros((3, 3)))


def test_settings_rebuild_the_controller_between_cycles(loop):
    loop.take_control(1)
    loop.configure(1, scheme="Undamped", speed_scale=0.5)
    b = loop.backend
    assert type(b.controller.scheme).__name__ == "Undamped"
    np.testing.assert_allclose(b.max_speed, 0.5 * Controller(loop.robot).max_speed)
    loop.configure(1, rate_hz=200.0)
    assert b.rate_hz == 200.0
    assert wait_until(lambda: loop.timing().cycles > 50)
    assert loop.timing().nominal_ms == pytest.approx(5.0)
    with pytest.raises(InvalidParameter):
        loop.configure(1, scheme="Nonsense")
    with pytest.raises(InvalidParameter):
        loop.configure(1, speed_scale=2.0)
    with pytest.raises(ControlRefused):
        loop.configure(2, rate_hz=100.0)


def turned(T, axis, angle):
    """``T`` turned by ``angle`` [rad] about its own ``axis`` (0, 1, 2: x, y, z)."""
    from robustik.spatial import so3_exp

    w = np.zeros(3)
    w[axis] = angle
    T = T.copy()
    T[:3, :3] = T[:3, :3] @ so3_exp(w)
    return T


def angle_between(a, b):
    """The angle [rad] between two unit vectors."""
    return float(np.arccos(np.clip(a @ b, -1.0, 1.0)))


def rotation_between(A, B):
    """The angle [rad] of the rotation from pose ``A``'s orientation to ``B``'s."""
    c = 0.5 * (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0)
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def test_the_task_and_redundancy_rebuild_the_controller_and_a_position_task_leaves_the_tool_free(loop):
    from robustik.controller import Posture

    loop.take_control(1)
    loop.configure(1, task="position", redundancy="Posture")
    b = loop.backend
    ctrl = b.controller
    np.testing.assert_array_equal(ctrl.task_mask, [1, 1, 1, 0, 0, 0])
    assert ctrl.task_frame == "base" and isinstance(ctrl.redundancy, Posture)
    assert (b.task, b.redundancy, b.scheme_name) == ("position", "Posture", "Default")
    assert b.redundant  # 6 joints, 3 rows
    T0 = loop.command_pose
    target = turned(shifted(T0, 0.04), 2, 0.5)  # a turn the task leaves free
    loop.set_device(1, target)
    loop.grab(1, True)
    assert wait_until(lambda: np.linalg.norm(loop.robot.fk(loop.q)[:3, 3] - target[:3, 3]) < 1e-9)
    time.sleep(0.1)
    T = loop.robot.fk(loop.q)
    np.testing.assert_allclose(T[:3, 3], target[:3, 3], atol=1e-9)  # the position exactly
    assert rotation_between(T, target) > 0.3  # the orientation free: not turned to the target's
    rec = ctrl.last
    np.testing.assert_array_equal(rec.task_error[3:], 0.0)
    assert rec.rot_error > 0.1  # the full pose's error, which is not the task's
    h = loop.history.last(10)
    np.testing.assert_array_equal(h["rot_error"], 0.0)  # the plots show the task's rows
    assert np.all(h["pos_error"] < 1e-9)
    loop.grab(1, False)


def test_the_axis_task_follows_the_tool_axis_and_leaves_the_roll_free(loop):
    loop.take_control(1)
    loop.configure(1, task="axis", redundancy="None")
    b = loop.backend
    ctrl = b.controller
    np.testing.assert_array_equal(ctrl.task_mask, [1, 1, 1, 1, 1, 0])
    assert ctrl.task_frame == "tool" and ctrl.redundancy is None and b.redundant
    T0 = loop.command_pose
    target = turned(turned(shifted(T0, 0.03), 0, 0.1), 2, 0.5)  # tilted, and rolled about the tool's z
    loop.set_device(1, target)
    loop.grab(1, True)
    assert wait_until(lambda: np.linalg.norm(loop.robot.fk(loop.q)[:3, 3] - target[:3, 3]) < 1e-9)
    time.sleep(0.1)
    T = loop.robot.fk(loop.q)
    assert angle_between(T[:3, 2], target[:3, 2]) < 1e-8  # the tool's z axis is the target's
    assert angle_between(T[:3, 0], target[:3, 0]) > 0.2  # its roll is free
    loop.grab(1, False)
    loop.configure(1, task="pose")  # the objective is kept; with six rows it has nothing to act on
    assert (b.task, b.redundancy, b.redundant) == ("pose", "None", False)
    np.testing.assert_array_equal(b.controller.task_mask, np.ones(6))
    with pytest.raises(InvalidParameter, match="unknown task"):
        loop.configure(1, task="orientation")
    with pytest.raises(InvalidParameter, match="unknown redundancy"):
        loop.configure(1, redundancy="Nullspace")
    assert b.task == "pose"  # a refused setting changes nothing


def test_redundancy_names_are_read_in_any_case_and_with_hyphens():
    from robustik.viz.teleop import REDUNDANCY, redundancy_name

    assert redundancy_name("limit-barrier") == "Limit barrier"
    assert redundancy_name("MID_RANGE") == "Mid-range"
    assert [redundancy_name(name) for name in REDUNDANCY] == list(REDUNDANCY)


def test_reset_puts_the_arm_at_a_posture(loop):
    loop.take_control(1)
    q0 = loop.robot.mid_q()
    loop.reset(1, q0)
    np.testing.assert_allclose(loop.q, q0, atol=1e-9)
    with pytest.raises(InvalidInput):
        loop.reset(1, np.full(6, 10.0))


def test_the_period_is_measured_and_reported(loop):
    assert wait_until(lambda: loop.timing().cycles >= 100)
    t = loop.timing()
    assert t.nominal_ms == pytest.approx(1000.0 / 300.0)
    assert t.p50_ms > 0 and t.p99_ms >= t.p50_ms and t.max_ms >= t.p99_ms
    assert "p99" in t.text() and "nominal" in t.text()
    h = loop.history.last(50)
    assert h["q"].shape == (50, 6) and np.all(np.isfinite(h["damping"]))


def test_limit_nearness_is_one_at_a_limit_and_zero_far_from_it():
    robot = robots.get("puma560")
    q = robot.mid_q()
    q[1] = robot.upper[1]
    near = limit_nearness(robot, q)
    assert near[1] == 1.0 and near[0] == 0.0


def test_the_console_drives_a_running_server_and_shows_its_replies():
    from robustik.server import TeleopServer

    robot = robots.get("puma560")
    from robustik.sim.workspace import Workspace

    q0 = Workspace(robot).nominal_q
    server = TeleopServer(Controller(robot), port=0, q0=q0, session_timeout=2.0)
    thread = threading.Thread(target=server.serve_forever, kwargs={"duration": 20.0}, daemon=True)
    thread.start()
    host, port = server.address
    backend = ServerBackend(robot, host, port)
    lp = TeleopLoop(backend)
    assert lp.backend.rate_hz == 300.0
    lp.start()
    try:
        lp.take_control(1)
        target = shifted(lp.command_pose, 0.03)
        lp.set_device(1, target)
        lp.grab(1, True)
        assert wait_until(lambda: np.linalg.norm(robot.fk(lp.q)[:3, 3] - target[:3, 3]) < 1e-6)
        np.testing.assert_allclose(server.controller.q, lp.q)  # the server's arm is where the console says
        h = lp.history.last(100)
        assert np.all(np.isfinite(h["distances"])) and np.all(np.isnan(h["joint_weights"]))
        with pytest.raises(ControlRefused):
            lp.configure(1, rate_hz=100.0)
        for setting in ({"task": "position"}, {"redundancy": "Posture"}):
            with pytest.raises(ControlRefused, match="its own"):
                lp.configure(1, **setting)
        lp.estop()
        time.sleep(0.1)
        q = lp.q
        time.sleep(0.1)
        np.testing.assert_array_equal(server.controller.q, q)  # nothing sent: the server holds
        lp.release_estop(1)
        assert lp.mode == "hold"
    finally:
        lp.stop()
        server.stop()
        thread.join(timeout=5)


def test_robustik_view_serves_prints_its_url_and_the_period(capsys):
    from robustik import cli

    assert cli.main(["view", "puma560", "--port", "0", "--duration", "1.0"]) == 0
    out = capsys.readouterr().out
    assert "robustik view: puma560 (simple shapes) at http://127.0.0.1:" in out
    assert "control thread: period p50" in out and "p99" in out


def test_robustik_view_refuses_bad_arguments(capsys):
    from robustik import cli

    assert cli.main(["view", "puma560", "--connect", "nonsense", "--port", "0"]) == 2
    assert "--connect takes HOST:PORT" in capsys.readouterr().err
    assert cli.main(["view", "puma560", "--duration", "-1"]) == 2
    assert cli.main(["view", "puma560", "--scheme", "Nonsense", "--port", "0"]) == 2
    assert cli.main(["view", "puma560", "--redundancy", "Nonsense", "--port", "0"]) == 2
    assert "unknown redundancy objective" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["view", "puma560", "--task", "orientation"])
    capsys.readouterr()
    assert cli.main(["view", "puma560", "--connect", "127.0.0.1:9870", "--task", "position"]) == 2
    assert "--task: with --connect the server's settings are its own" in capsys.readouterr().err


def test_robustik_view_starts_with_the_task_and_redundancy_given():
    from robustik import cli
    from robustik.commands.view import build_console

    argv = ["view", "puma560", "--port", "0", "--task", "position", "--redundancy", "mid-range"]
    console = build_console(cli.build_parser().parse_args(argv))
    try:
        b = console.loop.backend
        assert (b.task, b.redundancy) == ("position", "Mid-range")
        np.testing.assert_array_equal(b.controller.task_mask, [1, 1, 1, 0, 0, 0])
        assert "task: Position only (3 rows, base frame)" in console._running.content
    finally:
        console.close()


def test_the_library_and_the_command_line_import_neither_viser_nor_playwright():
    import subprocess
    import sys

    code = (
        "import sys, robustik, robustik.cli, robustik.viz.replay, robustik.sim.report\n"
        "robustik.cli.build_parser()\n"
        "print(sorted(m for m in ('viser', 'playwright', 'trimesh') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_a_scenario_script_starts_where_the_arm_is_and_ends_as_the_scenario():
    from robustik.sim.scenarios import build_scenario
    from robustik.viz.teleop import postures, scenario_script

    robot = robots.get("puma560")
    table = postures(robot)
    assert {"nominal", "mid-range", "wrist singular"} <= set(table)
    assert all(robot.within_limits(q) for q in table.values())
    q = table["mid-range"]
    script = scenario_script(robot, "track", q, 300.0)
    np.testing.assert_allclose(script[0], robot.fk(q), atol=1e-5)  # the approach's first small step
    np.testing.assert_allclose(script[-1], build_scenario(robot, "track").targets[-1])
