"""Position IK: answers checked by FK independently of the solver, limits, honesty, batch = single."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from robustik import IKBatchResult, IKResult, InvalidInput, InvalidParameter, Robot, ik, ik_batch, robots
from robustik.ik import REASONS, IKSettings
from robustik.model import Joint
from robustik.robots.external import example_robot_data_urdf
from robustik.spatial import rotx, transl

TOL = 1e-5


@pytest.fixture(scope="module")
def panda_urdf() -> Robot:
    return Robot.from_urdf(
        example_robot_data_urdf("panda_description/urdf/panda.urdf"), base="panda_link0", tip="panda_hand_tcp"
    )


@pytest.fixture(scope="module")
def ur5_urdf() -> Robot:
    return Robot.from_urdf(
        example_robot_data_urdf("ur_description/urdf/ur5_robot.urdf"), base="base_link", tip="tool0"
    )


@pytest.fixture(scope="module", params=["panda_urdf", "ur5_urdf", "puma560"])
def arm(request: pytest.FixtureRequest) -> Robot:
    if request.param == "puma560":
        return robots.puma560()
    return request.getfixturevalue(request.param)


def independent_errors(robot: Robot, q: np.ndarray, T_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position distance [m] and rotation angle [rad], by plain numpy, not the solver's error."""
    T = robot.fk(q)
    pos = np.linalg.norm(T[..., :3, 3] - T_target[..., :3, 3], axis=-1)
    R = np.einsum("...ij,...kj->...ik", T_target[..., :3, :3], T[..., :3, :3])  # R_target R^T
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    rot = np.arctan2(np.linalg.norm(w, axis=-1) / 2.0, c)
    return pos, rot


