"""The time of one controller step: ours beside pink, plain numpy, and a Pinocchio-based step, in one run.

On URDF arms of example-robot-data (``benchmarks/arms.py``) and the built-in Puma 560, over an exact
path of the tracking evaluation (seeded). Each step is timed with ``perf_counter_ns``; p50, p99 and
max are printed, and each peer's median as a multiple of ours.

- ours (default): :class:`robustik.Controller` as a user builds it, ``Controller(robot)``: the whole
  bounded step (the conditioning scheme, the bounds, the bounded solve, the redundancy objective of a
  7-joint arm, refinement, the guard), one compiled call.
- ours (paper, literal): :meth:`robustik.Controller.literal`, the paper's method as printed.
- pink (+ posture): the tracking evaluation's pink adapter (a QP per step, daqp).
- numpy: the same kind of step written plainly: FK as a product of 4x4 link transforms, the
  Jacobian from the frames with ``np.cross``, the pose error through a log map, constant damping,
  ``np.linalg.solve`` and clipping (no singularity distances, no ramps: cheaper than ours).
- pinocchio: Pinocchio's ``computeJointJacobians`` + ``updateFramePlacement`` + ``getFrameJacobian``
  on the same chain (built from our joints), the pose error in numpy, and LAPACK ``dposv`` on
  ``J J^T + damping I``, clipping; no scheme.

Run: ``python benchmarks/bench_step.py [--steps N]``. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import arms as arm_sets
import robustik
from robustik import Controller, Robot
from robustik.spatial import so3_exp, so3_log


def master_motion(robot: Robot, q0: np.ndarray, steps: int, rate: float, seed: int = 0) -> np.ndarray:
    """Targets: FK of q0 plus a sum of slow random sinusoids per joint (smooth, seeded)."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps) / rate
    freqs = rng.uniform(0.05, 0.4, (3, robot.n))
    amps = rng.uniform(0.1, 0.4, (3, robot.n))
    phases = rng.uniform(0, 2 * np.pi, (3, robot.n))
    Q = q0 + np.sum(
        amps[:, None] * np.sin(2 * np.pi * freqs[:, None] * t[None, :, None] + phases[:, None]), axis=0
    )
    Q = np.clip(Q, robot.lower + 0.05, robot.upper - 0.05)
    return robot.fk(Q)


def percentiles(ns: np.ndarray) -> tuple[float, float, float]:
    us = ns / 1e3
    return float(np.percentile(us, 50)), float(np.percentile(us, 99)), float(us.max())


def time_steps(step: Callable[[np.ndarray], object], targets: np.ndarray) -> np.ndarray:
    out = np.empty(len(targets), dtype=np.int64)
    clock = time.perf_counter_ns
    for i, T in enumerate(targets):
        t0 = clock()
        step(T)
        out[i] = clock() - t0
    return out


