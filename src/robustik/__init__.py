"""robustik: robust inverse kinematics by weighted damped least squares with dynamic weighting."""

from __future__ import annotations

from robustik import _kernel_cache

# numba picks a kernel's cache folder when the kernel is defined, i.e. when its module is imported:
# every module that defines kernels is imported here (see robustik._kernel_cache).
with _kernel_cache.caching():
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
