"""The rule of a task mask, shared by the controller and the teleoperation protocol.

A task mask is six row weights, the position rows first: 0 leaves a row free, a positive weight
multiplies the row's task weight. A non-zero weight lies in :data:`MASK_RANGE`: relative weights
beyond it are lost in the solves' rounding (their squares over- or underflow against the others').
"""

from __future__ import annotations

import math
from collections.abc import Iterable

__all__ = ["MASK_RANGE", "mask_is_valid"]

MASK_RANGE = (1e-6, 1e6)
"""The least and the largest non-zero weight of a task mask."""


def mask_is_valid(weights: Iterable[float]) -> bool:
    """Whether ``weights`` are six numbers, each 0 or within :data:`MASK_RANGE`, one of them > 0."""
    lo, hi = MASK_RANGE
    count = 0
    positive = False
    for w in weights:
        count += 1
        if not (w == 0.0 or (math.isfinite(w) and lo <= w <= hi)):
            return False
        positive = positive or w > 0.0
    return count == 6 and positive