def problems(robot: Robot, N: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return robot.fk(robot.random_q(rng, N)), robot.random_q(rng, N)


def within_limits(robot: Robot, q: np.ndarray) -> bool:
    return bool(np.all(q >= robot.lower) and np.all(q <= robot.upper))


# --- solutions -----------------------------------------------------------------------------------


def test_batch_solutions_checked_by_fk(arm: Robot) -> None:
    targets, seeds = problems(arm, 300)
    res = ik_batch(arm, targets, seeds, seed=1)
    pos, rot = independent_errors(arm, res.q, targets)
    assert res.success.mean() >= 0.99
    # The flag is honest, both ways, and the reported errors are those of the returned q.
    np.testing.assert_array_equal(res.success, (pos <= TOL) & (rot <= TOL))
    np.testing.assert_allclose(res.pos_error, pos, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(res.rot_error, rot, rtol=1e-6, atol=1e-9)
    assert within_limits(arm, res.q)
    assert np.all(res.iterations >= 1) and np.all(res.restarts >= 0)
    assert set(res.reasons) <= set(REASONS)


def test_single_solve(arm: Robot) -> None:
    targets, seeds = problems(arm, 20, seed=3)
    for T, q0 in zip(targets, seeds, strict=True):
        res = ik(arm, T, q0, seed=0)
        assert isinstance(res, IKResult)
        assert res.success and res.reason == "converged"
        pos, rot = independent_errors(arm, res.q, T)
        assert pos <= TOL and rot <= TOL
        assert within_limits(arm, res.q)
        assert res.q.shape == (arm.n,)


def test_random_start_and_tight_tolerance(panda_urdf: Robot) -> None:
    targets, _ = problems(panda_urdf, 10, seed=4)
    for T in targets:
        res = ik(panda_urdf, T, seed=2, tol_pos=1e-9, tol_rot=1e-9)
        pos, rot = independent_errors(panda_urdf, res.q, T)
        assert res.success and pos <= 1e-9 and rot <= 1e-9


def test_fewer_joints_than_task_rows(planar_2r: Robot) -> None:
    # n = 2 < 6 rows: the damping keeps the 6 x 6 system positive definite.
    targets, seeds = problems(planar_2r, 50, seed=5)
    res = ik_batch(planar_2r, targets, seeds, seed=0)
    pos, rot = independent_errors(planar_2r, res.q, targets)
    assert res.success.all() and np.all(pos <= TOL) and np.all(rot <= TOL)


def test_continuous_joints_are_sampled_and_solved() -> None:
    joints = [
        Joint("a", "continuous", origin=np.eye(4)),
        Joint("b", "continuous", origin=transl(0.5, 0, 0)),
        Joint("c", "revolute", origin=transl(0.4, 0, 0) @ rotx(math.pi / 2), lower=-2.0, upper=2.0),
    ]
    robot = Robot(joints, tip=transl(0.3, 0, 0))
    rng = np.random.default_rng(0)
    q_true = rng.uniform(-3, 3, (40, 3))
    q_true[:, 2] = rng.uniform(-2, 2, 40)
    targets = robot.fk(q_true)
    res = ik_batch(robot, targets, seed=0)
    pos, rot = independent_errors(robot, res.q, targets)
    assert res.success.all() and np.all(pos <= TOL) and np.all(rot <= TOL)
    assert np.all(np.abs(res.q[:, 2]) <= 2.0)


def test_joint_limits_hold_when_the_target_pulls_outside() -> None:
    # A 2R arm whose elbow may not bend past 0.3 rad: targets that need more are unreachable, and the
    # solver must stay within the limits while getting as close as it can.
    robot = robots.planar((1.0, 1.0), limit=math.pi)
    tight = Robot(
        [
            robot.joints[0],
            Joint(robot.joints[1].name, origin=robot.joints[1].origin, lower=-0.3, upper=0.3),
        ],
        tip=robot.tip,
    )
    target = robot.fk(np.array([0.2, 1.5]))  # needs the elbow at 1.5 rad
    res = ik(tight, target, np.array([0.0, 0.0]), seed=0, max_iter=300)
    assert not res.success and res.reason == "max_iter"
    assert within_limits(tight, res.q)
    assert res.q[1] == pytest.approx(0.3)  # the elbow is held at its limit, not beyond


# --- unreachable and bad input ---------------------------------------------------------------------


def test_unreachable_target_gives_best_q_in_limits(panda_urdf: Robot) -> None:
    q0 = panda_urdf.mid_q()
    target = transl(3.0, 0.0, 0.5)  # 3 m away: beyond the reach
    res = ik(panda_urdf, target, q0, seed=0, max_iter=400)
    assert not res.success and res.reason == "max_iter" and res.iterations == 400
    assert within_limits(panda_urdf, res.q)
    pos, rot = independent_errors(panda_urdf, res.q, target)
    assert res.pos_error == pytest.approx(pos) and res.rot_error == pytest.approx(rot, abs=1e-9)
    # The best q found: no worse than the start, and the arm is stretched towards the target.
    start_pos, _ = independent_errors(panda_urdf, np.clip(q0, panda_urdf.lower, panda_urdf.upper), target)
    assert pos < start_pos
    assert pos < 3.0 - 0.5 * panda_urdf.reach


def test_unreachable_batch_mixes_with_reachable(ur5_urdf: Robot) -> None:
    targets, seeds = problems(ur5_urdf, 6)
    targets[2] = transl(5.0, 5.0, 5.0)
    res = ik_batch(ur5_urdf, targets, seeds, seed=0, max_iter=300)
    assert res.success.tolist() == [True, True, False, True, True, True]
    assert res.reasons[2] == "max_iter" and within_limits(ur5_urdf, res.q)


def test_timeout_stops_the_solve(panda_urdf: Robot) -> None:
    ik(panda_urdf, transl(3.0, 0, 0), seed=0, max_iter=1)  # compiled (or loaded) before the clock starts
    t0 = time.perf_counter()
    res = ik(panda_urdf, transl(3.0, 0, 0), seed=0, max_iter=10**9, timeout=0.003)
    elapsed = time.perf_counter() - t0
    assert res.reason == "timeout" and not res.success
    assert elapsed < 0.5  # generous: CI machines are noisy; without the clock this would run for hours
    assert within_limits(panda_urdf, res.q)


@pytest.mark.parametrize(
    "target, message",
    [
        (np.full((4, 4), np.nan), "NaN"),
        (np.diag([2.0, 1.0, 1.0, 1.0]), "not a rotation"),
        (np.diag([-1.0, 1.0, 1.0, 1.0]), "not a rotation"),  # a reflection
        (np.eye(3), "shape"),
        (np.eye(4)[:, :3], "shape"),
        ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]], "bottom row"),
        ("not a pose", "numeric"),
    ],
)
def test_bad_target_raises(arm: Robot, target: object, message: str) -> None:
    with pytest.raises(InvalidInput, match=message):
        ik(arm, target)
    with pytest.raises(InvalidInput):
        ik_batch(arm, [np.eye(4), target] if np.shape(target) == (4, 4) else target)


