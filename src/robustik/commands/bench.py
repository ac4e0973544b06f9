"""``robustik bench ik``: position IK against its peers on the same targets, the same tolerance and budget.

Targets are the forward kinematics of random configurations within the limits (seeded), of the Panda
(example-robot-data URDF, tip ``panda_hand_tcp``), the UR5 (example-robot-data URDF, tip ``tool0``),
the built-in Puma 560, and the UR10, xArm7, Kinova Jaco 2 and Unitree Z1 of example-robot-data
(:data:`robustik.robots.external.ARMS`); every solver starts from the same random configuration within
the limits for each target. Each answer is judged by robustik's own forward kinematics, not by the solver's
word: a solve *succeeds* when the pose of the joint vector it returns is within ``--tol`` in
position [m] and in rotation angle [rad], the vector is within the joint limits, and the solve took
no longer than ``--budget``. *Solved* relaxes the last two conditions.

Solvers:
- ``tracik``: TRAC-IK (``pytracik``, imported as ``trac_ik``), its ``Speed`` solver with the budget as
  its timeout and ``epsilon = tol / sqrt(3)`` on each error component; the joint limits it reads are
  checked against the URDF's and set again where they differ (see :func:`_tracik_peer`).
- ``robustik``: :func:`robustik.ik` per target (``timeout`` = budget), and :func:`robustik.ik_batch`
  on the whole set for the throughput (all cores).
- ``rtb``: the Robotics Toolbox for Python's C++ ``ETS.ik_LM`` with its defaults (Chan's damping
  ``k = 1``, ``ilimit = 30`` iterations per search, ``slimit = 100`` searches with random restarts,
  ``joint_limits = True``) except ``tol = 5e-11`` on its residual E = ½ eᵀe, the largest value
  that implies |e_p| and |e_r| <= 1e-5.
- ``pinocchio``: the CLIK loop of Pinocchio's documentation (damped pseudoinverse with
  ``damp = 1e-12``, ``DT = 0.1``, ``IT_MAX = 1000``, Jlog6, ``pin.integrate``) on the tip frame,
  stopping at ``||log6|| < tol`` or the budget; no joint limits, no restarts, as in the docs.
- ``ikpy``: ``Chain.inverse_kinematics_frame(orientation_mode="all")`` with its default optimiser
  (SciPy least squares with bounds); it cannot be stopped at a time budget. It is slow (tens of ms
  per solve), so it gets the first ``--slow-targets`` targets of the same set.
- ``kdl``: PyKDL, when it can be imported. Its PyPI package (pykdl 1.4.0) does not build, so it is
  reported as not installable.

The Puma 560 has no URDF of its own: the peers load a URDF written from the built-in model, and
every peer's forward kinematics is checked against robustik's before it is timed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robustik.errors import RobustikError
from robustik.model import Robot
from robustik.robots.external import ARMS
from robustik.spatial import FloatArray

__all__ = ["ROBOTS", "SOLVERS", "add_parser", "benchmark_ik", "main_ik", "robot_urdf"]

# name -> (example-robot-data URDF, base link, tip link); None: the built-in model. After the first
# three (whose targets stay as they were), the arms of robustik.robots.external.ARMS.
ROBOTS: dict[str, tuple[str, str | None, str] | None] = {
    "panda": ("panda_description/urdf/panda.urdf", "panda_link0", "panda_hand_tcp"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "base_link", "tool0"),
    "puma560": None,
    **{
        name: (ARMS[name].urdf, ARMS[name].base, ARMS[name].tip)
        for name in ("ur10", "xarm7", "kinova_j2s6s200", "z1")
    },
}
SOLVERS = ("robustik", "tracik", "rtb", "pinocchio", "ikpy", "kdl")
_RTB_TOL = 5e-11  # E = 0.5 (|e_p|^2 + |e_r|^2) <= 5e-11 implies |e_p|, |e_r| <= 1e-5
_LIMIT_SLACK = 1e-9  # [rad or m] a joint this close outside a limit counts as within it


# --- the robots as every solver sees them -------------------------------------------------------------


def _rpy(R: FloatArray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw of a rotation matrix (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:  # gimbal lock: put everything in yaw
        return 0.0, pitch, math.atan2(-R[0, 1], R[1, 1])
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def robot_urdf(robot: Robot) -> str:
    """A URDF document of a serial :class:`~robustik.model.Robot` (links ``link0`` .. ``tip``)."""
    lines = [f'<robot name="{robot.name}">', '  <link name="link0"/>']
    for i, j in enumerate(robot.joints):
        kind = j.type
        xyz = " ".join(repr(float(x)) for x in j.origin[:3, 3])
        rpy = " ".join(repr(x) for x in _rpy(j.origin[:3, :3]))
        axis = " ".join(repr(float(x)) for x in j.axis)
        speed = j.max_speed if math.isfinite(j.max_speed) else 10.0
        lines.append(f'  <link name="link{i + 1}"/>')
        lines.append(f'  <joint name="{j.name}" type="{kind}">')
        lines.append(f'    <parent link="link{i}"/><child link="link{i + 1}"/>')
        lines.append(f'    <origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>')
        if kind != "continuous":
            lines.append(
                f'    <limit lower="{j.lower!r}" upper="{j.upper!r}" effort="100" velocity="{speed!r}"/>'
            )
        lines.append("  </joint>")
    xyz = " ".join(repr(float(x)) for x in robot.tip[:3, 3])
    rpy = " ".join(repr(x) for x in _rpy(robot.tip[:3, :3]))
    lines.append('  <link name="tip"/>')
    lines.append('  <joint name="tip_joint" type="fixed">')
    lines.append(f'    <parent link="link{robot.n}"/><child link="tip"/><origin xyz="{xyz}" rpy="{rpy}"/>')
    lines.append("  </joint>")
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


@dataclass
class BenchRobot:
    """One robot of the benchmark: robustik's model and the URDF the peers load."""

    name: str
    robot: Robot
    urdf: Path
    base: str
    tip: str
    package_root: Path | None = None  # where package://example-robot-data/ points


