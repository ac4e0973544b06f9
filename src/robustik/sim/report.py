"""The demo's outputs: the summary table, ``metrics.json`` and the self-contained ``report.html``.

The HTML report embeds every figure as base64 (PNG plots, GIF animations), so the one file can be
mailed or archived; it states the claims of the paper with the measured evidence for and against
each, including where another scheme beats ours.
"""

from __future__ import annotations

import base64
import html
import json
import math
import platform
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robustik.sim.claims import Claim
from robustik.sim.metrics import Metrics
from robustik.sim.scenarios import Scenario

__all__ = ["TABLE_COLUMNS", "ScenarioFigures", "table_rows", "write_html", "write_metrics_json"]

TABLE_COLUMNS = (
    "scenario",
    "scheme",
    "req. speed / limit",
    "scaled %",
    "peak accel [rad/s²]",
    "max err [mm]",
    "max err [deg]",
    "exact % (free)",
    "scaling dev. [mm]",
    "recovery [s]",
    "viol.",
    "p99 [µs]",
)
"""Columns of :func:`table_rows`; errors are over the reachable steps, after each step."""


def _fmt(x: float | None, spec: str) -> str:
    if x is None:
        return "-"
    if not math.isfinite(x):
        return "never"
    return format(x, spec)


def table_rows(metrics: Sequence[Metrics]) -> list[tuple[str, ...]]:
    """One row of strings per run, in the order of :data:`TABLE_COLUMNS`."""
    rows: list[tuple[str, ...]] = []
    for m in metrics:
        recovery = None if m.recovered is None else (m.recovery_time if m.recovered else math.inf)
        rows.append(
            (
                m.scenario,
                m.scheme,
                _fmt(m.speed_ratio_requested, ".3g"),
                _fmt(100.0 * m.speed_limited_fraction, ".1f"),
                _fmt(m.peak_accel_max, ".3g"),
                _fmt(1000.0 * m.reachable_pos_max, ".3g"),
                _fmt(math.degrees(m.reachable_rot_max), ".3g"),
                _fmt(None if m.exact_fraction_free is None else 100.0 * m.exact_fraction_free, ".1f"),
                _fmt(1000.0 * m.scaling_deviation_pos, ".3g"),
                _fmt(recovery, ".3g"),
                str(m.limit_violations + m.nonfinite),
                _fmt(m.compute_us_p99, ".3g"),
            )
        )
    return rows


def write_metrics_json(
    path: Path,
    metrics: Sequence[Metrics],
    claims: Sequence[Claim],
    meta: Mapping[str, Any],
    variants: Sequence[Metrics] = (),
    physics: Sequence[Mapping[str, Any]] = (),
) -> Path:
    """``metrics.json``: the settings, every run's metrics, the claims' verdicts, the variants and physics."""
    payload = {
        "meta": dict(meta),
        "runs": [m.to_dict() for m in metrics],
        "variants": [m.to_dict() for m in variants],
        "physics": [dict(t) for t in physics],
        "claims": [
            {"key": c.key, "quote": c.quote, "verdict": c.verdict, "evidence": list(c.evidence)}
            for c in claims
        ],
    }
    path.write_text(json.dumps(payload, indent=1, allow_nan=False))
    return path


@dataclass
class ScenarioFigures:
    """The files made for one scenario, in the order the report shows them."""

    scenario: Scenario
    images: list[Path] = field(default_factory=list)
    animation: Path | None = None
    replay: str | None = None
    """A 3D replay block (:func:`robustik.viz.replay.replay_block`), shown first."""