def test_bad_target_in_batch_names_its_index(ur5_urdf: Robot) -> None:
    targets, _ = problems(ur5_urdf, 5)
    targets[3, 0, 0] = np.inf
    with pytest.raises(InvalidInput, match="target 3"):
        ik_batch(ur5_urdf, targets)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"tol_pos": 0.0},
        {"tol_rot": -1e-3},
        {"tol_pos": float("nan")},
        {"max_iter": 0},
        {"max_iter": 1.5},
        {"timeout": -1.0},
        {"timeout": float("inf")},
        {"seed": "abc"},
        {"seed": 1.5},
        {"secondary": "sideways"},
        {"secondary": "q0"},  # needs q0
        {"settings": "fast"},
    ],
)
def test_bad_parameters_raise(ur5_urdf: Robot, kwargs: dict) -> None:
    T = ur5_urdf.fk(ur5_urdf.mid_q())
    with pytest.raises(InvalidParameter):
        ik(ur5_urdf, T, **kwargs)


@pytest.mark.parametrize(
    "field, value",
    [
        ("damping_floor", 0.0),
        ("damping_gain", -1.0),
        ("limit_weight", 2.0),
        ("stall_factor", 0.0),
        ("stall_window", 0),
        ("task_weights", "metric"),
        ("max_step", 0.0),
        ("secondary_gain", 0.0),
    ],
)
def test_bad_settings_raise(field: str, value: object) -> None:
    with pytest.raises(InvalidParameter):
        IKSettings(**{field: value})


def test_bad_q0_raises(ur5_urdf: Robot) -> None:
    T = ur5_urdf.fk(ur5_urdf.mid_q())
    with pytest.raises(InvalidInput, match="q0"):
        ik(ur5_urdf, T, np.zeros(5))
    with pytest.raises(InvalidInput, match="NaN"):
        ik(ur5_urdf, T, np.full(6, np.nan))
    with pytest.raises(InvalidInput, match="q0"):
        ik_batch(ur5_urdf, np.stack([T, T, T]), np.zeros((2, 6)))


def test_q0_outside_limits_is_clipped(panda_urdf: Robot) -> None:
    targets, _ = problems(panda_urdf, 1, seed=9)
    res = ik(panda_urdf, targets[0], panda_urdf.upper + 1.0, seed=0)
    assert res.success and within_limits(panda_urdf, res.q)


# --- batch = single, determinism --------------------------------------------------------------------


def test_batch_and_single_agree(arm: Robot) -> None:
    targets, seeds = problems(arm, 30, seed=11)
    batch = ik_batch(arm, targets, seeds, seed=5)
    for i in range(30):
        # Target i of a batch has the stream (seed, i): a one-target batch with first_index = i ...
        one = ik_batch(arm, targets[i : i + 1], seeds[i : i + 1], seed=5, first_index=i)
        np.testing.assert_array_equal(one.q[0], batch.q[i])
    # ... and a single solve is target 0 of a batch with the same seed, bit for bit.
    for i in range(10):
        single = ik(arm, targets[i], seeds[i], seed=17)
        first = ik_batch(arm, targets[i : i + 1], seeds[i : i + 1], seed=17)[0]
        np.testing.assert_array_equal(single.q, first.q)
        assert (single.iterations, single.restarts, single.reason) == (
            first.iterations,
            first.restarts,
            first.reason,
        )
        assert single.pos_error == first.pos_error and single.rot_error == first.rot_error


def test_deterministic_for_a_seed_whatever_the_chunking(panda_urdf: Robot) -> None:
    targets, _ = problems(panda_urdf, 200, seed=12)  # random starts: restarts and streams matter
    a = ik_batch(panda_urdf, targets, seed=42)
    b = ik_batch(panda_urdf, targets, seed=42)
    serial = ik_batch(panda_urdf, targets, seed=42, parallel=False)
    chunks = IKBatchResult.concatenate(
        [ik_batch(panda_urdf, targets[i : i + 37], seed=42, first_index=i) for i in range(0, 200, 37)]
    )
    for other in (b, serial, chunks):
        np.testing.assert_array_equal(a.q, other.q)
        np.testing.assert_array_equal(a.iterations, other.iterations)
        np.testing.assert_array_equal(a.restarts, other.restarts)
    assert a.restarts.sum() > 0  # the streams were used
    c = ik_batch(panda_urdf, targets, seed=43)
    assert not np.array_equal(a.q, c.q)


