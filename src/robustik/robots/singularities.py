r"""Singularity regions of the built-in robots, for :class:`robustik.schemes.Paper`.

Each distance is a geometric primitive of :mod:`robustik.schemes.regions` evaluated from the joint
origins and axes of the built-in DH models (joint i's origin is DH frame i-1's origin, on its axis),
so it is independent of any tool. Joints are numbered 1-6 in the text and 0-5 in the code. The
determinant of the 6 x 6 geometric Jacobian factors into the distances, which is how each one was
found and how the tests check it:

* Puma 560: ``|det J| = a2 sin(d_wrist) d_elbow d_shoulder``,
* UR5: ``|det J| = |a2| sin(d_wrist) d_elbow d_shoulder``,

so det J vanishes exactly when one of the distances does, and each distance grows linearly (the
wrist's angle) away from its singular set.

The joint sets hold the joints whose rates grow without bound as the distance goes to 0, read off the
null motion of J at the singularity: the wrist's two rolls that counter-rotate, the arm joints that
fold the elbow, and the base joint at the shoulder. Over random configurations on each singular set
every joint of its set carries a large share of the null motion (median component above 0.3; the
tests check this). Other joints move in some of these null motions too: the wrist joints at the
elbow and shoulder singularities (they keep the orientation while the arm swings), and on the UR5
joints 2 and 3 at the wrist singularity (its four parallel axes 2, 3, 4, 6 form a planar linkage).
They are left out of the sets: the damping limits their rates, and holding them back as well would
spoil the tracking of the whole region.

Default edges: 10 degrees for the wrist's angle; for the elbow the distance that corresponds to 15
degrees of the elbow joint from the stretched arm; 0.1 m for the wrist centre's distance from the
shoulder plane (about a quarter of a link). At these edges the smallest singular value of the
weighted Jacobian ``W_x J`` is about 0.1 for the wrist and 0.15 for the elbow (medians over random
configurations on each edge), so the exact joint rates at an edge are at most about 10 and 7 times
the weighted task rate.

Why the elbow gets 15 degrees and not 10: the stretched arm is the workspace boundary, and an
operator who reaches out (or commands an unreachable pose) drives the arm onto it along its lost
direction, the radial one, at the hand's speed. The elbow rate that a radial tip speed ``v`` costs
near the stretched arm is ``|r| v / (a b sin(theta))``, with ``a``, ``b`` the two link lengths,
``|r|`` the shoulder-to-wrist distance and ``theta`` the elbow's angle from the stretched position.
At 10 degrees the elbow reaches its speed limit (pi rad/s on the UR5, the controller's 2 rad/s
fallback on the Puma 560) for a radial speed of only 0.11 m/s (UR5) and 0.075 m/s (Puma 560), below
a hand's slow reach; 15 degrees raises these speeds to 0.17 and 0.11 m/s. (The run that showed it
is in ``docs/benchmarks/recorded.md``.)
"""

from __future__ import annotations

import math

import numpy as np

from robustik.errors import InvalidParameter
from robustik.model import Robot
from robustik.schemes.regions import AxisAngle, PlaneDistance, SingularityRegion

__all__ = ["BUILTIN_REGIONS", "builtin_regions", "has_builtin_regions", "puma560_regions", "ur5_regions"]

_TEN_DEGREES = math.radians(10.0)
_FIFTEEN_DEGREES = math.radians(15.0)
# Puma 560: the forearm from joint 3's axis to the wrist centre, (a3, d4) = (0.0203, 0.4318) m.
_PUMA_FOREARM = math.hypot(0.0203, 0.4318)
# UR5: |a3| = 0.39225 m, joint 3's axis to joint 4's.
_UR5_FOREARM = 0.39225


def puma560_regions(
    wrist_edge: float = _TEN_DEGREES,  # [rad]
    elbow_edge: float = _PUMA_FOREARM * math.sin(_FIFTEEN_DEGREES),  # [m], 0.112
    shoulder_edge: float = 0.1,  # [m]
) -> tuple[SingularityRegion, ...]:
    r"""The three singularities of the Puma 560 of :func:`robustik.robots.puma560`.

    With the DH parameters a2 = 0.4318, a3 = 0.0203, d3 = 0.15005, d4 = 0.4318 m, the Jacobian's
    determinant is :math:`\det J = a_2 s_5 (d_4 c_3 + a_3 s_3)(a_2 c_2 + a_3 c_{23} - d_4 s_{23})`.

    * ``wrist`` (s5 = 0): the axes of joints 4 and 6 are parallel; the distance is the angle between
      them, :math:`\arcsin|s_5|` [rad]. Set {4, 6}: they counter-rotate without moving the tool.
    * ``elbow`` (:math:`d_4 c_3 + a_3 s_3 = 0`): the arm is stretched or folded, i.e. the axis of
      joint 2, the axis of joint 3 and the wrist centre W (the origin of joint 5, where the wrist
      axes meet) lie in one plane. The distance is that of W from the plane through the axis of
      joint 3 that contains the origin of joint 2: in the arm's plane this is W's distance from the
      line through the two parallel shoulder/elbow axes, :math:`|d_4 c_3 + a_3 s_3|` [m] (it is the
      perpendicular component of the forearm vector (a3, d4) rotated by q3; the form never
      degenerates because the two axes are a2 apart). Set {2, 3}.
    * ``shoulder`` (:math:`a_2 c_2 + a_3 c_{23} - d_4 s_{23} = 0`): with the shoulder offset d3 the
      wrist centre can never reach the axis of joint 1; the singularity is W in the plane that
      contains joint 1's axis and is parallel to joint 2's axis. That expression is exactly W's
      coordinate along the normal of that plane (the horizontal direction in the arm's plane), so
      the distance is W's distance from the plane through joint 1's axis spanned by joint 2's axis
      [m]. Rotating joint 1 then moves W only within the arm's plane, which joints 2 and 3 already
      span: the motion normal to the arm's plane is lost. Set {1}.

    Args:
        wrist_edge: Edge of the wrist region [rad].
        elbow_edge: Edge of the elbow region [m] (0.112 m: 15 degrees of q3 on the 0.432 m forearm).
        shoulder_edge: Edge of the shoulder region [m].

    Returns:
        The regions ``wrist``, ``elbow``, ``shoulder``.
    """
    return (
        SingularityRegion("wrist", AxisAngle(3, 5), wrist_edge, (3, 5)),
        SingularityRegion("elbow", PlaneDistance(point=4, joint=2, towards=1), elbow_edge, (1, 2)),
        SingularityRegion("shoulder", PlaneDistance(point=4, joint=0, axis=1), shoulder_edge, (0,)),
    )