def load_robots(names: Sequence[str], workdir: Path) -> list[BenchRobot]:
    """The benchmark's robots (example-robot-data must be installed for the Panda and the UR5)."""
    from robustik import robots
    from robustik.robots.external import example_robot_data_urdf

    out = []
    for name in names:
        spec = ROBOTS[name]
        if spec is None:
            robot = robots.get(name)
            path = workdir / f"{name}.urdf"
            path.write_text(robot_urdf(robot))
            out.append(BenchRobot(name, robot, path, "link0", "tip"))
        else:
            rel, base, tip = spec
            path = example_robot_data_urdf(rel)
            robot = Robot.from_urdf(path, base=base, tip=tip)
            out.append(BenchRobot(name, robot, path, robot.links[0], tip, package_root=path.parents[3]))
    return out


def _chain_elements(urdf: Path, base: str, tip: str) -> list[str]:
    """Alternating link and joint names from ``base`` to ``tip`` (what ikpy's base_elements take)."""
    root = ET.parse(urdf).getroot()
    parent: dict[str, tuple[str, str]] = {}
    for joint in root.findall("joint"):
        child = joint.find("child")
        par = joint.find("parent")
        if child is not None and par is not None:
            parent[child.get("link", "")] = (joint.get("name", ""), par.get("link", ""))
    elements = [tip]
    link = tip
    while link != base:
        name, link = parent[link]
        elements += [name, link]
    return elements[::-1]


# --- solvers: each returns (q (N, n), seconds per solve (N,)) ------------------------------------------


@dataclass
class Peer:
    """A solver adapter: ``solve(T, q0) -> q`` for one target, after ``check`` of its FK."""

    name: str
    version: str
    settings: str
    solve: Callable[[FloatArray, FloatArray], FloatArray]
    fk: Callable[[FloatArray], FloatArray]
    slow: bool = False


