"""The paper's solver alone, equation (17): a weighted damped least-squares step from a Jacobian."""

import numpy as np

import robustik
from robustik import robots

robot = robots.puma560()
q = np.radians([10, 30, -60, 10, 45, 10])
J = robot.jacobian(q)  # (6, 6)
dx = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])  # a 1 cm step along x [m]

# dq minimises ||Wx (dx - J dq)||^2 + damping ||Wq^-1 dq||^2
for damping in (0.0, 1e-3, 1e-1):
    dq = robustik.wdls(J, dx, wx=np.ones(6), wq=np.ones(6), damping=damping)
    residual = np.linalg.norm(J @ dq - dx)
    print(f"damping {damping:7.0e}: |dq| = {np.linalg.norm(dq):.4f} rad, residual {residual:.2e} m")

# A joint weight near 0 holds that joint back.
wq = np.ones(6)
wq[0] = 1e-3
dq = robustik.wdls(J, dx, wx=np.ones(6), wq=wq, damping=1e-3)
print(f"with joint 1 held back: dq[0] = {dq[0]:.2e} rad")