def ur5_regions(
    wrist_edge: float = _TEN_DEGREES,  # [rad]
    elbow_edge: float = _UR5_FOREARM * math.sin(_FIFTEEN_DEGREES),  # [m], 0.102
    shoulder_edge: float = 0.1,  # [m]
) -> tuple[SingularityRegion, ...]:
    r"""The three singularities of the UR5 of :func:`robustik.robots.ur5`.

    With the DH parameters a2 = -0.425, a3 = -0.39225, d5 = 0.09465 m, the Jacobian's determinant is
    :math:`\det J = a_2 a_3 s_3 s_5 (a_2 c_2 + a_3 c_{23} + d_5 s_{234})` (the literature's
    ``- d5 s234`` belongs to the opposite sign convention of q or of d5; this sign is that of this
    model, checked numerically in the tests).

    * ``wrist`` (s5 = 0, q5 = 0 or pi): the axes of joints 4 and 6 are parallel; the distance is the
      angle between them, :math:`\arcsin|s_5|` [rad]. Set {4, 6}.
    * ``elbow`` (s3 = 0): the three parallel axes of joints 2, 3 and 4 lie in one plane (arm
      stretched or folded). The distance is that of joint 4's origin from the plane through joint
      3's axis that contains joint 2's origin, :math:`|a_3 s_3|` [m]. Set {2, 3, 4}: the three
      parallel joints form a planar 3R arm whose orientation q2 + q3 + q4 joint 4 must keep, so all
      three swing together in the null motion.
    * ``shoulder`` (:math:`a_2 c_2 + a_3 c_{23} + d_5 s_{234} = 0`): the point where the axes of
      joints 5 and 6 meet (the origin of joint 6, d5 along joint 5's axis from the wrist-1 plane)
      lies in the plane that contains joint 1's axis and is parallel to joint 2's axis. The
      expression is that point's coordinate along the plane's normal, so the distance is its
      distance from that plane [m]. Set {1}.

    Args:
        wrist_edge: Edge of the wrist region [rad].
        elbow_edge: Edge of the elbow region [m] (0.102 m: 15 degrees of q3 on the 0.392 m forearm).
        shoulder_edge: Edge of the shoulder region [m].

    Returns:
        The regions ``wrist``, ``elbow``, ``shoulder``.
    """
    return (
        SingularityRegion("wrist", AxisAngle(3, 5), wrist_edge, (3, 5)),
        SingularityRegion("elbow", PlaneDistance(point=3, joint=2, towards=1), elbow_edge, (1, 2, 3)),
        SingularityRegion("shoulder", PlaneDistance(point=5, joint=0, axis=1), shoulder_edge, (0,)),
    )


BUILTIN_REGIONS = {"puma560": puma560_regions, "ur5": ur5_regions}
"""The region functions by robot name."""


def has_builtin_regions(robot: Robot) -> bool:
    """Whether ``robot`` is a built-in arm whose regions apply: the name *and* the geometry must match.

    The regions are evaluated from the joint origins and axes, so they fit a model whose joints lie
    where the built-in's do, up to a base transform and any tool (a URDF of the same arm with the
    joint origins elsewhere on the axes does not). The check compares the region distances of
    ``robot`` with those of the built-in model at a few seeded configurations.
    """
    fn = BUILTIN_REGIONS.get(robot.name)
    if fn is None or robot.n != 6:
        return False
    from robustik import robots
    from robustik.schemes.regions import region_distances

    reference = robots.get(robot.name)
    regions = fn()
    rng = np.random.default_rng(0)
    for q in reference.random_q(rng, 5):
        mine = region_distances(robot, regions, q)
        theirs = region_distances(reference, regions, q)
        if not np.allclose(mine, theirs, rtol=0.0, atol=1e-9):
            return False
    return True


def builtin_regions(robot: Robot) -> tuple[SingularityRegion, ...]:
    """The default regions of a built-in robot (see :func:`has_builtin_regions`).

    Raises:
        InvalidParameter: a robot with no built-in regions, or a model named like a built-in whose
            joints lie elsewhere (the message suggests what to use).
    """
    if not has_builtin_regions(robot):
        known = sorted(BUILTIN_REGIONS)
        why = (
            "its joint geometry differs from the built-in model of that name"
            if robot.name in BUILTIN_REGIONS
            else f"known: {known}"
        )
        raise InvalidParameter(
            f"no built-in singularity regions for robot {robot.name!r} ({why}); "
            "pass regions=[SingularityRegion(...)], or use the SingularValues scheme"
        )
    return BUILTIN_REGIONS[robot.name]()
