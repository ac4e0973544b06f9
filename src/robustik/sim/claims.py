"""The paper's claims, each checked against the measured metrics of the demo's runs.

Each :class:`Claim` quotes the paper, states the measured evidence for and against it, and gives a
verdict: ``holds``, ``partly`` (holds in part, or only against some baselines) or ``fails``. The
verdicts are computed from the numbers, never written by hand, and :func:`where_others_win` lists
every figure in which another scheme does clearly better than ours.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from robustik.sim.metrics import Metrics

__all__ = ["Claim", "evaluate_claims", "where_others_win"]

Verdict = Literal["holds", "partly", "fails", "not run"]
Table = Mapping[str, Mapping[str, Metrics]]  # scenario -> scheme -> metrics

_REAL_TIME_US = 1e6 / 300.0  # the paper's cycle at about 300 Hz [us]


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and what the runs say about it.

    Attributes:
        key: Short identifier.
        quote: The paper's words (section 6.1 goals, section 7 results).
        verdict: ``holds``, ``partly``, ``fails`` or ``not run``.
        evidence: What was measured, for and against, in plain sentences.
    """

    key: str
    quote: str
    verdict: Verdict
    evidence: tuple[str, ...]


def _get(table: Table, scenario: str, scheme: str) -> Metrics | None:
    return table.get(scenario, {}).get(scheme)


def _deg(x: float | None) -> str:
    return "n/a" if x is None else f"{math.degrees(x):.3g} deg"


def _mm(x: float | None) -> str:
    return "n/a" if x is None else f"{x * 1000:.3g} mm"


def _claim_exact(table: Table, ours: str) -> Claim:
    quote = "Away from singularities and joint limits an exact solution is obtained (sections 6.1 and 7)."
    m = _get(table, "track", ours)
    if m is None or m.exact_fraction_free is None:
        return Claim("exact", quote, "not run", ("the track scenario was not run",))
    ev = [
        f"track: {ours} solves {100 * m.exact_fraction_free:.2f}% of the steps away from singularities and "
        f"limits to below 1e-9 (largest error {_mm(m.free_pos_max)}, {_deg(m.free_rot_max)})."
    ]
    others = [
        f"{s} {100 * (x.exact_fraction_free or 0.0):.1f}%" for s, x in table["track"].items() if s != ours
    ]
    ev.append("Exact fraction of the others on the same steps: " + ", ".join(others) + ".")
    w = _get(table, "wander", ours)
    if w is not None and w.exact_fraction_free is not None:
        ev.append(
            f"wander: {100 * w.exact_fraction_free:.1f}% of the free steps exact (steps just after leaving a "
            "region or an unreachable stretch are still converging)."
        )
    verdict: Verdict = (
        "holds" if m.exact_fraction_free >= 0.999 else "partly" if m.exact_fraction_free > 0.9 else "fails"
    )
    return Claim("exact", quote, verdict, tuple(ev))


def _claim_rates(table: Table, ours: str) -> Claim:
    quote = (
        "Operation near a singularity results in approximate solutions with damped motion for the joints "
        "which swing about dangerously if the exact solution is used; joint rates kept within safe bounds "
        "(sections 6.1 and 7)."
    )
    ev: list[str] = []
    ratios = []
    better = True
    for sc in ("wrist", "elbow"):
        m, u = _get(table, sc, ours), _get(table, sc, "Undamped")
        if m is None or u is None:
            continue
        ratios.append(m.speed_ratio_requested)
        better &= m.speed_ratio_requested < 0.5 * u.speed_ratio_requested or m.speed_ratio_requested <= 1.0
        ev.append(
            f"{sc}: {ours} asks for at most {m.speed_ratio_requested:.2f} x the joint speed limit before the "
            f"safety layer (Undamped {u.speed_ratio_requested:.3g} x); the safety layer scaled "
            f"{100 * m.speed_limited_fraction:.1f}% of {ours}'s steps (Undamped "
            f"{100 * u.speed_limited_fraction:.1f}%)."
        )
        best = min(table[sc].values(), key=lambda x: x.speed_ratio_requested)
        if best.scheme != ours:
            ev.append(f"{sc}: the lowest request is {best.scheme}'s, {best.speed_ratio_requested:.2f} x.")
    if not ratios:
        return Claim("rates", quote, "not run", ("the wrist and elbow scenarios were not run",))
    if max(ratios) <= 1.0:
        verdict: Verdict = "holds"
    elif better:
        verdict = "partly"
        ev.append("Against the claim: the requests exceed the limits, and the safety layer scaled them down.")
    else:
        verdict = "fails"
    return Claim("rates", quote, verdict, tuple(ev))