class Unavailable(Exception):
    """A peer that cannot run here (not installed, or it does not load the robot)."""


def _rtb_peer(br: BenchRobot, budget: float, tol: float) -> Peer:
    try:
        import roboticstoolbox as rtb
    except ImportError as exc:
        raise Unavailable(f"not installed ({exc.name}); pip install roboticstoolbox-python") from None
    if br.package_root is not None:
        from xacrodoc import packages

        packages.update_package_cache({"example-robot-data": str(br.package_root)})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = rtb.Robot.URDF(str(br.urdf))
    ets = model.ets(start=br.base, end=br.tip)
    e_tol = _RTB_TOL * (tol / 1e-5) ** 2

    def solve(T: FloatArray, q0: FloatArray) -> FloatArray:
        return np.asarray(ets.ik_LM(T, q0=q0, tol=e_tol).q, dtype=float)

    return Peer(
        "rtb",
        rtb.__version__,
        "ETS.ik_LM (C++): method='chan', k=1.0, ilimit=30, slimit=100, joint_limits=True, "
        f"tol={e_tol:.3g} (on E)",
        solve,
        lambda q: np.asarray(ets.fkine(q).A),
    )


def _pinocchio_peer(br: BenchRobot, budget: float, tol: float) -> Peer:
    try:
        import pinocchio as pin
    except ImportError:
        raise Unavailable("not installed; pip install pin") from None
    full = pin.buildModelFromUrdf(str(br.urdf))
    names = br.robot.joint_names
    lock = [full.getJointId(n) for n in list(full.names)[1:] if n not in names]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    if model.nq != br.robot.n:
        raise Unavailable(f"the reduced model has nq = {model.nq} (continuous joints?), not {br.robot.n}")
    data = model.createData()
    fid = model.getFrameId(br.tip)
    idx = [model.idx_qs[model.getJointId(j)] for j in names]
    eps, it_max, dt, damp = tol, 1000, 1e-1, 1e-12

    def solve(T: FloatArray, q0: FloatArray) -> FloatArray:
        t0 = time.perf_counter()
        oMdes = pin.SE3(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))
        q = np.zeros(model.nq)
        q[idx] = q0
        for _ in range(it_max):
            pin.framesForwardKinematics(model, data, q)
            iMd = data.oMf[fid].actInv(oMdes)
            err = pin.log(iMd).vector
            if np.linalg.norm(err) < eps or time.perf_counter() - t0 > budget:
                break
            J = pin.computeFrameJacobian(model, data, q, fid)  # in the frame (LOCAL)
            J = -np.dot(pin.Jlog6(iMd.inverse()), J)
            v = -J.T.dot(np.linalg.solve(J.dot(J.T) + damp * np.eye(6), err))
            q = pin.integrate(model, q, v * dt)
        return np.asarray(q[idx])

    def fk(qr: FloatArray) -> FloatArray:
        q = np.zeros(model.nq)
        q[idx] = qr
        pin.framesForwardKinematics(model, data, q)
        return np.asarray(data.oMf[fid].homogeneous)

    return Peer(
        "pinocchio",
        pin.__version__,
        f"CLIK of the docs: damp={damp:g}, DT={dt:g}, IT_MAX={it_max}, "
        f"stop at ||log6|| < {eps:g} or the budget",
        solve,
        fk,
    )


