"""Batch IK: many targets in one compiled, parallel call; the same answers as one call per target."""

import numpy as np

import robustik
from robustik import robots

robot = robots.ur5()
rng = np.random.default_rng(1)
targets = robot.fk(robot.random_q(rng, 500))  # (500, 4, 4)

batch = robustik.ik_batch(robot, targets, seed=7)
print(f"{batch.success.mean():.1%} solved, median {np.median(batch.iterations):.0f} iterations")

# Target i gets the random stream of (seed, i): chunks of the batch, solved apart with their
# first_index, give the same answers as the whole batch (on any number of threads or machines).
chunk = robustik.ik_batch(robot, targets[300:], seed=7, first_index=300)
assert np.array_equal(chunk.q, batch.q[300:])
# A single solve is target 0 of a batch with the same seed.
assert np.array_equal(robustik.ik(robot, targets[0], seed=7).q, batch.q[0])