def _claim_task(table: Table, ours: str) -> Claim:
    quote = (
        "An approximate solution, that is near the desired solution in the task space and is physically "
        "realizable in the joint space, is obtained near singularities (section 6.1)."
    )
    m, u = _get(table, "wrist", ours), _get(table, "wrist", "Undamped")
    if m is None:
        return Claim("task", quote, "not run", ("the wrist scenario was not run",))
    ev = [
        f"wrist: {ours}'s largest error is {_mm(m.reachable_pos_max)} and {_deg(m.reachable_rot_max)}; "
        f"after the pass it is {_mm(m.final_pos_error)}, {_deg(m.final_rot_error)}."
    ]
    if u is not None:
        ev.append(
            f"Undamped asks for the exact solution, which the safety layer can only scale down: the tip then "
            f"lags by up to {_mm(u.reachable_pos_max)} ({_mm(u.scaling_deviation_pos)} of motion removed by "
            f"the scaling in one episode; {ours}: {_mm(m.scaling_deviation_pos)})."
        )
    best = min(table["wrist"].values(), key=lambda x: x.reachable_pos_max + x.reachable_rot_max)
    if best.scheme != ours:
        ev.append(
            f"Smallest combined error in the wrist scenario: {best.scheme} ({_mm(best.reachable_pos_max)}, "
            f"{_deg(best.reachable_rot_max)})."
        )
    returns = m.final_pos_error < 1e-6 and m.final_rot_error < 1e-6
    bounded = u is None or m.reachable_pos_max <= u.reachable_pos_max
    verdict: Verdict = (
        "holds" if returns and bounded and m.limit_violations == 0 else "partly" if returns else "fails"
    )
    return Claim("task", quote, verdict, tuple(ev))


def _claim_smooth(table: Table, ours: str) -> Claim:
    quote = "The transitions between exact and approximate solutions ... are smooth (sections 6.1 and 7)."
    ev: list[str] = []
    wins = 0
    count = 0
    for sc in ("wrist", "elbow", "limit", "wander"):
        row = table.get(sc)
        if not row or ours not in row:
            continue
        m = row[ours]
        order = sorted(row.values(), key=lambda x: x.peak_accel_max)
        rank = [x.scheme for x in order].index(ours) + 1
        u = row.get("Undamped")
        count += 1
        wins += u is not None and m.peak_accel_max <= u.peak_accel_max
        ev.append(
            f"{sc}: peak joint acceleration {m.peak_accel_max:.3g} rad/s^2 (rank {rank} of {len(order)}; "
            f"Undamped {u.peak_accel_max if u else float('nan'):.3g}, smoothest {order[0].scheme} "
            f"{order[0].peak_accel_max:.3g})."
        )
    if not count:
        return Claim("smooth", quote, "not run", ("no scenario with transitions was run",))
    verdict: Verdict = "holds" if wins == count else "partly" if wins else "fails"
    return Claim("smooth", quote, verdict, tuple(ev))


_LEAVE_TIME = 0.1  # [s] the time in which a joint must leave its limit once the command asks it to


def _claim_limit(table: Table, ours: str) -> Claim:
    quote = (
        "Operation near joint limits results in approximate solutions that do not use the limited joint; "
        "a small w_q0l allows the joint to move away from the limit (no sticking) (sections 6.3 and 7)."
    )
    m, u = _get(table, "limit", ours), _get(table, "limit", "Undamped")
    if m is None:
        return Claim("limit", quote, "not run", ("the limit scenario was not run",))
    slows = u is None or (m.limit_arrival_speed or 0.0) < 0.5 * (u.limit_arrival_speed or 0.0)
    ev = [
        f"limit: no violation in {m.steps} steps ({m.limit_violations}); when the command comes back within "
        f"the range the joint leaves its limit after {m.limit_leave_delay:.3g} s and sits at its limit for "
        f"{m.limit_stuck_time:.3g} s while the command asks it to leave.",
        f"It reaches its limit at {m.limit_arrival_speed:.3g} rad/s (within 0.5 deg; Undamped "
        f"{u.limit_arrival_speed if u else float('nan'):.3g} rad/s) and the safety layer clipped it in "
        f"{m.limit_clamped_steps} steps: "
        + (
            "the ramp slows the joint down before its limit."
            if slows
            else "the ramp slows the joint only near the end of its region."
        ),
    ]
    if u is not None and m.unreachable_weighted_mean is not None and u.unreachable_weighted_mean is not None:
        ev.append(
            f"While the command is beyond the limit the other joints take over: mean weighted task error "
            f"{m.unreachable_weighted_mean:.3g} ({ours}) against {u.unreachable_weighted_mean:.3g} for "
            "Undamped, whose exact step is clipped in joint space."
        )
    # No sticking: the joint leaves within 0.1 s. Sitting at the limit for a cycle or two while the
    # command already asks it to leave is the acceleration limit's start from rest, not sticking.
    ok = (
        m.limit_violations == 0
        and (m.limit_stuck_time or 0.0) < _LEAVE_TIME
        and (m.limit_leave_delay or 0.0) < _LEAVE_TIME
    )
    verdict: Verdict = "holds" if ok and slows else "partly" if ok else "fails"
    return Claim("limit", quote, verdict, tuple(ev))