_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; } h3 { margin-bottom: 0.3em; }
table { border-collapse: collapse; font-size: 0.82em; margin: 0.8em 0; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th { background: #f2f2f2; } td:nth-child(-n+2) { text-align: left; }
tr.ours td { background: #fff3f0; font-weight: 600; }
.verdict { font-weight: 700; padding: 1px 6px; border-radius: 3px; color: white; }
.holds { background: #2e7d32; } .partly { background: #ef6c00; } .fails { background: #c62828; }
.not-run { background: #777; }
.quote { font-style: italic; color: #444; } img { max-width: 100%; }
.small { font-size: 0.85em; color: #555; }
"""


def _embed(path: Path) -> str:
    kind = "gif" if path.suffix.lower() == ".gif" else "png"
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(path.name)}" src="data:image/{kind};base64,{data}">'


def _table_html(metrics: Sequence[Metrics], ours: str) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in TABLE_COLUMNS)
    body = []
    for m, row in zip(metrics, table_rows(metrics), strict=True):
        cls = ' class="ours"' if m.scheme == ours else ""
        body.append(f"<tr{cls}>" + "".join(f"<td>{html.escape(x)}</td>" for x in row) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def write_html(
    path: Path,
    *,
    robot_name: str,
    ours: str,
    metrics: Sequence[Metrics],
    claims: Sequence[Claim],
    others_win: Sequence[str],
    figures: Sequence[ScenarioFigures],
    meta: Mapping[str, Any],
    variants: Sequence[Metrics] = (),
    physics: tuple[Sequence[str], Sequence[Sequence[str]]] | None = None,
) -> Path:
    """Write the self-contained HTML report.

    Args:
        path: The file to write.
        robot_name: The robot's name.
        ours: The scheme that stands for the paper's method.
        metrics: Every run's metrics (table order).
        claims: The evaluated claims.
        others_win: Figures in which another scheme beats ours.
        figures: Per scenario, the images and the animation to embed.
        meta: Settings and environment to print in the header.
        variants: Metrics of ours with other parameters than the defaults (a sensitivity table).
        physics: ``(columns, rows)`` of the physics slave's tracking, beside the ideal slave's error.
    """
    e = html.escape
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>robustik demo: {e(robot_name)}</title><style>{_CSS}</style></head><body>",
        f"<h1>robustik demo: weighted damped least squares with dynamic weighting on {e(robot_name)}</h1>",
        "<p>Each scenario is a scripted master command at the controller's rate; every scheme drives the "
        "same controller (the same safety layer: speeds scaled uniformly to the limits, joints clipped at "
        f"their limits) through the same commands. <b>{e(ours)}</b> is the paper's scheme, equations "
        "(22)-(29); the others are the baselines of section 6.2 and plain damped least squares.</p>",
        "<p class='small'>" + " · ".join(f"{e(str(k))}: {e(str(v))}" for k, v in meta.items()) + "</p>",
        "<h2>The paper's claims against the measurements</h2>",
    ]
    for c in claims:
        cls = c.verdict.replace(" ", "-")
        parts.append(
            f"<h3><span class='verdict {cls}'>{e(c.verdict)}</span> {e(c.key)}</h3>"
            f"<p class='quote'>{e(c.quote)}</p><ul>"
            + "".join(f"<li>{e(x)}</li>" for x in c.evidence)
            + "</ul>"
        )
    parts.append("<h2>Where another scheme does better than ours</h2>")
    if others_win:
        parts.append("<ul>" + "".join(f"<li>{e(x)}</li>" for x in others_win) + "</ul>")
    else:
        parts.append("<p>Nowhere by more than 20% on the compared figures.</p>")
    if variants:
        parts.append("<h2>Sensitivity: the paper's scheme with other parameters (not the defaults)</h2>")
        parts.append(
            "<p>The same scenarios with a few parameters of the paper's scheme changed, to tell a poorly "
            "chosen default from a limit of the method. The first row of each scenario is the default.</p>"
        )
        by_scenario: dict[str, list[Metrics]] = {}
        for m in metrics:
            if m.scheme == ours:
                by_scenario.setdefault(m.scenario, []).append(m)
        for v in variants:
            by_scenario.setdefault(v.scenario, []).append(v)
        rows = [m for group in by_scenario.values() for m in group]
        parts.append(_table_html(rows, ours))
    if physics is not None:
        columns, physics_rows = physics
        parts.append("<h2>Physics slave: the same commands into a MuJoCo simulation of the arm</h2>")
        parts.append(
            f"<p class='small'>{e(str(meta.get('physics slave', '')))}. Tip errors of the simulated arm "
            "(forward kinematics of its measured joints) beside those of the ideal slave; lag: the delay "
            "that best aligns the measured joints with the commands; overshoot: the largest distance a joint "
            "ran ahead of its command; saturated: control periods with a joint at its torque limit.</p>"
        )
        if physics_rows:
            head = "".join(f"<th>{e(c)}</th>" for c in columns)
            ours_row = ' class="ours"'
            body = "".join(
                f"<tr{ours_row if row[1] == ours else ''}>"
                + "".join(f"<td>{e(x)}</td>" for x in row)
                + "</tr>"
                for row in physics_rows
            )
            parts.append(f"<table><tr>{head}</tr>{body}</table>")
    parts.append("<h2>Metrics</h2>")
    parts.append(
        "<p class='small'>req. speed / limit: the largest joint speed the scheme asked for, before the "
        "safety layer, over its limit; scaled %: steps the safety layer scaled; errors after each step, over "
        "the reachable commands; exact % (free): steps with both errors below 1e-9 among those away from "
        "singularity and limit regions; scaling dev.: the largest tip motion removed by the scaling in one "
        "episode of scaled steps; recovery: time until both errors are below 1e-4 (m, rad) after the command "
        "comes back within reach; viol.: limit violations plus NaN steps; p99: 99th percentile of the "
        "step's compute time.</p>"
    )
    parts.append(_table_html(metrics, ours))
    parts.append("<h2>Scenarios</h2>")
    for fig in figures:
        sc = fig.scenario
        phases = ", ".join(
            f"{p.name} {p.start / sc.rate_hz:.1f}-{p.stop / sc.rate_hz:.1f} s" for p in sc.phases[:12]
        )
        parts.append(
            f"<h3>{e(sc.name)}</h3><p>{e(sc.description)}</p><p class='small'>{sc.steps} steps at "
            f"{sc.rate_hz:g} Hz ({sc.duration:.1f} s); {100 * sc.reachable.mean():.0f}% of the commands "
            f"reachable, {100 * sc.free.mean():.0f}% away from singularities and limits. "
            f"Phases: {e(phases)}. "
            "Shading in the plots: grey, unreachable command; orange, reachable but near a singularity or a "
            "limit.</p>"
        )
        if fig.replay is not None:
            parts.append(fig.replay)
        if fig.animation is not None:
            parts.append(_embed(fig.animation))
        for image in fig.images:
            parts.append(_embed(image))
    if any(fig.replay is not None for fig in figures):
        from robustik.viz.replay import replay_script

        parts.append(replay_script())
    parts.append(
        f"<p class='small'>Python {e(platform.python_version())} on {e(platform.machine())}; "
        "generated by <code>robustik demo</code>.</p></body></html>"
    )
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