def test_shared_q0_broadcasts(ur5_urdf: Robot) -> None:
    targets, _ = problems(ur5_urdf, 8)
    q0 = ur5_urdf.mid_q()
    shared = ik_batch(ur5_urdf, targets, q0, seed=0)
    tiled = ik_batch(ur5_urdf, targets, np.tile(q0, (8, 1)), seed=0)
    np.testing.assert_array_equal(shared.q, tiled.q)


def test_empty_batch(ur5_urdf: Robot) -> None:
    res = ik_batch(ur5_urdf, np.empty((0, 4, 4)), seed=0)
    assert res.q.shape == (0, 6) and len(res) == 0 and res.errors.shape == (0, 2)


def test_result_accessors(ur5_urdf: Robot) -> None:
    targets, seeds = problems(ur5_urdf, 3)
    res = ik_batch(ur5_urdf, targets, seeds, seed=0)
    np.testing.assert_array_equal(res.errors, np.stack([res.pos_error, res.rot_error], 1))
    item = res[1]
    assert isinstance(item, IKResult) and item.success == bool(res.success[1])


# --- secondary criterion through the null space (18) -------------------------------------------------


def test_secondary_q0_stays_nearer_q0(panda_urdf: Robot) -> None:
    rng = np.random.default_rng(21)
    N = 300
    q_true = panda_urdf.random_q(rng, N)
    targets = panda_urdf.fk(q_true)
    q0 = np.clip(q_true + rng.normal(0.0, 0.3, q_true.shape), panda_urdf.lower, panda_urdf.upper)
    plain = ik_batch(panda_urdf, targets, q0, seed=0)
    near = ik_batch(panda_urdf, targets, q0, seed=0, secondary="q0")
    pos, rot = independent_errors(panda_urdf, near.q, targets)
    assert near.success.all() and np.all(pos <= TOL) and np.all(rot <= TOL)
    assert within_limits(panda_urdf, near.q)
    d_plain = np.linalg.norm(plain.q - q0, axis=1)
    d_near = np.linalg.norm(near.q - q0, axis=1)
    assert np.all(d_near <= d_plain + 1e-9)  # never farther: the first solution is kept if best
    assert d_near.mean() < 0.98 * d_plain.mean()
    assert np.mean(d_near < d_plain - 1e-3) > 0.3  # and most solutions moved measurably


def test_secondary_mid_stays_nearer_mid_range(panda_urdf: Robot) -> None:
    targets, seeds = problems(panda_urdf, 300, seed=22)
    mid = panda_urdf.mid_q()
    plain = ik_batch(panda_urdf, targets, seeds, seed=0)
    centred = ik_batch(panda_urdf, targets, seeds, seed=0, secondary="mid")
    pos, rot = independent_errors(panda_urdf, centred.q, targets)
    ok = centred.success
    assert ok.mean() >= 0.99 and np.all(pos[ok] <= TOL) and np.all(rot[ok] <= TOL)
    both = plain.success & centred.success
    d_plain = np.linalg.norm(plain.q - mid, axis=1)[both]
    d_mid = np.linalg.norm(centred.q - mid, axis=1)[both]
    assert np.all(d_mid <= d_plain + 1e-9)
    assert d_mid.mean() < 0.95 * d_plain.mean()
    single = ik(panda_urdf, targets[0], seeds[0], seed=0, secondary="mid")
    np.testing.assert_array_equal(single.q, centred.q[0])


