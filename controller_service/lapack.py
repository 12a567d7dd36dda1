"""scipy's LAPACK wrappers, imported on first use.

``scipy.linalg`` costs ~0.25 s of start-up (numpy.f2py and scipy's array API layer come with it).
The orchestrator imports the law's modules to validate a scenario (``controller.law`` must load)
and never steps a law; the compiled law (rd2_kernel.c) does not call LAPACK through scipy either.
So the Python law and the design get the module from :func:`lapack` when they first need it.
"""
from __future__ import annotations

from types import ModuleType
from typing import Optional

_LAPACK: Optional[ModuleType] = None


def lapack() -> ModuleType:
    """``scipy.linalg.lapack`` (imported at the first call)."""
    global _LAPACK
    if _LAPACK is None:
        from scipy.linalg import lapack as mod

        _LAPACK = mod
    return _LAPACK
