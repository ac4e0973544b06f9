"""The teleoperation slave: commanded poses in, safe joint commands out (:class:`Controller`)."""

from robustik.controller.core import (
    ACCEL_LIMITED,
    DEFAULT_ACCELERATION_TIME,
    DEFAULT_MAX_SPEED,
    HELD,
    LIMIT_CLAMPED,
    RECOVERING,
    SOLVER_FLOOR,
    SPEED_LIMITED,
    STUCK,
    TASK_BOUNDED,
    Controller,
    ControllerState,
    StepRecord,
)
from robustik.controller.redundancy import Foresight, LimitBarrier, MidRange, Posture

__all__ = [
    "ACCEL_LIMITED",
    "DEFAULT_ACCELERATION_TIME",
    "DEFAULT_MAX_SPEED",
    "HELD",
    "LIMIT_CLAMPED",
    "RECOVERING",
    "SOLVER_FLOOR",
    "SPEED_LIMITED",
    "STUCK",
    "TASK_BOUNDED",
    "Controller",
    "ControllerState",
    "Foresight",
    "LimitBarrier",
    "MidRange",
    "Posture",
    "StepRecord",
]