def _ikpy_peer(br: BenchRobot, budget: float, tol: float) -> Peer:
    try:
        import ikpy
        from ikpy.chain import Chain
    except ImportError:
        raise Unavailable("not installed; pip install ikpy") from None
    elements = _chain_elements(br.urdf, br.base, br.tip)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        probe = Chain.from_urdf_file(
            str(br.urdf), base_elements=elements, symbolic=False, jax_precompile=False
        )
        names = [link.name for link in probe.links]
        mask = [n in br.robot.joint_names for n in names]
        chain = Chain.from_urdf_file(
            str(br.urdf), base_elements=elements, active_links_mask=mask, symbolic=False, jax_precompile=False
        )
    active = [names.index(j) for j in br.robot.joint_names]

    def solve(T: FloatArray, q0: FloatArray) -> FloatArray:
        init = np.zeros(len(names))
        init[active] = q0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = chain.inverse_kinematics_frame(T, initial_position=init, orientation_mode="all")
        return np.asarray(sol)[active]

    def fk(q: FloatArray) -> FloatArray:
        full = np.zeros(len(names))
        full[active] = q
        return np.asarray(chain.forward_kinematics(full))

    return Peer(
        "ikpy",
        ikpy.__version__,
        "inverse_kinematics_frame(orientation_mode='all'), default optimiser (scipy least_squares, bounds)",
        solve,
        fk,
        slow=True,
    )


# --- TRAC-IK (pytracik, imported as trac_ik): a self-contained adapter ----------------------------------


