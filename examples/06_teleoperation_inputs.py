"""A spacemouse on a 5-joint arm: a tool-frame twist, the roll left free, a clutch, a sync and a hold."""

import numpy as np

import robustik
from robustik.robots.external import load_arm

robot = load_arm("so101")  # the SO-101 (5 joints): it cannot turn its tool about every axis
# Position and the tool's z axis; the roll about that axis is free (rows in the tool's axes).
ctrl = robustik.Controller(robot, rate_hz=300, task_mask=[1, 1, 1, 1, 1, 0], task_frame="tool")
q = robot.mid_q()
ctrl.reset(q)
T0 = ctrl.commanded_pose()

# 2 cm/s along the tool's z axis while turning about it (a sideways move with the z axis held
# still is beyond a 5-joint arm: its z axis stays in the plane of the arm).
twist = np.array([0.0, 0.0, 0.02, 0.0, 0.0, 0.3])
for _ in range(300):  # one second
    q = ctrl.step_twist(twist, frame="tool")
expected = T0 @ robustik.spatial.se3_exp(twist * 1.0)
T = robot.fk(q)
axis = np.degrees(np.arccos(min(1.0, T[:3, 2] @ expected[:3, 2])))
miss = np.linalg.norm(T[:3, 3] - expected[:3, 3]) * 1e3  # [mm]
print(f"after 1 s of twist: {miss:.4f} mm, {axis:.4f} deg from T0 exp(xi)")

ctrl.clutch(False)  # the operator lets go and re-anchors: the arm holds the commanded pose
for _ in range(30):
    q = ctrl.step_twist(10 * twist)  # ignored while the clutch is open
ctrl.clutch(True)

measured = q + 0.01  # the real arm is 10 mrad off: carry on from it, the scheme's state kept
ctrl.sync(np.clip(measured, robot.lower, robot.upper))
q = ctrl.step_twist(twist)
print(f"velocity command after the sync: {np.round(ctrl.velocity, 3)} rad/s")

for _ in range(60):  # stop within the acceleration limits instead of in one cycle
    q = ctrl.hold()
print(f"speed after the hold: {np.abs(ctrl.velocity).max():.2e} rad/s")
assert robot.within_limits(q)
