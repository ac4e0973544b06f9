"""3D replays of runs for the demo's report: one self-contained block per scenario, no extra needed.

Each block is a canvas drawn by a small WebGL script of this package (``replay.js``, included once
per page by :func:`replay_script`) from data embedded in the block: per frame, the joint origins and
the tip of each run, the command's position and approach axis, the errors. The page plays offline
(no library, no network); drag to orbit, wheel to zoom, a slider to scrub.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robustik.errors import InvalidParameter
from robustik.model import Robot
from robustik.sim.runner import Run
from robustik.spatial import FloatArray

__all__ = ["replay_block", "replay_data", "replay_script"]

_OURS = (0.85, 0.35, 0.1)  # the first run's colour (RGB, 0-1)
_OTHER = (0.55, 0.55, 0.6)


def _b64(values: FloatArray) -> str:
    return base64.b64encode(np.ascontiguousarray(values, dtype="<f4").tobytes()).decode("ascii")


def replay_data(robot: Robot, runs: Sequence[Run], fps: float = 25.0) -> dict[str, Any]:
    """The data of a replay: the runs of one scenario sampled at ``fps`` frames per second.

    Raises:
        InvalidParameter: no runs, runs of different scenarios, or ``fps`` not > 0.
    """
    if not runs:
        raise InvalidParameter("a replay needs at least one run")
    sc = runs[0].scenario
    if any(r.scenario is not sc for r in runs):
        raise InvalidParameter("the runs of a replay must be of one scenario")
    if not (math.isfinite(fps) and fps > 0):
        raise InvalidParameter(f"fps must be finite and > 0, got {fps}")
    frames = max(2, round(sc.duration * fps) + 1)
    idx = np.unique(np.linspace(0, sc.steps - 1, frames).round().astype(int))
    axis_len = 0.12 * robot.reach
    arms, tips = [], []
    for run in runs:
        origins, _ = robot.joint_axes(run.q[idx])
        T = robot.fk(run.q[idx])
        pts = np.concatenate([np.zeros((len(idx), 1, 3)), origins, T[:, None, :3, 3]], axis=1)
        arms.append(pts)
        tips.append(T[:, :3, 3] + axis_len * T[:, :3, 2])
    targets = sc.targets[idx]
    goal = targets[:, :3, 3]
    everything = np.concatenate([a.reshape(-1, 3) for a in arms] + [goal], axis=0)
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    path = sc.targets[np.unique(np.linspace(0, sc.steps - 1, min(sc.steps, 400)).round().astype(int)), :3, 3]
    return {
        "scenario": sc.name,
        "fps": float(fps),
        "frames": len(idx),
        "points": int(arms[0].shape[1]),
        "time": [round(float(t), 3) for t in sc.time[idx]],
        "schemes": [r.scheme for r in runs],
        "colors": [list(_OURS if k == 0 else _OTHER) for k in range(len(runs))],
        "arms": [_b64(a) for a in arms],
        "tip_axis": [_b64(t) for t in tips],
        "target": _b64(goal),
        "target_axis": _b64(goal + axis_len * targets[:, :3, 2]),
        "path": _b64(path),
        "error_mm": [[round(1e3 * float(e), 2) for e in r.pos_error[idx]] for r in runs],
        "error_deg": [[round(math.degrees(float(e)), 2) for e in r.rot_error[idx]] for r in runs],
        "centre": [float(x) for x in 0.5 * (lo + hi)],
        "half": float(0.5 * np.max(hi - lo) + axis_len),
        "floor": float(min(lo[2], 0.0)),
        "radius": 0.012 * robot.reach,
    }


def replay_block(robot: Robot, runs: Sequence[Run], fps: float = 25.0) -> str:
    """The HTML block of one scenario's replay (needs :func:`replay_script` once on the page)."""
    # "</" would end the script element early; "<\/" reads the same in JSON.
    data = json.dumps(replay_data(robot, runs, fps), separators=(",", ":")).replace("</", "<\\/")
    names = " and ".join(html.escape(r.scheme) for r in runs)
    return (
        f"<div class='robustik-replay' data-scenario='{html.escape(runs[0].scenario.name)}'>"
        f"<p class='small'>3D replay of {names} (orange: {html.escape(runs[0].scheme)}, grey: the "
        "others; red: the command). Drag to turn, wheel to zoom.</p>"
        "<canvas width='720' height='420' style='border:1px solid #ccc;cursor:grab'></canvas><br>"
        "<button class='rr-play'>play</button> <input class='rr-slider' type='range' min='0' value='0' "
        "style='width:560px'> <span class='rr-label small'></span>"
        f"<script type='application/json'>{data}</script></div>"
    )


def replay_script() -> str:
    """The ``<script>`` element that draws every replay block of a page."""
    source = (Path(__file__).parent / "replay.js").read_text(encoding="utf-8")
    return f"<script>{source}</script>"
