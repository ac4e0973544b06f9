"""µs per forward kinematics + Jacobian call, single and batched, against Pinocchio in the same run.

Robots: the example-robot-data URDFs of the UR5 (6 joints, tip ``tool0``) and the Panda (7 joints, tip
``panda_hand_tcp``), loaded by both libraries. Pinocchio is timed as ``forwardKinematics`` +
``updateFramePlacement`` + ``computeFrameJacobian`` (LOCAL_WORLD_ALIGNED), and as the cheaper
``computeJointJacobians`` + ``updateFramePlacement`` + ``getFrameJacobian``; the faster of the two is the
reference. Batched: 10,000 configurations in one call, against Pinocchio called in a Python loop; ours
on all cores and, for a per-core comparison, on one thread.

Run: ``python benchmarks/bench_kinematics.py [--quick]``. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

import robustik
from robustik import Robot
from robustik.commands.bench import cpu_name
from robustik.robots.external import example_robot_data_urdf

MODELS = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "base_link", "tool0"),
    "panda": ("panda_description/urdf/panda.urdf", "panda_link0", "panda_hand_tcp"),
}


def best_us(fn: Callable[[], object], number: int, repeat: int = 7) -> float:
    """Median over ``repeat`` runs of the mean µs per call over ``number`` calls."""
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        runs.append((time.perf_counter() - t0) / number * 1e6)
    return float(np.median(runs))


def bench_robot(name: str, rel: str, base: str, tip: str, pin: Any, number: int, batch: int) -> None:
    rng = np.random.default_rng(0)
    path = example_robot_data_urdf(rel)
    robot = Robot.from_urdf(path, base=base, tip=tip)
    Q = robot.random_q(rng, batch)
    q = Q[0].copy()
    robot.fk_jacobian(q)
    robot.fk_jacobian(Q)
    ours_sep = best_us(lambda: (robot.fk(q), robot.jacobian(q)), number)
    ours_one = best_us(lambda: robot.fk_jacobian(q), number)
    ours_batch = best_us(lambda: robot.fk_jacobian(Q), 3) / batch
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    ours_batch_1 = best_us(lambda: robot.fk_jacobian(Q), 3) / batch
    numba.set_num_threads(threads)

    pin_us = pin_loop = float("nan")
    if pin is not None:
        model = pin.buildModelFromUrdf(str(path))
        data = model.createData()
        fid = model.getFrameId(tip)
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        qp = pin.neutral(model)
        idx = [model.idx_qs[model.getJointId(j)] for j in robot.joint_names]
        qp[idx] = q

        def pin_a() -> object:
            pin.forwardKinematics(model, data, qp)
            pin.updateFramePlacement(model, data, fid)
            return pin.computeFrameJacobian(model, data, qp, fid, lwa)

        def pin_b() -> object:
            pin.computeJointJacobians(model, data, qp)
            pin.updateFramePlacement(model, data, fid)
            return pin.getFrameJacobian(model, data, fid, lwa)

        pin_us = min(best_us(pin_a, number), best_us(pin_b, number))
        Qp = np.tile(pin.neutral(model), (batch, 1))
        Qp[:, idx] = Q

        def pin_batch() -> None:
            for row in Qp:
                pin.computeJointJacobians(model, data, row)
                pin.updateFramePlacement(model, data, fid)
                pin.getFrameJacobian(model, data, fid, lwa)

        pin_loop = best_us(pin_batch, 1, repeat=3) / batch
    print(
        f"{name:6} {robot.n:>2} | {ours_sep:>8.2f}µs {ours_one:>14.2f}µs {pin_us:>7.2f}µs "
        f"{ours_one / pin_us:>6.2f} | {ours_batch:>12.3f}µs {ours_batch_1:>10.3f}µs {pin_loop:>10.2f}µs "
        f"{pin_loop / ours_batch:>7.1f}x {pin_loop / ours_batch_1:>7.1f}x"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="few iterations (a smoke run)")
    args = parser.parse_args()
    number = 200 if args.quick else 20000
    batch = 100 if args.quick else 10000

    try:
        import pinocchio as pin
    except ImportError:
        pin = None
    print(
        f"robustik {robustik.__version__}, numpy {np.__version__}, numba {numba.__version__}, "
        f"pinocchio {pin.__version__ if pin else 'not installed'}"
    )
    print(
        f"Python {platform.python_version()}, {platform.system()}, {cpu_name()}, {os.cpu_count()} CPUs, "
        f"numba threads {numba.get_num_threads()}"
    )
    header = (
        f"{'robot':6} {'n':>2} | {'ours fk+J':>10} {'ours fk_jacobian':>16} {'pin fk+J':>9} "
        f"{'ratio':>6} | {'ours batch/cfg':>14} {'1 thread':>12} {'pin loop/cfg':>12} {'speed-up':>8} "
        f"{'1 thread':>8}"
    )
    print(header)
    print("-" * len(header))
    for name, (rel, base, tip) in MODELS.items():
        bench_robot(name, rel, base, tip, pin, number, batch)
    print(
        f"ratio = ours fk_jacobian / Pinocchio (goal <= 1.5); speed-up = Pinocchio loop / ours batched "
        f"(goal >= 10) on {numba.get_num_threads()} threads, and on 1"
    )


if __name__ == "__main__":
    main()
