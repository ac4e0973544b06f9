"""Position IK on the built-in Panda: one target, the answer checked by forward kinematics."""

import numpy as np

import robustik
from robustik import robots

robot = robots.panda()
rng = np.random.default_rng(0)
target = robot.fk(robot.random_q(rng))  # (4, 4) tip pose in the base frame [m]

res = robustik.ik(robot, target, q0=robot.mid_q(), seed=0)
print(f"success {res.success} after {res.iterations} iterations ({res.restarts} restarts)")
print(f"position error {res.pos_error:.2e} m, rotation error {res.rot_error:.2e} rad")
assert res.success and robot.within_limits(res.q)