def _tracik_peer(br: BenchRobot, budget: float, tol: float) -> Peer:
    """TRAC-IK's ``Speed`` solver with the budget as its timeout.

    Its epsilon bounds each component of the pose error (KDL's ``Equal``), so ``tol / sqrt(3)`` implies
    ``|e_p|, |e_r| <= tol``. The joint limits it reads are checked against the URDF's: the pytracik
    wheel reads the soft limits of a ``<safety_controller>`` as 0 and clamps every range with them
    (the Panda's become [0, 0], joint 4's [0, -0.07]: nothing is solved, and the answers lie outside
    the limits), so the URDF's hard limits are set again through its ``joint_limits``.
    """
    try:
        import trac_ik
    except ImportError:
        raise Unavailable("not installed; pip install pytracik") from None
    robot = br.robot
    epsilon = tol / math.sqrt(3.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        solver = trac_ik.TracIK(
            br.base, br.tip, str(br.urdf), timeout=budget, epsilon=epsilon, solver_type="Speed"
        )
    if solver.dof != robot.n:
        raise Unavailable(f"its chain has {solver.dof} joints, not {robot.n}")
    lower, upper = solver.joint_limits
    limits = "the URDF's limits as read"
    # A float32 copy of the limits differs by ~1e-7; a limit read as 0 by far more.
    if np.max(np.abs(lower - robot.lower)) > 1e-6 or np.max(np.abs(upper - robot.upper)) > 1e-6:
        solver.joint_limits = (list(robot.lower), list(robot.upper))
        read = f"{np.round(lower, 4).tolist()} .. {np.round(upper, 4).tolist()}"
        limits = f"limits read as {read}, set to the URDF's"
        lower, upper = solver.joint_limits
        if np.max(np.abs(lower - robot.lower)) > 1e-6 or np.max(np.abs(upper - robot.upper)) > 1e-6:
            raise Unavailable("its joint limits cannot be set to the URDF's")
    nan = np.full(robot.n, np.nan)

    def solve(T: FloatArray, q0: FloatArray) -> FloatArray:
        q = solver.ik(np.ascontiguousarray(T[:3, 3]), np.ascontiguousarray(T[:3, :3]), q0)
        return nan if q is None else np.asarray(q, dtype=float)

    def fk(q: FloatArray) -> FloatArray:
        p, R = solver.fk(np.asarray(q, dtype=float))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, p
        return T

    return Peer(
        "tracik",
        str(getattr(trac_ik, "__version__", "?")),
        f"TracIK(solver_type='Speed', timeout=budget, epsilon={epsilon:.3g} per component); {limits}",
        solve,
        fk,
    )


def _kdl_peer(br: BenchRobot, budget: float, tol: float) -> Peer:
    try:
        import PyKDL  # noqa: F401
    except ImportError:
        raise Unavailable(
            "PyKDL is not installable from PyPI (the pykdl 1.4.0 sdist fails to build); skipped"
        ) from None
    raise Unavailable("PyKDL imports, but this benchmark has no tested adapter for it; skipped")


_PEERS: dict[str, Callable[[BenchRobot, float, float], Peer]] = {
    "tracik": _tracik_peer,
    "rtb": _rtb_peer,
    "pinocchio": _pinocchio_peer,
    "ikpy": _ikpy_peer,
    "kdl": _kdl_peer,
}


# --- measuring -------------------------------------------------------------------------------------------


@dataclass
class Row:
    """The figures of one solver on one robot."""

    robot: str
    solver: str
    targets: int
    success: float = math.nan
    solved: float = math.nan
    within_limits: float = math.nan
    mean_ms: float = math.nan
    median_ms: float = math.nan
    p99_ms: float = math.nan
    throughput: float = math.nan
    note: str = ""
    times_ms: list[float] = field(default_factory=list, repr=False)


def _judge(
    robot: Robot, targets: FloatArray, q: FloatArray, seconds: FloatArray, tol: float, budget: float
) -> tuple[float, float, float]:
    """(success, solved, within limits) fractions, by robustik's FK."""
    from robustik.spatial import pose_error

    finite = np.all(np.isfinite(q), axis=1)
    qs = np.where(finite[:, None], q, 0.0)
    e = pose_error(targets, robot.fk(qs))
    pos = np.linalg.norm(e[:, :3], axis=1)
    rot = np.linalg.norm(e[:, 3:], axis=1)
    solved = finite & (pos <= tol) & (rot <= tol)
    inside = finite & np.all((q >= robot.lower - _LIMIT_SLACK) & (q <= robot.upper + _LIMIT_SLACK), axis=1)
    ok = solved & inside & (seconds <= budget)
    return float(ok.mean()), float(solved.mean()), float(inside.mean())


def _timing(row: Row, seconds: FloatArray) -> None:
    ms = seconds * 1e3
    row.mean_ms = float(ms.mean())
    row.median_ms = float(np.median(ms))
    row.p99_ms = float(np.percentile(ms, 99))
    row.throughput = float(len(seconds) / seconds.sum())
    row.times_ms = ms.tolist()


def _bench_ours(br: BenchRobot, targets: FloatArray, seeds: FloatArray, tol: float, budget: float) -> Row:
    from robustik.ik import ik, ik_batch

    robot = br.robot
    N = len(targets)
    ik(robot, targets[0], seeds[0], seed=0, tol_pos=tol, tol_rot=tol, timeout=budget)  # compile / load
    ik_batch(robot, targets[:4], seeds[:4], seed=0, tol_pos=tol, tol_rot=tol, timeout=budget)
    q = np.empty((N, robot.n))
    seconds = np.empty(N)
    clock = time.perf_counter
    for i in range(N):
        t0 = clock()
        res = ik(robot, targets[i], seeds[i], seed=i, tol_pos=tol, tol_rot=tol, timeout=budget)
        seconds[i] = clock() - t0
        q[i] = res.q
    row = Row(br.name, "robustik", N)
    row.success, row.solved, row.within_limits = _judge(robot, targets, q, seconds, tol, budget)
    _timing(row, seconds)
    # The batch: all targets in one call on every core; the best of 3 calls (a shared machine is noisy).
    runs = []
    for _ in range(3):
        t0 = clock()
        batch = ik_batch(robot, targets, seeds, seed=0, tol_pos=tol, tol_rot=tol, timeout=budget)
        runs.append(clock() - t0)
    ok, _, _ = _judge(robot, targets, batch.q, np.zeros(N), tol, budget)
    row.throughput = N / min(runs)
    row.note = (
        f"single: ik() per target; throughput: ik_batch on {_threads()} threads, best of 3 calls "
        f"(median {N / float(np.median(runs)):,.0f}/s; batch success {ok:.2%})"
    )
    return row


def _bench_peer(
    peer: Peer, br: BenchRobot, targets: FloatArray, seeds: FloatArray, tol: float, budget: float
) -> Row:
    robot = br.robot
    rng = np.random.default_rng(99)
    for q in robot.random_q(rng, 5):
        err = float(np.max(np.abs(peer.fk(q) - robot.fk(q))))
        if err > 1e-9:
            raise Unavailable(f"its forward kinematics differs from robustik's by {err:.3g}")
    peer.solve(targets[0], seeds[0])  # warm-up
    N = len(targets)
    q = np.empty((N, robot.n))
    seconds = np.empty(N)
    clock = time.perf_counter
    for i in range(N):
        t0 = clock()
        qi = peer.solve(targets[i], seeds[i])
        seconds[i] = clock() - t0
        q[i] = qi
    row = Row(br.name, peer.name, N, note=peer.settings)
    row.success, row.solved, row.within_limits = _judge(robot, targets, q, seconds, tol, budget)
    _timing(row, seconds)
    return row


def _threads() -> int:
    import numba

    return int(numba.get_num_threads())


def _versions() -> dict[str, str]:
    import numba

    import robustik

    out = {
        "robustik": robustik.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
    }
    modules = (
        ("trac_ik", "tracik"),
        ("roboticstoolbox", "rtb"),
        ("pinocchio", "pinocchio"),
        ("ikpy", "ikpy"),
    )
    for module, name in modules:
        try:
            out[name] = __import__(module).__version__
        except ImportError:
            out[name] = "not installed"
    return out


def cpu_name() -> str:
    """The processor's model name (from /proc/cpuinfo where there is one), for benchmark headers."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def benchmark_ik(
    robots: Sequence[str] = tuple(ROBOTS),
    solvers: Sequence[str] = SOLVERS,
    *,
    targets: int = 10_000,
    slow_targets: int = 500,
    tol: float = 1e-5,
    budget: float = 5e-3,
    seed: int = 0,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the benchmark; returns the JSON-ready report (see the module docstring)."""
    rows: list[Row] = []
    skipped: list[dict[str, str]] = []
    peer_info: dict[str, dict[str, str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for br in load_robots(robots, Path(tmp)):
            robot = br.robot
            rng = np.random.default_rng([seed, list(ROBOTS).index(br.name)])
            T = robot.fk(robot.random_q(rng, targets))
            Q0 = robot.random_q(rng, targets)
            for name in solvers:
                t0 = time.perf_counter()
                try:
                    if name == "robustik":
                        row = _bench_ours(br, T, Q0, tol, budget)
                    else:
                        peer = _PEERS[name](br, budget, tol)
                        peer_info[name] = {"version": peer.version, "settings": peer.settings}
                        k = min(targets, slow_targets) if peer.slow else targets
                        row = _bench_peer(peer, br, T[:k], Q0[:k], tol, budget)
                except Unavailable as exc:
                    skipped.append({"robot": br.name, "solver": name, "reason": str(exc)})
                    log(f"  {br.name:8} {name:10} skipped: {exc}")
                    continue
                rows.append(row)
                log(
                    f"  {br.name:8} {name:10} {row.targets:6d} targets, success {row.success:8.3%}, "
                    f"median {row.median_ms:.4f} ms ({time.perf_counter() - t0:.1f} s)"
                )
    return {
        "benchmark": "position IK",
        "machine": {
            "cpu": cpu_name(),
            "cores": os.cpu_count(),
            "numba_threads": _threads(),
            "os": platform.platform(),
        },
        "versions": _versions(),
        "settings": {
            "targets": targets,
            "slow_targets": slow_targets,
            "tol_pos_m": tol,
            "tol_rot_rad": tol,
            "budget_s": budget,
            "seed": seed,
            "targets_from": "FK of random configurations within the limits; seeds random within the limits",
            "success": "robustik FK within tol (position and angle), within limits, time <= budget",
        },
        "peers": peer_info,
        "skipped": skipped,
        "results": [{k: v for k, v in row.__dict__.items() if k != "times_ms"} for row in rows],
        "times_ms": {f"{row.robot}/{row.solver}": row.times_ms for row in rows},
        "goals": _goals(rows),
    }


def _goals(rows: list[Row]) -> list[dict[str, Any]]:
    goals: list[dict[str, Any]] = []
    ours = {r.robot: r for r in rows if r.solver == "robustik"}
    rtb = {r.robot: r for r in rows if r.solver == "rtb"}
    tracik = {r.robot: r for r in rows if r.solver == "tracik"}
    for robot, r in ours.items():
        goals.append({"goal": f"{robot}: success >= 99.9%", "value": r.success, "met": r.success >= 0.999})
        if robot in tracik:
            t = tracik[robot]
            goals.append(
                {
                    "goal": f"{robot}: median per solve <= 1/10 of TRAC-IK's",
                    "value": f"median {r.median_ms:.4f} vs {t.median_ms:.4f} ms",
                    "met": r.median_ms <= 0.1 * t.median_ms,
                }
            )
        if robot in rtb:
            p = rtb[robot]
            goals.append(
                {
                    "goal": f"{robot}: mean and median per solve <= RTB ik_LM's",
                    "value": f"mean {r.mean_ms:.4f} vs {p.mean_ms:.4f} ms, median {r.median_ms:.4f} vs "
                    f"{p.median_ms:.4f} ms",
                    "met": r.mean_ms <= p.mean_ms and r.median_ms <= p.median_ms,
                }
            )
        goals.append(
            {
                "goal": f"{robot}: batch throughput >= 50,000 solves/s",
                "value": r.throughput,
                "met": r.throughput >= 50_000,
            }
        )
    return goals


# --- output ----------------------------------------------------------------------------------------------


def _print_report(report: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 132)
    s = report["settings"]
    table = Table(
        title=f"Position IK: tol {s['tol_pos_m']:g} m / {s['tol_rot_rad']:g} rad, "
        f"budget {s['budget_s'] * 1e3:g} ms"
    )
    for col in (
        "robot",
        "solver",
        "targets",
        "success",
        "solved",
        "in limits",
        "mean ms",
        "median ms",
        "p99 ms",
    ):
        table.add_column(col, justify="left" if col in ("robot", "solver") else "right")
    table.add_column("solves/s", justify="right")
    for r in report["results"]:
        table.add_row(
            r["robot"],
            r["solver"],
            str(r["targets"]),
            f"{r['success']:.2%}",
            f"{r['solved']:.2%}",
            f"{r['within_limits']:.2%}",
            f"{r['mean_ms']:.4f}",
            f"{r['median_ms']:.4f}",
            f"{r['p99_ms']:.4f}",
            f"{r['throughput']:,.0f}",
        )
    console.print(table)
    console.print(
        "success: robustik's FK within tol, within limits and within the budget; solved: within tol only. "
        "solves/s: robustik's is ik_batch on all cores (best of 3 calls), the peers' a loop of single solves."
    )
    for r in report["results"]:
        if r["solver"] == "robustik":
            console.print(f"  robustik on {r['robot']}: {r['note']}")
    for name, info in report["peers"].items():
        console.print(f"  {name} {info['version']}: {info['settings']}")
    for item in report["skipped"]:
        console.print(f"  skipped {item['solver']} on {item['robot']}: {item['reason']}")
    for g in report["goals"]:
        value = g["value"] if isinstance(g["value"], str) else f"{g['value']:,.4g}"
        console.print(f"  goal {'met' if g['met'] else 'NOT met'}: {g['goal']} ({value})")


def _plot(report: dict[str, Any], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    results = report["results"]
    robots = list(dict.fromkeys(r["robot"] for r in results))
    solvers = list(dict.fromkeys(r["solver"] for r in results))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.8))
    width = 0.8 / max(1, len(solvers))
    for k, solver in enumerate(solvers):
        xs, ys = [], []
        for i, robot in enumerate(robots):
            for r in results:
                if r["robot"] == robot and r["solver"] == solver:
                    xs.append(i + (k - (len(solvers) - 1) / 2) * width)
                    ys.append(100 * r["success"])
        ax1.bar(xs, ys, width, label=solver)
    ax1.set_xticks(range(len(robots)), robots)
    ax1.set_ylabel("success [%] (FK-checked, in limits, within budget)")
    ax1.set_ylim(0, 105)
    ax1.legend(fontsize=8)
    ax1.set_title("Success rate")
    data, labels = [], []
    for robot in robots:
        for solver in solvers:
            times = report["times_ms"].get(f"{robot}/{solver}")
            if times:
                data.append(times)
                labels.append(f"{robot}\n{solver}")
    ax2.boxplot(data, whis=(1, 99), showfliers=False)
    ax2.set_xticks(range(1, len(labels) + 1), labels, fontsize=7, rotation=60)
    ax2.set_yscale("log")
    ax2.set_ylabel("time per solve [ms] (box: quartiles, whiskers: p1-p99)")
    ax2.axhline(1e3 * report["settings"]["budget_s"], color="grey", linestyle="--", linewidth=0.8)
    ax2.set_title("Time per single solve")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


# --- command line ----------------------------------------------------------------------------------------


def _ik_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--targets", type=int, default=None, help="targets per robot (default 10000, --quick 50)")
    p.add_argument(
        "--slow-targets", type=int, default=None, help="targets for slow peers (ikpy; default 500, --quick 5)"
    )
    p.add_argument("--quick", action="store_true", help="a smoke run of a few seconds")
    p.add_argument("--robots", nargs="+", choices=list(ROBOTS), default=list(ROBOTS))
    p.add_argument("--solvers", nargs="+", choices=SOLVERS, default=list(SOLVERS))
    p.add_argument("--tol", type=float, default=1e-5, help="position [m] and rotation [rad] tolerance")
    p.add_argument("--budget", type=float, default=5e-3, help="time budget per solve [s]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out-dir", type=Path, default=Path("."), help="where bench_ik.json and bench_ik.png go")


def run_ik(args: argparse.Namespace) -> int:
    """Run ``bench ik`` and write its JSON and PNG; prints the figures."""
    targets = args.targets if args.targets is not None else (50 if args.quick else 10_000)
    slow = args.slow_targets if args.slow_targets is not None else (5 if args.quick else 500)
    if targets < 1 or slow < 1:
        raise RobustikError("--targets and --slow-targets must be >= 1")
    if not (args.tol > 0 and args.budget > 0):
        raise RobustikError("--tol and --budget must be > 0")
    versions = _versions()
    print(
        f"robustik bench ik: {cpu_name()}, {os.cpu_count()} cores, numba threads {_threads()}; "
        + ", ".join(f"{k} {v}" for k, v in versions.items())
    )
    print(f"{targets} targets per robot ({slow} for slow peers), seed {args.seed}")
    report = benchmark_ik(
        args.robots,
        args.solvers,
        targets=targets,
        slow_targets=slow,
        tol=args.tol,
        budget=args.budget,
        seed=args.seed,
    )
    _print_report(report)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    json_path = args.out_dir / "bench_ik.json"
    json_path.write_text(json.dumps(report, indent=1))
    png_path = args.out_dir / "bench_ik.png"
    plotted = _plot(report, png_path)
    print(
        f"wrote {json_path}" + (f" and {png_path}" if plotted else " (no plot: matplotlib is not installed)")
    )
    return 0


def add_parser(sub: Any) -> None:
    """Add ``bench`` (with ``bench ik``) to the subcommands."""
    bench = sub.add_parser("bench", help="benchmarks against peers")
    kinds = bench.add_subparsers(dest="bench", required=True)
    p = kinds.add_parser(
        "ik", help="position IK against TRAC-IK, RTB, Pinocchio, ikpy and KDL", description=__doc__
    )
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    _ik_arguments(p)
    p.set_defaults(func=run_ik)


def main_ik(argv: Sequence[str] | None = None) -> int:
    """``bench ik`` as a standalone program (``benchmarks/bench_ik.py``)."""
    parser = argparse.ArgumentParser(
        prog="bench_ik", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    _ik_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run_ik(args)
    except RobustikError as exc:
        print(f"bench_ik: error: {exc}", file=sys.stderr)
        return 2
