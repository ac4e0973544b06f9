"""robustik: robust inverse kinematics by weighted damped least squares with dynamic weighting."""

from __future__ import annotations

from robustik import _kernel_cache
from robustik.controller import Controller, StepRecord
from robustik.errors import (
    InvalidInput,
    InvalidParameter,
    MJCFError,
    ModelError,
    RobustikError,
    SolverError,
    UnknownLinkError,
    URDFError,
)
from robustik.ik import IKBatchResult, IKResult, ik, ik_batch
from robustik.model import Joint, Robot
from robustik.schemes import (
    ChanLawrence,
    Constant,
    Mayorga,
    NakamuraHanafusa,
    Paper,
    Scheme,
    SingularityRegion,
    SingularValues,
    Undamped,
)
from robustik.wdls import WdlsInfo, ldl_measures, wdls, wdls_info

# Before anything is compiled (kernels are compiled, or loaded from the cache, at their first call;
# importing the package calls none): see the module.
_kernel_cache.refresh()

__version__ = "0.1.0"

__all__ = [
    "ChanLawrence",
    "Constant",
    "Controller",
    "IKBatchResult",
    "IKResult",
    "InvalidInput",
    "InvalidParameter",
    "Joint",
    "MJCFError",
    "Mayorga",
    "ModelError",
    "NakamuraHanafusa",
    "Paper",
    "Robot",
    "RobustikError",
    "Scheme",
    "SingularValues",
    "SingularityRegion",
    "SolverError",
    "StepRecord",
    "URDFError",
    "Undamped",
    "UnknownLinkError",
    "WdlsInfo",
    "__version__",
    "ik",
    "ik_batch",
    "ldl_measures",
    "wdls",
    "wdls_info",
]