def numpy_step_factory(robot: Robot, q0: np.ndarray, dt: float) -> Callable[[np.ndarray], np.ndarray]:
    """The plain numpy step (see the module docstring)."""
    origins = [j.origin for j in robot.joints]
    axes = [j.axis for j in robot.joints]
    tip = robot.tip
    state = {"q": q0.copy()}
    damping = 1e-3
    max_step = 2.0 * dt

    def rot(axis: np.ndarray, angle: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = so3_exp(axis * angle)
        return T

    def step(T_target: np.ndarray) -> np.ndarray:
        q = state["q"]
        T = np.eye(4)
        zs, ps = [], []
        for o, a, qi in zip(origins, axes, q, strict=True):
            T = T @ o
            zs.append(T[:3, :3] @ a)
            ps.append(T[:3, 3].copy())
            T = T @ rot(a, qi)
        T = T @ tip
        J = np.empty((6, robot.n))
        for i, (z, p) in enumerate(zip(zs, ps, strict=True)):
            J[:3, i] = np.cross(z, T[:3, 3] - p)
            J[3:, i] = z
        e = np.concatenate([T_target[:3, 3] - T[:3, 3], so3_log(T_target[:3, :3] @ T[:3, :3].T)])
        dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
        dq *= min(1.0, max_step / np.max(np.abs(dq)))
        state["q"] = np.clip(q + dq, robot.lower, robot.upper)
        return state["q"].copy()

    return step


def pinocchio_step_factory(
    robot: Robot, q0: np.ndarray, dt: float
) -> Callable[[np.ndarray], np.ndarray] | None:
    """The Pinocchio-based step (see the module docstring); None if Pinocchio is not installed."""
    try:
        import pinocchio as pin
        from scipy.linalg import lapack
    except ImportError:
        return None
    model = pin.Model()
    parent = 0
    for j in robot.joints:
        placement = pin.SE3(j.origin[:3, :3].copy(), j.origin[:3, 3].copy())
        parent = model.addJoint(parent, pin.JointModelRevoluteUnaligned(j.axis.copy()), placement, j.name)
    tip = pin.SE3(robot.tip[:3, :3].copy(), robot.tip[:3, 3].copy())
    fid = model.addFrame(pin.Frame("tip", parent, tip, pin.FrameType.OP_FRAME))
    data = model.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    state = {"q": q0.copy()}
    damping_eye = 1e-3 * np.eye(6)
    max_step = 2.0 * dt
    lower, upper = robot.lower, robot.upper

    def step(T_target: np.ndarray) -> np.ndarray:
        q = state["q"]
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, fid)
        J = pin.getFrameJacobian(model, data, fid, lwa)
        M = data.oMf[fid]
        e = np.concatenate([T_target[:3, 3] - M.translation, pin.log3(T_target[:3, :3] @ M.rotation.T)])
        _, y, _ = lapack.dposv(J @ J.T + damping_eye, e)
        dq = J.T @ y
        dq *= min(1.0, max_step / np.max(np.abs(dq)))
        state["q"] = np.clip(q + dq, lower, upper)
        return state["q"].copy()

    # Same pose as ours: the chains agree.
    pin.framesForwardKinematics(model, data, q0)
    assert np.allclose(data.oMf[fid].homogeneous, robot.fk(q0), atol=1e-12)
    return step


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--peer-steps", type=int, default=3_000, help="steps of the slower peers")
    parser.add_argument("--arms", default="ur10,panda_urdf,xarm7,puma560", help="arms of benchmarks/arms.py")
    args = parser.parse_args(argv)

    import numba

    from robustik.commands.bench import cpu_name
    from robustik.sim.tracking import exact_paths

    print(
        f"robustik {robustik.__version__}, numpy {np.__version__}, numba {numba.__version__}; "
        f"Python {platform.python_version()} on {cpu_name()}"
    )
    print(
        f"{args.steps} steps per case for robustik ({args.peer_steps} for the peers), "
        "µs per step: p50 / p99 / max"
    )
    verdicts: list[tuple[str, tuple[float, float, float], tuple[float, float, float] | None]] = []
    for name in args.arms.split(","):
        arm = arm_sets.load(name)
        robot = arm.robot()
        rate = 300.0
        seconds = args.steps / rate
        targets = np.concatenate([c.targets for c in exact_paths(robot, 1, seconds=seconds, rate_hz=rate)])
        q0 = exact_paths(robot, 1, seconds=seconds, rate_hz=rate)[0].q0
        few = targets[: args.peer_steps]
        results: dict[str, tuple[float, float, float]] = {}
        ctrl = Controller(robot, rate_hz=rate)
        ctrl.reset(q0)
        for T in targets[:100]:
            ctrl.step(T)  # compile and warm up
        ctrl.reset(q0)
        ours = percentiles(time_steps(ctrl.step, targets))
        results["ours (default)"] = ours
        literal = Controller.literal(robot, rate_hz=rate)
        literal.reset(q0)
        literal.step(targets[0])
        literal.reset(q0)
        results["ours (paper, literal)"] = percentiles(time_steps(literal.step, few))
        if arm.urdf is not None:
            try:
                from peers.pink_peer import PinkTracker

                pink = PinkTracker(arm.path(), robot, arm.base, arm.tip, rate, True)
                pink.reset(q0)
                results["pink (+ posture)"] = percentiles(time_steps(pink.step, few))
            except ImportError:
                print("  (pink not installed: pip install 'robustik[bench]')")
        numpy_step = numpy_step_factory(robot, q0, 1 / rate)
        results["numpy, plain"] = percentiles(time_steps(numpy_step, few))
        pin_step = pinocchio_step_factory(robot, q0, 1 / rate)
        if pin_step is not None:
            pin_step(targets[0])
            results["Pinocchio FK/J + numpy"] = percentiles(time_steps(pin_step, few))
        print(f"{name} ({robot.n} joints, scheme {type(ctrl.scheme).__name__}):")
        for label, (p50, p99, mx) in results.items():
            print(f"  {label:26} {p50:8.2f} {p99:8.2f} {mx:9.1f}   x{p50 / ours[0]:5.1f} of ours (p50)")
        if arm.urdf is not None and robot.n in (6, 7):
            verdicts.append((name, ours, results.get("pink (+ posture)")))
    print("Goals (6-7 joint URDF arms): ours p50 <= 5 µs, p99 <= 10 µs, >= 40x pink's median.")
    for name, (p50, p99, _), pink in verdicts:
        ratio = "pink not run"
        if pink is not None:
            ratio = f"x{pink[0] / p50:.1f} pink {'met' if pink[0] >= 40.0 * p50 else 'not met'}"
        print(
            f"  {name:18} p50 {p50:5.2f} {'met' if p50 <= 5.0 else 'not met':8} "
            f"p99 {p99:6.2f} {'met' if p99 <= 10.0 else 'not met':8} {ratio}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
