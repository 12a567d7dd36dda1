"""Faults of the orchestrator-controller link: a pure, seeded, deterministic model.

The orchestrator asks, for each message it sends or receives, what the link does to it::

    faults = LinkFaults.from_scenario(scenario)
    drop, delay_s, copies = faults.plan(step_index, "outgoing")

``direction`` is seen from the orchestrator: ``"outgoing"`` = plant state to the controller,
``"incoming"`` = a command from the controller. The decision is a pure function of
``(seed, direction, step_index, attempt)`` (counter-based random numbers, see
:func:`scenarios.disturbances.counter_uniforms`), so it does not depend on call order and a
re-run reproduces it exactly. Per message:

- dropped with probability ``loss`` (then ``copies == 0``);
- otherwise delivered ``copies = 2`` times with probability ``duplicate`` (both copies with the
  same delay, back to back), else once;
- delayed by ``delay_s + delay_periods / rate_hz + jitter`` with jitter uniform in
  ``[0, jitter_s)``.

Directions not listed in ``config.directions`` pass unchanged.
"""
from __future__ import annotations

import math
from typing import Literal, NamedTuple, Optional

from scenarios.disturbances import counter_uniforms
from scenarios.schema import LinkConfig

__all__ = ["LinkFaults", "LinkPlan", "DIRECTIONS"]

Direction = Literal["outgoing", "incoming"]
DIRECTIONS: tuple[str, ...] = ("outgoing", "incoming")
_TAG_LINK = 0x6C696E6B  # "link"


class LinkPlan(NamedTuple):
    """What happens to one message."""

    drop: bool
    delay_s: float
    copies: int  # 0 when dropped, else 1 or 2

    def delay_periods(self, period_s: float) -> int:
        """The delay rounded up to whole control periods (for lockstep scheduling)."""
        return int(math.ceil(self.delay_s / period_s - 1e-9)) if self.delay_s > 0 else 0


_CLEAN = LinkPlan(False, 0.0, 1)


class LinkFaults:
    """Seeded link-fault model of one scenario.

    Args:
        config: the scenario's ``link`` section (None: no faults).
        rate_hz: control rate, converts ``delay_periods`` to seconds.
        seed: used when ``config.seed`` is absent (the scenario seed).
    """

    def __init__(self, config: Optional[LinkConfig] = None, *, rate_hz: float = 200.0, seed: int = 0):
        if not rate_hz > 0:
            raise ValueError(f"LinkFaults: rate_hz must be > 0, got {rate_hz}")
        self.config = config if config is not None else LinkConfig()
        self.rate_hz = float(rate_hz)
        self.seed = int(seed if self.config.seed is None else self.config.seed)
        c = self.config
        self._base_delay_s = c.delay_s + c.delay_periods / self.rate_hz
        self._directions = frozenset(c.directions)

    @classmethod
    def from_scenario(cls, scenario) -> "LinkFaults":
        """The link faults of a validated :class:`scenarios.schema.Scenario`."""
        return cls(scenario.link, rate_hz=scenario.controller.rate_hz, seed=scenario.seed)

    @property
    def active(self) -> bool:
        """False when every message passes unchanged (the orchestrator may skip the model)."""
        c = self.config
        return bool(c.loss or c.duplicate or self._base_delay_s or c.jitter_s)

    def plan(self, step_index: int, direction: Direction, attempt: int = 0) -> LinkPlan:
        """The fate of the message of control step ``step_index`` in ``direction``.

        ``attempt`` numbers re-sends of the same step's message (0 for the first), so a
        retransmission gets an independent draw.
        """
        if direction not in DIRECTIONS:
            raise ValueError(f"LinkFaults.plan: direction must be one of {DIRECTIONS}, got {direction!r}")
        if direction not in self._directions or not self.active:
            return _CLEAN
        c = self.config
        u_loss, u_dup, u_jit = counter_uniforms(_TAG_LINK, self.seed, DIRECTIONS.index(direction),
                                                int(step_index), int(attempt), n=3)
        if u_loss <= c.loss:
            return LinkPlan(True, 0.0, 0)
        copies = 2 if u_dup <= c.duplicate else 1
        delay = self._base_delay_s + c.jitter_s * (1.0 - u_jit)
        return LinkPlan(False, delay, copies)
