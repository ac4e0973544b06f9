"""The teleoperation slave: commanded poses in, safe joint commands out (:class:`Controller`)."""

from robustik.controller.core import (
    DEFAULT_MAX_SPEED,
    HELD,
    LIMIT_CLAMPED,
    SOLVER_FLOOR,
    SPEED_LIMITED,
    TASK_BOUNDED,
    Controller,
    StepRecord,
)

__all__ = [
    "DEFAULT_MAX_SPEED",
    "HELD",
    "LIMIT_CLAMPED",
    "SOLVER_FLOOR",
    "SPEED_LIMITED",
    "TASK_BOUNDED",
    "Controller",
    "StepRecord",
]
