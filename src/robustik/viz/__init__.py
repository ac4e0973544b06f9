"""The browser console (``robustik view``) and the report's 3D replays.

The console needs the ``view`` extra (viser); the replay (:mod:`robustik.viz.replay`) is a page of
its own with nothing to install. Nothing here is imported by ``import robustik``: the modules that
need viser or trimesh import them on first use and say which extra to install when they are missing
(:func:`require`).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from robustik.errors import RobustikError

__all__ = ["MissingExtra", "require"]


class MissingExtra(RobustikError, ImportError):
    """An optional dependency is not installed; the message names the extra that brings it."""


def require(module: str, extra: str) -> ModuleType:
    """Import ``module``, or raise :class:`MissingExtra` naming ``pip install 'robustik[extra]'``.

    Args:
        module: The module to import (``"viser"``, ``"playwright.sync_api"``, ...).
        extra: The extra of robustik that installs it.

    Raises:
        MissingExtra: the module cannot be imported.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtra(
            f"{module.split('.')[0]} is not installed ({exc}); pip install 'robustik[{extra}]'"
        ) from None
