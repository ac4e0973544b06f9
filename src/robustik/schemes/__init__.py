"""Damping and joint-weight schemes: the paper's (22)-(30), the classic (19)-(21), and baselines.

A scheme sets the damping and the joint weights of each control step; the controller calls
``scheme.update(q, J, dx, dq_prev, error=e) -> (damping, wq)`` once per step and solves with the scheme's task
weights ``scheme.wx``. See :class:`Scheme` for the common shape.
"""

from robustik.schemes.base import Scheme, default_task_weights
from robustik.schemes.classic import (
    ChanLawrence,
    Constant,
    Mayorga,
    NakamuraHanafusa,
    Undamped,
    manipulability,
)
from robustik.schemes.equations import combine_into, limit_ramps_into, singular_region_into
from robustik.schemes.kernel import scheme_update_into
from robustik.schemes.paper import Paper, paper_update_into
from robustik.schemes.regions import TIP, AxisAngle, PlaneDistance, SingularityRegion, region_distances
from robustik.schemes.singular_values import SingularValues, singular_values_update_into

__all__ = [
    "TIP",
    "AxisAngle",
    "ChanLawrence",
    "Constant",
    "Mayorga",
    "NakamuraHanafusa",
    "Paper",
    "PlaneDistance",
    "Scheme",
    "SingularValues",
    "SingularityRegion",
    "Undamped",
    "combine_into",
    "default_task_weights",
    "limit_ramps_into",
    "manipulability",
    "paper_update_into",
    "region_distances",
    "scheme_update_into",
    "singular_region_into",
    "singular_values_update_into",
]
