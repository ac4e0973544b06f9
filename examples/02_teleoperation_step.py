"""The teleoperation slave: control steps towards a commanded pose, within the joint and speed limits."""

import numpy as np

import robustik
from robustik import robots

robot = robots.puma560()
ctrl = robustik.Controller(robot, rate_hz=300)  # the paper's scheme for a built-in robot
q = np.radians([10, 30, -60, 10, 45, 10])
ctrl.reset(q)

T_start = robot.fk(q)
for i in range(300):  # one second at 300 Hz: the tool moves 2 cm up
    T_master = robustik.spatial.transl(0.0, 0.0, 0.02 * (i + 1) / 300) @ T_start
    q = ctrl.step(T_master)

last = ctrl.last
print(f"damping {last.damping:.3g}, joint weights {np.round(last.joint_weights, 3)}")
error = np.linalg.norm(robot.fk(q)[:3, 3] - T_master[:3, 3])
print(f"tip error after the last step: {error * 1e3:.3f} mm")
assert robot.within_limits(q)
