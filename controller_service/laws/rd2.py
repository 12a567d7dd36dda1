"""The RD2 family (controller_service.aerial) registered as laws like any other (docs/laws.md).

Their options are the ``controller.*`` fields of the scenario (ControllerParams), served by the
service's RD2 parameter table; ``PARAMS`` here is empty, so ``controller.law_params`` must be too.
"""
from __future__ import annotations

from dataclasses import replace

from ..aerial import AerialManipulatorLaw
from .base import LawSetup


class _RD2Family(AerialManipulatorLaw):
    LAW = "rd2"
    PARAMS: tuple = ()
    DEFAULTS: dict = {}

    def __init__(self, options, setup: LawSetup):
        if options:
            raise ValueError(f"law {self.LAW!r} takes its options from controller.* (ControllerParams), "
                             f"not controller.law_params: got {', '.join(sorted(options))}")
        super().__init__(replace(setup.controller, law=self.LAW), setup.plant)


class RD2Law(_RD2Family):
    """RD2 (paper Eq 60-61) with the update of ControllerParams."""
    LAW = "rd2"


class AdaptivePIDLaw(_RD2Family):
    """RD2 with c_w = 0 (paper Fig 6)."""
    LAW = "adaptive_pid"


class PDLaw(_RD2Family):
    """The model-based PD of Eq 10 with RD2's gains at c_w = 0, no integral, no adaptation."""
    LAW = "pd"
