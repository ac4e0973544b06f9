"""``robustik solve``: position IK for one target given on the command line, or a file of targets.

One target: ``--xyz X Y Z`` [m] with ``--quat QX QY QZ QW`` (unit quaternion, scalar last) or
``--rpy ROLL PITCH YAW`` [rad, or degrees with ``--degrees``; R = Rz(yaw) Ry(pitch) Rx(roll)]. The
answer is printed as a table (or JSON with ``--json``); the exit code is 0 when solved, 1 when not.

A batch: ``--targets FILE`` with

- ``.csv`` (or ``.txt``): one target per row, 7 comma-separated columns ``x y z qx qy qz qw``
  (position [m], unit quaternion scalar last; a quaternion whose norm is within 1e-3 of 1 is
  normalised). An optional first row of column names and lines starting with ``#`` are skipped.
- ``.npy``: a float array (N, 7) with the same columns, or (N, 4, 4) homogeneous matrices.

and ``--output FILE`` (default: CSV on standard output) with

- ``.csv``: a header row, then per target the n joint positions (named by the joints) [rad or m],
  ``success`` (0/1), ``pos_error`` [m], ``rot_error`` [rad], ``iterations``, ``restarts``;
- ``.npy``: the same columns as a float64 array (N, n + 5);
- ``.npz``: arrays ``q`` (N, n), ``success``, ``pos_error``, ``rot_error``, ``iterations``,
  ``restarts``.

The exit code of a batch is 0 when it ran (the ``success`` column tells which targets were solved).
A long batch shows a progress bar on standard error; ``--dask ADDRESS`` solves it on a Dask cluster
(see :mod:`robustik.distributed`). Malformed files, wrong column counts and NaN are reported with the
file and row, and exit code 2.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from robustik.commands.common import add_robot_arguments, robot_from_args
from robustik.errors import InvalidInput, RobustikError
from robustik.ik import IKBatchResult, ik, ik_batch
from robustik.model import Robot
from robustik.spatial import FloatArray, quat_to_matrix, rpy_to_matrix, transform, validate_pose

__all__ = ["CSV_COLUMNS", "add_parser", "read_targets", "run", "write_results"]

CSV_COLUMNS = ("x", "y", "z", "qx", "qy", "qz", "qw")
QUAT_TOL = 1e-3  # accepted |norm - 1| of a quaternion read from a file (printed values are rounded)
PROGRESS_MIN = 2000  # targets from which a progress bar is shown
_CHUNK = 1000  # targets per progress step


def add_parser(sub: Any) -> None:
    """Add ``solve`` to the subcommands."""
    p = sub.add_parser(
        "solve",
        help="position IK for one target or a file of targets",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_robot_arguments(p)
    one = p.add_argument_group("one target")
    one.add_argument("--xyz", type=float, nargs=3, metavar=("X", "Y", "Z"), help="position [m]")
    rot = one.add_mutually_exclusive_group()
    rot.add_argument("--quat", type=float, nargs=4, metavar=("QX", "QY", "QZ", "QW"), help="unit quaternion")
    rot.add_argument("--rpy", type=float, nargs=3, metavar=("ROLL", "PITCH", "YAW"), help="[rad]")
    many = p.add_argument_group("a batch")
    many.add_argument("--targets", type=Path, help="targets file: .csv/.txt (x y z qx qy qz qw) or .npy")
    many.add_argument("--output", type=Path, help="results file: .csv, .npy or .npz (default: CSV to stdout)")
    many.add_argument("--dask", metavar="ADDRESS", help="solve on the Dask scheduler at ADDRESS")
    many.add_argument("--chunk-size", type=int, default=2000, help="targets per Dask task")
    many.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--q0", type=float, nargs="+", help="first guess (default: random within the limits)")
    p.add_argument("--degrees", action="store_true", help="--rpy and --q0 are in degrees")
    p.add_argument("--tol-pos", type=float, default=1e-5, help="position tolerance [m]")
    p.add_argument("--tol-rot", type=float, default=1e-5, help="rotation tolerance [rad]")
    p.add_argument("--max-iter", type=int, default=2000, help="iterations per target, restarts included")
    p.add_argument("--timeout", type=float, help="time budget per target [s] (default: none)")
    p.add_argument("--secondary", choices=("none", "q0", "mid"), default="none", help="null-space criterion")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts and restarts")
    p.add_argument("--json", action="store_true", help="print JSON (one target)")
    p.set_defaults(func=run)


# --- files ---------------------------------------------------------------------------------------------


def _poses_from_rows(rows: FloatArray, where: str, lines: list[int] | None = None) -> FloatArray:
    """(N, 7) rows of x y z qx qy qz qw -> (N, 4, 4), with the row named in errors."""
    out = np.empty((rows.shape[0], 4, 4))
    for i, row in enumerate(rows):
        label = f"{where}: line {lines[i]}" if lines is not None else f"{where}: row {i}"
        if not np.all(np.isfinite(row)):
            raise InvalidInput(f"{label}: NaN or inf in {row.tolist()}")
        try:
            R = quat_to_matrix(row[3:], tol=QUAT_TOL)
        except InvalidInput as exc:
            raise InvalidInput(f"{label}: {exc}") from None
        out[i] = transform(R, row[:3])
    return out


def _read_csv(path: Path) -> FloatArray:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidInput(f"{path}: cannot read: {exc}") from None
    rows: list[list[float]] = []
    lines: list[int] = []
    for number, fields in enumerate(csv.reader(io.StringIO(text)), start=1):
        cells = [c.strip() for c in fields]
        if not cells or all(c == "" for c in cells) or cells[0].startswith("#"):
            continue
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if not rows and [c.lower() for c in cells] == list(CSV_COLUMNS):
                continue  # the header row
            raise InvalidInput(
                f"{path}: line {number}: not a number in {cells!r} (columns: {' '.join(CSV_COLUMNS)})"
            ) from None
        if len(values) != len(CSV_COLUMNS):
            raise InvalidInput(
                f"{path}: line {number}: {len(values)} columns, expected 7 ({' '.join(CSV_COLUMNS)})"
            )
        rows.append(values)
        lines.append(number)
    if not rows:
        raise InvalidInput(f"{path}: no targets (expected rows of {' '.join(CSV_COLUMNS)})")
    return _poses_from_rows(np.array(rows), str(path), lines)


def read_targets(path: Path) -> FloatArray:
    """Targets (N, 4, 4) from a ``.csv``/``.txt`` or ``.npy`` file (formats in the module docstring).

    Raises:
        InvalidInput: a file that cannot be read, no targets, a wrong column count or shape, a
            non-number (or a complex one), NaN or inf, a quaternion that is not unit, or a matrix that
            is not a rigid transform.
    """
    suffix = path.suffix.lower()
    if suffix in (".csv", ".txt"):
        return _read_csv(path)
    if suffix == ".npy":
        try:
            data = np.load(path, allow_pickle=False)
        except Exception as exc:  # numpy's header parser raises many types: TokenError, SyntaxError, ...
            raise InvalidInput(f"{path}: not a readable .npy file: {type(exc).__name__}: {exc}") from None
        if not (np.issubdtype(data.dtype, np.integer) or np.issubdtype(data.dtype, np.floating)):
            raise InvalidInput(f"{path}: expected an array of real numbers, got dtype {data.dtype}")
        if data.ndim >= 1 and data.shape[0] == 0:
            raise InvalidInput(f"{path}: no targets (the array has shape {data.shape})")
        data = data.astype(np.float64)
        if data.ndim == 2 and data.shape[1] == 7:
            return _poses_from_rows(data, str(path))
        if data.ndim == 3 and data.shape[1:] == (4, 4):
            for i, T in enumerate(data):
                validate_pose(T, f"{path}: target {i}")
            return np.ascontiguousarray(data)
        raise InvalidInput(
            f"{path}: expected shape (N, 7) (x y z qx qy qz qw) or (N, 4, 4), got {data.shape}"
        )
    raise InvalidInput(f"{path}: unknown targets format {suffix!r}; use .csv, .txt or .npy")


def _columns(robot: Robot) -> list[str]:
    return [*robot.joint_names, "success", "pos_error", "rot_error", "iterations", "restarts"]


def _table(result: IKBatchResult) -> FloatArray:
    return np.column_stack(
        [
            result.q,
            result.success.astype(float),
            result.pos_error,
            result.rot_error,
            result.iterations.astype(float),
            result.restarts.astype(float),
        ]
    )


def write_results(robot: Robot, result: IKBatchResult, path: Path | None) -> None:
    """Write a batch's results as ``.csv``, ``.npy`` or ``.npz`` (or CSV to stdout when ``path`` is None).

    Raises:
        InvalidInput: an unknown suffix, or a file that cannot be written.
    """
    suffix = None if path is None else path.suffix.lower()
    try:
        if suffix == ".npy":
            np.save(path, _table(result))  # type: ignore[arg-type]
        elif suffix == ".npz":
            np.savez(
                path,  # type: ignore[arg-type]
                q=result.q,
                success=result.success,
                pos_error=result.pos_error,
                rot_error=result.rot_error,
                iterations=result.iterations,
                restarts=result.restarts,
            )
        elif suffix in (None, ".csv", ".txt"):
            stream = sys.stdout if path is None else path.open("w", newline="")
            try:
                writer = csv.writer(stream)
                writer.writerow(_columns(robot))
                for i in range(len(result)):
                    writer.writerow(
                        [
                            *(repr(float(x)) for x in result.q[i]),
                            int(result.success[i]),
                            f"{result.pos_error[i]:.6g}",
                            f"{result.rot_error[i]:.6g}",
                            int(result.iterations[i]),
                            int(result.restarts[i]),
                        ]
                    )
            finally:
                if path is not None:
                    stream.close()
        else:
            raise InvalidInput(f"{path}: unknown output format {suffix!r}; use .csv, .npy or .npz")
    except OSError as exc:
        raise InvalidInput(f"{path}: cannot write: {exc}") from None


# --- running -------------------------------------------------------------------------------------------


def _q0(args: argparse.Namespace, robot: Robot) -> FloatArray | None:
    if args.q0 is None:
        return None
    q0 = np.array(args.q0, dtype=float)
    if q0.shape != (robot.n,):
        raise InvalidInput(f"--q0 needs {robot.n} values for {robot.name}, got {q0.size}")
    return np.radians(q0) if args.degrees else q0


def _options(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "tol_pos": args.tol_pos,
        "tol_rot": args.tol_rot,
        "max_iter": args.max_iter,
        "timeout": args.timeout,
        "seed": args.seed,
        "secondary": args.secondary,
    }


def _solve_one(args: argparse.Namespace, robot: Robot) -> int:
    from rich.console import Console
    from rich.table import Table

    if args.quat is None and args.rpy is None:
        raise RobustikError("give the orientation with --quat QX QY QZ QW or --rpy ROLL PITCH YAW")
    xyz = np.array(args.xyz, dtype=float)
    if not np.all(np.isfinite(xyz)):
        raise InvalidInput(f"--xyz must be finite, got {xyz.tolist()}")
    if args.quat is not None:
        R = quat_to_matrix(args.quat)
    else:
        rpy = np.array(args.rpy, dtype=float)
        if not np.all(np.isfinite(rpy)):
            raise InvalidInput(f"--rpy must be finite, got {rpy.tolist()}")
        if args.degrees:
            rpy = np.radians(rpy)
        R = rpy_to_matrix(*rpy)
    target = transform(R, xyz)
    res = ik(robot, target, _q0(args, robot), **_options(args))
    if args.json:
        payload = {
            "robot": robot.name,
            "joints": list(robot.joint_names),
            "q": res.q.tolist(),
            "success": res.success,
            "pos_error": res.pos_error,
            "rot_error": res.rot_error,
            "iterations": res.iterations,
            "restarts": res.restarts,
            "reason": res.reason,
        }
        print(json.dumps(payload, indent=2))
        return 0 if res.success else 1
    console = Console()
    verdict = "[green]solved[/green]" if res.success else "[red]NOT solved[/red]"
    table = Table(title=f"{robot.name}: IK {verdict}")
    for col in ("#", "joint", "q", "q [deg]", "lower", "upper"):
        table.add_column(col, justify="left" if col == "joint" else "right")
    for i, name in enumerate(robot.joint_names):
        prismatic = robot.joint_types[i] == "prismatic"
        unit = " m" if prismatic else " rad"
        table.add_row(
            str(i + 1),
            name,
            f"{res.q[i]:.6f}{unit}",
            "" if prismatic else f"{math.degrees(res.q[i]):.3f}",
            f"{robot.lower[i]:.4f}",
            f"{robot.upper[i]:.4f}",
        )
    console.print(table)
    console.print(
        f"position error {res.pos_error:.3e} m (tol {args.tol_pos:g}), rotation error {res.rot_error:.3e} "
        f"rad (tol {args.tol_rot:g}); {res.iterations} iterations, {res.restarts} restarts; {res.reason}"
    )
    return 0 if res.success else 1


def _solve_many(args: argparse.Namespace, robot: Robot) -> int:
    import time

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    if args.output is not None and args.output.suffix.lower() not in (".csv", ".txt", ".npy", ".npz"):
        raise InvalidInput(
            f"{args.output}: unknown output format {args.output.suffix!r}; use .csv, .npy or .npz"
        )
    targets = read_targets(args.targets)
    N = targets.shape[0]
    if N == 0:
        raise InvalidInput(f"{args.targets}: no targets")
    q0 = _q0(args, robot)
    options = _options(args)
    err = Console(stderr=True)
    show = N >= PROGRESS_MIN and not args.no_progress
    progress = Progress(
        TextColumn("solving"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=err,
        disable=not show,
        transient=True,
    )
    t0 = time.perf_counter()
    with progress:
        task = progress.add_task("ik", total=N)
        if args.dask:
            from robustik.distributed import ik_batch_distributed

            seed = options.pop("seed")
            result = ik_batch_distributed(
                robot,
                targets,
                q0,
                address=args.dask,
                chunk_size=args.chunk_size,
                seed=seed,
                on_chunk=lambda k: progress.advance(task, k),
                **options,
            )
        else:
            ik_batch(robot, targets[:1], q0, **options)  # validate everything before the long run
            parts = []
            for a in range(0, N, _CHUNK):
                parts.append(ik_batch(robot, targets[a : a + _CHUNK], q0, first_index=a, **options))
                progress.advance(task, len(parts[-1]))
            result = IKBatchResult.concatenate(parts)
    elapsed = time.perf_counter() - t0
    write_results(robot, result, args.output)
    solved = int(result.success.sum())
    err.print(
        f"{robot.name}: {solved} of {N} targets solved ({solved / N:.2%}) in {elapsed:.2f} s"
        + (f"; results in {args.output}" if args.output is not None else "")
    )
    return 0


def run(args: argparse.Namespace) -> int:
    """Solve one target or a batch; see the module docstring."""
    if (args.xyz is None) == (args.targets is None):
        raise RobustikError("give either --xyz (with --quat or --rpy) for one target, or --targets FILE")
    if args.targets is None and (args.output is not None or args.dask is not None):
        raise RobustikError("--output and --dask apply to a batch (--targets FILE)")
    if args.targets is not None and (args.quat is not None or args.rpy is not None):
        raise RobustikError("--quat and --rpy apply to one target (--xyz)")
    robot = robot_from_args(args)
    if args.targets is not None:
        return _solve_many(args, robot)
    return _solve_one(args, robot)
