"""Robot models: a DH table by hand, a built-in arm, and the forward kinematics and Jacobian of both."""

import math

import numpy as np

from robustik import Robot, robots

# A planar 2R arm from a standard DH table: link lengths a, offsets d [m], twists alpha [rad].
arm = Robot.from_dh(
    a=[0.5, 0.4], d=[0.0, 0.0], alpha=[0.0, 0.0], lower=[-3.0] * 2, upper=[3.0] * 2, name="planar_2r"
)
q = np.array([0.3, 0.6])
T, J = arm.fk_jacobian(q)  # (4, 4) tip pose, (6, n) geometric Jacobian
x = 0.5 * math.cos(0.3) + 0.4 * math.cos(0.9)
print(f"{arm.name}: n = {arm.n}, tip x = {T[0, 3]:.4f} m (closed form {x:.4f}), reach {arm.reach:.2f} m")
assert abs(T[0, 3] - x) < 1e-12

ur5 = robots.ur5()
print(f"{ur5.name}: joints {ur5.joint_names}")
print(f"limits [rad]: {np.round(ur5.lower, 3)} .. {np.round(ur5.upper, 3)}")
T, J = ur5.fk_jacobian(ur5.mid_q())
print(f"Jacobian at the middle of the ranges: shape {J.shape}, rank {np.linalg.matrix_rank(J)}")