# --- the command line: robustik solve ---------------------------------------------------------------


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix (Shepperd's method), for writing target files."""
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = s / 4
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    return np.array(q)


def pose_rows(targets: np.ndarray) -> np.ndarray:
    return np.array([[*T[:3, 3], *matrix_to_quat(T[:3, :3])] for T in targets])


def test_cli_solve_one_target(capsys) -> None:
    import json

    from robustik import cli

    robot = robots.panda()
    T = robot.fk(robot.random_q(np.random.default_rng(1)))
    row = pose_rows(T[None])[0]
    argv = ["solve", "--robot", "panda", "--xyz", *map(str, row[:3]), "--quat", *map(str, row[3:]), "--json"]
    assert cli.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["success"] and len(out["q"]) == 7
    pos, rot = independent_errors(robot, np.array(out["q"]), T)
    assert pos <= 2e-5 and rot <= 2e-5  # the printed quaternion is rounded to 17 digits
    # The table form, with roll-pitch-yaw in degrees; an unreachable target exits with 1.
    assert (
        cli.main(
            ["solve", "--robot", "ur5", "--xyz", "0.3", "0.2", "0.4", "--rpy", "180", "0", "0", "--degrees"]
        )
        == 0
    )
    assert "solved" in capsys.readouterr().out
    assert (
        cli.main(
            ["solve", "--robot", "ur5", "--xyz", "3", "0", "0", "--rpy", "0", "0", "0", "--max-iter", "50"]
        )
        == 1
    )
    assert "NOT solved" in capsys.readouterr().out


def test_cli_solve_batch_files(tmp_path, capsys) -> None:
    from robustik import cli

    robot = robots.ur5()
    targets, _ = problems(robot, 40, seed=30)
    rows = pose_rows(targets)
    csv_in = tmp_path / "targets.csv"
    body = "\n".join(",".join(repr(float(x)) for x in r) for r in rows)
    csv_in.write_text("# poses of the UR5 tool flange\nx,y,z,qx,qy,qz,qw\n" + body + "\n")
    csv_out = tmp_path / "q.csv"
    assert cli.main(["solve", "--robot", "ur5", "--targets", str(csv_in), "--output", str(csv_out)]) == 0
    assert "40 of 40 targets solved" in capsys.readouterr().err
    lines = csv_out.read_text().splitlines()
    assert lines[0].split(",") == [
        *robot.joint_names,
        "success",
        "pos_error",
        "rot_error",
        "iterations",
        "restarts",
    ]
    table = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    assert table.shape == (40, 11) and np.all(table[:, 6] == 1)
    pos, rot = independent_errors(robot, table[:, :6], targets)
    assert np.all(pos <= 2e-5) and np.all(rot <= 2e-5)

    # (N, 4, 4) .npy in, .npy and .npz out; the same answers as the library for the same seed.
    npy_in = tmp_path / "targets.npy"
    np.save(npy_in, targets)
    for out_name in ("q.npy", "q.npz"):
        out = tmp_path / out_name
        assert (
            cli.main(
                ["solve", "--robot", "ur5", "--targets", str(npy_in), "--output", str(out), "--seed", "4"]
            )
            == 0
        )
    expected = ik_batch(robot, targets, seed=4)
    np.testing.assert_array_equal(np.load(tmp_path / "q.npy")[:, :6], expected.q)
    with np.load(tmp_path / "q.npz") as z:
        np.testing.assert_array_equal(z["q"], expected.q)
        np.testing.assert_array_equal(z["success"], expected.success)
    # (N, 7) .npy in, CSV to standard output.
    np.save(npy_in, rows)
    capsys.readouterr()
    assert cli.main(["solve", "--robot", "ur5", "--targets", str(npy_in)]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 41


def test_cli_solve_urdf_robot(tmp_path, capsys) -> None:
    import json

    from robustik import cli

    path = example_robot_data_urdf("ur_description/urdf/ur5_robot.urdf")
    robot = Robot.from_urdf(path, base="base_link", tip="tool0")
    T = robot.fk(robot.random_q(np.random.default_rng(2)))
    row = pose_rows(T[None])[0]
    argv = ["solve", "--robot", str(path), "--base", "base_link", "--tip", "tool0", "--json"]
    argv += ["--xyz", *map(str, row[:3]), "--quat", *map(str, row[3:])]
    assert cli.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    pos, rot = independent_errors(robot, np.array(out["q"]), T)
    assert out["joints"] == list(robot.joint_names) and pos <= 2e-5 and rot <= 2e-5
    assert cli.main([*argv[:3], "--tip", "no_such_link", *argv[7:]]) == 2
    assert "no_such_link" in capsys.readouterr().err


def test_cli_solve_long_batch_in_chunks_matches_one_call(tmp_path) -> None:
    from robustik import cli

    robot = robots.puma560()
    targets, _ = problems(robot, 2500, seed=31)  # above the progress-bar threshold: solved in chunks
    npy_in = tmp_path / "t.npy"
    np.save(npy_in, targets)
    out = tmp_path / "q.npz"
    assert cli.main(["solve", "--targets", str(npy_in), "--output", str(out), "--seed", "8"]) == 0
    with np.load(out) as z:
        np.testing.assert_array_equal(z["q"], ik_batch(robot, targets, seed=8).q)


@pytest.mark.parametrize(
    "content, message",
    [
        ("1,2,3,0,0,0\n", "6 columns, expected 7"),
        ("0.1,0.2,0.3,0,0,0,1,5\n", "8 columns"),
        ("0.1,0.2,0.3,0,0,0,1\n0.1,nan,0.3,0,0,0,1\n", "line 2: NaN"),
        ("0.1,0.2,abc,0,0,0,1\n", "not a number"),
        ("0.1,0.2,0.3,0,0,0,2\n", "not unit"),
        ("# nothing\n", "no targets"),
    ],
)
def test_cli_solve_malformed_csv(tmp_path, capsys, content: str, message: str) -> None:
    from robustik import cli

    path = tmp_path / "bad.csv"
    path.write_text(content)
    assert cli.main(["solve", "--targets", str(path)]) == 2
    assert message in capsys.readouterr().err


def test_cli_solve_other_errors(tmp_path, capsys) -> None:
    from robustik import cli

    bad = np.tile(np.eye(4), (3, 1, 1))
    bad[1, 0, 0] = 3.0
    np.save(tmp_path / "bad.npy", bad)
    np.save(tmp_path / "shape.npy", np.zeros((3, 6)))
    cases = [
        (["solve", "--targets", str(tmp_path / "bad.npy")], "target 1"),
        (["solve", "--targets", str(tmp_path / "shape.npy")], "expected shape"),
        (["solve", "--targets", str(tmp_path / "missing.csv")], "cannot read"),
        (["solve", "--targets", str(tmp_path / "t.json")], "unknown targets format"),
        (["solve", "--xyz", "0.3", "0", "0.3"], "--quat"),
        (["solve"], "either --xyz"),
        (["solve", "--xyz", "0.3", "0", "nan", "--quat", "0", "0", "0", "1"], "finite"),
        (["solve", "--xyz", "0.3", "0", "0.3", "--quat", "0", "0", "0", "2"], "not unit"),
        (["solve", "--xyz", "0.3", "0", "0.3", "--quat", "0", "0", "0", "1", "--q0", "0", "0"], "needs 6"),
        (["solve", "--xyz", "0.3", "0", "0.3", "--quat", "0", "0", "0", "1", "--tol-pos", "-1"], "tol_pos"),
    ]
    for argv, message in cases:
        assert cli.main(argv) == 2, argv
        assert message in capsys.readouterr().err, argv
    np.save(tmp_path / "ok.npy", np.tile(np.eye(4), (2, 1, 1)))
    assert (
        cli.main(["solve", "--targets", str(tmp_path / "ok.npy"), "--output", str(tmp_path / "q.xlsx")]) == 2
    )
    assert "unknown output format" in capsys.readouterr().err


def test_the_parameter_record_carries_every_setting_by_name() -> None:
    import dataclasses

    from robustik.ik import PARAMETERS, _pack_parameters

    robot = robots.puma560()
    settings = IKSettings(
        damping_gain=0.2,
        damping_floor=2e-9,
        limit_weight=0.25,
        max_step=0.5,
        stall_window=4,
        stall_factor=0.6,
        attempt_iters=70,
        secondary_gain=0.4,
        secondary_iters=9,
        secondary_correct=5,
        secondary_improve=2e-3,
    )
    params = _pack_parameters(robot, 1e-4, 2e-4, 77, 0.5, settings)
    assert params.dtype == PARAMETERS and params.shape == (1,) and not params.flags.writeable
    p = params[0]
    for f in dataclasses.fields(IKSettings):
        if f.name != "task_weights":  # it becomes the weights below
            assert p[f.name] == getattr(settings, f.name), f.name
    assert (p["tol_pos"], p["tol_rot"], p["max_iter"], p["timeout_ns"]) == (1e-4, 2e-4, 77, 0.5e9)
    assert p["wx_pos"] == pytest.approx(math.pi / robot.reach) and p["wx_rot"] == 1.0