def _claim_unreachable(table: Table, ours: str) -> Claim:
    quote = (
        "A well behaved slave manipulator ... even when unreachable configurations are commanded; the "
        "solutions are smooth and stable (abstract, section 7)."
    )
    m = _get(table, "unreachable", ours)
    if m is None:
        return Claim("unreachable", quote, "not run", ("the unreachable scenario was not run",))
    ev = [
        f"unreachable: joint speeds at the end of the hold {m.settle_speed:.2g} rad/s with "
        f"{m.settle_reversals} velocity reversals (settles, no oscillation); {m.limit_violations} limit "
        "violations."
    ]
    if m.recovered:
        ev.append(
            "After the command comes back within reach the arm tracks again (0.1 mm, 0.1 mrad) after "
            f"{m.recovery_time:.3g} s."
        )
    else:
        ev.append(
            f"Against the claim: after the command comes back within reach {ours} does not recover "
            f"before the script ends (error {_mm(m.final_pos_error)} at the end)."
        )
    recovered = [s for s, x in table["unreachable"].items() if x.recovered]
    ev.append("Schemes that recovered: " + (", ".join(recovered) or "none") + ".")
    settles = (m.settle_speed or 0.0) < 0.01 and (m.settle_reversals or 0) == 0 and m.limit_violations == 0
    verdict: Verdict = "holds" if settles and m.recovered else "partly" if settles else "fails"
    return Claim("unreachable", quote, verdict, tuple(ev))


def _claim_realtime(table: Table, ours: str) -> Claim:
    quote = "The controller ... runs on a 33 MHz 486 PC/AT at about 300 Hz (section 7)."
    rows = [row[ours] for row in table.values() if ours in row]
    if not rows:
        return Claim("realtime", quote, "not run", ("nothing was run",))
    p99 = max(x.compute_us_p99 for x in rows)
    worst = max(x.compute_us_max for x in rows)
    ev = [
        f"{ours}: step compute time p99 {p99:.3g} us, worst {worst:.3g} us over every scenario, against a "
        f"{_REAL_TIME_US:.0f} us cycle at 300 Hz (Python call included)."
    ]
    verdict: Verdict = "holds" if p99 < _REAL_TIME_US else "fails"
    return Claim("realtime", quote, verdict, tuple(ev))


def _claim_safety(table: Table, ours: str) -> Claim:
    quote = "Joint rates kept within safe bounds; physically realizable solutions (section 6.1)."
    rows = [x for row in table.values() for x in row.values()]
    bad = [f"{x.scheme}/{x.scenario}" for x in rows if x.limit_violations or x.nonfinite]
    over = [f"{x.scheme}/{x.scenario}" for x in rows if x.speed_ratio > 1.0 + 1e-9]
    ev = [
        f"{len(rows)} runs: {len(bad)} with a limit violation or a NaN ({', '.join(bad) or 'none'}); applied "
        f"joint speeds above their limits in {len(over)} ({', '.join(over) or 'none'}). This is the "
        "controller's safety layer, shared by every scheme."
    ]
    return Claim("safety", quote, "holds" if not bad and not over else "fails", tuple(ev))


def evaluate_claims(table: Table, ours: str = "Paper") -> list[Claim]:
    """Every claim with its verdict and evidence, from the metrics of all runs.

    Args:
        table: scenario name -> scheme name -> :class:`Metrics`.
        ours: The scheme that stands for the paper's method.
    """
    return [
        _claim_exact(table, ours),
        _claim_rates(table, ours),
        _claim_task(table, ours),
        _claim_smooth(table, ours),
        _claim_limit(table, ours),
        _claim_unreachable(table, ours),
        _claim_realtime(table, ours),
        _claim_safety(table, ours),
    ]


def where_others_win(table: Table, ours: str = "Paper", margin: float = 0.8) -> list[str]:
    """Figures in which another scheme does clearly better than ours (by the factor ``margin``).

    Compared per scenario: the requested speed ratio, the peak acceleration, the largest reachable
    position and rotation errors, and the exact fraction of the free steps.
    """
    out: list[str] = []
    lower_better = (
        ("speed_ratio_requested", "requested speed / limit", lambda x: f"{x:.3g}"),
        ("peak_accel_max", "peak acceleration [rad/s^2]", lambda x: f"{x:.3g}"),
        ("reachable_pos_max", "largest reachable position error", _mm),
        ("reachable_rot_max", "largest reachable rotation error", _deg),
    )
    for sc, row in table.items():
        m = row.get(ours)
        if m is None:
            continue
        for key, label, fmt in lower_better:
            mine = getattr(m, key)
            better = [x for x in row.values() if x.scheme != ours and getattr(x, key) < margin * mine]
            if better:
                best = min(better, key=lambda x: getattr(x, key))
                names = ", ".join(x.scheme for x in better)
                out.append(
                    f"{sc}: {label}: {names} beat {ours} ({fmt(mine)}); best {best.scheme} "
                    f"{fmt(getattr(best, key))}."
                )
        mine_exact = m.exact_fraction_free
        if mine_exact is not None:
            better = [
                x
                for x in row.values()
                if x.scheme != ours and (x.exact_fraction_free or 0.0) > mine_exact + 0.02
            ]
            if better:
                names = ", ".join(f"{x.scheme} {100 * (x.exact_fraction_free or 0.0):.0f}%" for x in better)
                out.append(
                    f"{sc}: exact steps away from singularities: {names} against {ours}'s "
                    f"{100 * mine_exact:.0f}%."
                )
    return out
