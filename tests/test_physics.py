"""The physics slave against the closed forms of a servo, MuJoCo's own gravity torques, and the runner."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from robustik import InvalidParameter, ModelError, Paper, Robot, robots
from robustik.controller import Controller
from robustik.model import Joint, Mimic
from robustik.robots.external import ARMS
from robustik.sim.runner import run_scenario
from robustik.sim.scenarios import build_scenario
from robustik.sim.workspace import Workspace

mujoco = pytest.importorskip("mujoco")

from robustik.sim.physics import PhysicsSlave, ServoSettings, run_with_physics  # noqa: E402


def test_a_step_follows_the_second_order_closed_form():
    # kp = m w^2, kv = 2 zeta m w: q(t) = 1 - (1 + w t) exp(-w t) for zeta = 1, and the overshoot of
    # zeta = 0.5 is exp(-pi zeta / sqrt(1 - zeta^2)) = 16.3 %.
    # A link of 0.3 m turning about z (gravity does not act on it), and a ball on the axis.
    tip = np.eye(4)
    tip[0, 3] = 0.3
    for r in (Robot([Joint("j", lower=-3.0, upper=3.0)], tip), Robot([Joint("j", lower=-3.0, upper=3.0)])):
        rate = 1000.0
        for zeta in (1.0, 0.5):
            settings = ServoSettings(bandwidth_hz=5.0, damping_ratio=zeta, physics_hz=10_000.0)
            slave = PhysicsSlave(r, rate_hz=rate, settings=settings)
            slave.reset([0.0])
            q = np.array([slave.follow([0.1])[0] for _ in range(1000)]) / 0.1
            t = np.arange(1, 1001) / rate
            w = 2 * math.pi * 5.0
            if zeta == 1.0:
                np.testing.assert_allclose(q, 1 - (1 + w * t) * np.exp(-w * t), atol=5e-3)
            else:
                assert math.isclose(
                    q.max() - 1, math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), abs_tol=5e-3
                )


def test_holding_still_with_and_without_gravity_compensation():
    robot = robots.puma560()
    q0 = robot.mid_q() + 0.3
    held = PhysicsSlave(robot, rate_hz=250.0, q_nominal=q0)
    held.reset(q0)
    for _ in range(500):
        q = held.follow(q0)
    np.testing.assert_allclose(q, q0, atol=1e-6)
    sag = PhysicsSlave(robot, rate_hz=250.0, q_nominal=q0, settings=ServoSettings(gravity_compensation=False))
    sag.reset(q0)
    for _ in range(1500):
        q = sag.follow(q0)
    # At rest the servo's torque kp (q0 - q) carries gravity: MuJoCo's gravity torques at q, over kp.
    data = mujoco.MjData(sag.model)
    data.qpos[:] = q
    mujoco.mj_forward(sag.model, data)
    np.testing.assert_allclose(q0 - q, data.qfrc_bias / sag.kp, rtol=1e-3, atol=1e-7)
    assert np.max(np.abs(q0 - q)) > 1e-3


def test_torques_saturate_at_their_limits():
    robot = robots.puma560()
    slave = PhysicsSlave(robot, rate_hz=250.0, settings=ServoSettings(default_torque=20.0))
    q0 = robot.mid_q()
    slave.reset(q0)
    for _ in range(50):
        slave.follow(q0 + 1.0)
    assert any(slave.log_saturated)
    assert np.max(np.array(slave.log_torque) / slave.torque_limit) <= 1.0 + 1e-9
    np.testing.assert_array_equal(slave.torque_limit, 20.0)


def test_a_urdf_keeps_its_effort_limits():
    try:
        path = ARMS["ur10"].path()
    except ModelError as exc:
        pytest.skip(str(exc))
    robot = robots.get("ur10")
    slave = PhysicsSlave(robot, path, rate_hz=300.0)
    np.testing.assert_array_equal(slave.torque_limit, [330, 330, 150, 54, 54, 54])  # the URDF's effort
    assert slave.physics_hz == 1200.0


def test_run_with_physics_lags_by_two_zeta_over_omega():
    # For a command moving at constant speed, a critically damped servo lags by 2 zeta / w.
    robot = robots.puma560()
    sc = build_scenario(Workspace(robot, seed=0), "track", quick=True, seed=0)
    slave = PhysicsSlave(robot, rate_hz=sc.rate_hz)
    run, track = run_with_physics(robot, Paper(robot), sc, slave)
    assert run.q_measured is not None and run.q_measured.shape == run.q.shape
    assert abs(track.lag - 2 / (2 * math.pi * slave.settings.bandwidth_hz)) <= 1.5 / sc.rate_hz
    assert track.saturation == 0.0 and 0.0 < track.peak_torque_ratio < 1.0
    assert track.ideal_pos_max <= 1e-6 < track.pos_max
    assert 0.0 <= track.overshoot < 0.05
    assert set(track.to_dict()) >= {"pos_max", "lag", "overshoot", "saturation"}


@pytest.mark.parametrize("offset, synced", [(1e-3, False), (0.1, True)])
def test_runner_hands_a_departed_arm_to_sync(monkeypatch, offset, synced):
    # A servo's small lag is not fed back (the commands must lead it); an arm that departed is.
    robot = robots.planar((1.0, 0.7))
    sc = build_scenario(Workspace(robot, seed=0, builtin_regions=False), "track", quick=True, seed=0)
    seen = []

    class Offset:
        def reset(self, q0):
            self.q0 = q0

        def follow(self, q):
            return q + offset

    monkeypatch.setattr(Controller, "sync", lambda self, q: seen.append(np.array(q)), raising=False)
    run = run_scenario(robot, None, sc, slave=Offset())
    np.testing.assert_allclose(run.q_measured, run.q + offset)
    if synced:
        assert len(seen) == sc.steps
        np.testing.assert_array_equal(np.array(seen), run.q_measured)
    else:
        assert seen == []
    with pytest.raises(InvalidParameter, match="resync"):
        run_scenario(robot, None, sc, slave=Offset(), resync=float("nan"))


def test_errors():
    mimic = Robot([Joint("a"), Joint("b", mimic=Mimic("a", 2.0))])
    with pytest.raises(ModelError, match="mimic joints needs its URDF or MJCF"):
        PhysicsSlave(mimic, rate_hz=100.0)
    with pytest.raises(ModelError, match="has no joint"):
        PhysicsSlave(robots.ur5(), ARMS["panda"].path(), rate_hz=100.0)
    with pytest.raises(ValueError, match="bandwidth_hz"):
        ServoSettings(bandwidth_hz=0.0)
    with pytest.raises(ValueError, match="rate_hz"):
        PhysicsSlave(robots.ur5(), rate_hz=-1.0)


def test_missing_mujoco_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ModelError, match=r"pip install 'robustik\[mjcf\]'"):
        PhysicsSlave(robots.ur5(), rate_hz=100.0)
