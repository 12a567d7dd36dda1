"""The disturbance input w(t) of a scenario: pure and deterministic.

``Disturbance(config).at(t)`` returns the 9 disturbance inputs in ``DISTURBANCE_NAMES`` order
(``[w_1f (world force at the UAV COM, N, 3), w_1tau (UAV body torque, N m, 3),
w_2tau (joint torques, N m, 3)]``), the sum of

- the harmonic set of spec 2.5 / paper Sec. 4.1: ``s(t) = sin(5t) + sin(7.5t) + sin(10t)``,
  ``w_1f = s 1_3``, ``w_1tau = 0.5 s 1_3``, ``w_2tau = 0.05 s 1_3`` (times ``scale``; the
  amplitudes and frequencies are configurable);
- steps / pulses: ``value`` added on ``channel`` for ``t_s <= t`` (``< t_s + duration_s``);
- zero-mean Gaussian noise, held over each control period: the sample for control step ``k``
  of channel ``c`` is a pure function of ``(seed, c, k)`` (counter-based, via BLAKE2b and
  Box-Muller), so it does not depend on call order, on how often ``at`` is called, or on the
  numpy version.
"""
from __future__ import annotations

import hashlib
import math
import struct
from typing import Optional, Sequence

import numpy as np

from interfaces.contract import DISTURBANCE_NAMES

from scenarios.schema import DisturbanceConfig

__all__ = ["Disturbance", "harmonic_sum", "counter_uniforms", "counter_normal", "GROUPS"]

#: Channel indices of each disturbance group, from the contract names.
GROUPS: dict[str, tuple[int, ...]] = {
    g: tuple(i for i, n in enumerate(DISTURBANCE_NAMES) if n.startswith(g + "_"))
    for g in ("w_1f", "w_1tau", "w_2tau")
}
assert sum(len(v) for v in GROUPS.values()) == len(DISTURBANCE_NAMES) == 9

_TAG_NOISE = 0x6E6F697365  # "noise": separates this stream from the link-fault stream
_TWO_PI = 2.0 * math.pi
_STEP_EPS = 1e-6  # t * rate within this of an integer counts as that step (float rounding)


def counter_uniforms(*key: int, n: int = 2) -> list[float]:
    """``n`` (<= 8) independent uniforms in (0, 1], a pure function of the integer ``key``.

    Counter-based: BLAKE2b of the packed key, 53 bits per uniform. The same key always gives the
    same numbers on any machine and any numpy version.
    """
    if not 1 <= n <= 8:
        raise ValueError(f"counter_uniforms: n must be in 1..8, got {n}")
    digest = hashlib.blake2b(struct.pack(f"<{len(key)}q", *key), digest_size=8 * n).digest()
    return [((w >> 11) + 1) * 2.0**-53 for w in struct.unpack(f"<{n}Q", digest)]


def counter_normal(*key: int) -> float:
    """One standard normal sample, a pure function of ``key`` (Box-Muller on counter_uniforms)."""
    u1, u2 = counter_uniforms(*key, n=2)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)


def harmonic_sum(t: float, frequencies_rad_s: Sequence[float] = (5.0, 7.5, 10.0)) -> float:
    """s(t) = sum_i sin(omega_i t) (spec 2.5)."""
    return float(sum(math.sin(w * t) for w in frequencies_rad_s))


class Disturbance:
    """w(t) for one scenario (9 values, DISTURBANCE_NAMES order).

    Args:
        config: the scenario's ``disturbance`` section (None: the schema defaults, i.e. the
            spec 2.5 harmonic set).
        rate_hz: control rate; the noise is held constant over each control period 1/rate_hz.
        seed: default seed of noise entries without their own (the scenario seed).
    """

    def __init__(self, config: Optional[DisturbanceConfig] = None, *, rate_hz: float = 200.0, seed: int = 0):
        if not rate_hz > 0:
            raise ValueError(f"Disturbance: rate_hz must be > 0, got {rate_hz}")
        self.config = config if config is not None else DisturbanceConfig()
        self.rate_hz = float(rate_hz)
        h = self.config.harmonic
        gain = np.zeros(len(DISTURBANCE_NAMES))
        if h.enabled:
            for group, idx in GROUPS.items():
                gain[list(idx)] = h.scale * getattr(h.amplitudes, group)
        self._harmonic_gain = gain
        self._frequencies = tuple(h.frequencies_rad_s)
        self._steps = [(DISTURBANCE_NAMES.index(s.channel), s.t_s,
                        math.inf if s.duration_s is None else s.t_s + s.duration_s, s.value)
                       for s in self.config.steps]
        self._noise = [(DISTURBANCE_NAMES.index(n.channel), n.std, seed if n.seed is None else n.seed)
                       for n in self.config.noise]
        self._noise_cache: tuple[int, np.ndarray] | None = None

    @classmethod
    def from_scenario(cls, scenario) -> "Disturbance":
        """The disturbance of a validated :class:`scenarios.schema.Scenario`."""
        return cls(scenario.disturbance, rate_hz=scenario.controller.rate_hz, seed=scenario.seed)

    @property
    def is_zero(self) -> bool:
        """True when w(t) = 0 for every t (no harmonic, steps or noise)."""
        return (not self._harmonic_gain.any() and not any(v for *_, v in self._steps)
                and not any(std for _, std, _ in self._noise))

    def step_index(self, t: float) -> int:
        """Control step k containing time t: floor(t * rate_hz), robust to float rounding."""
        return int(math.floor(t * self.rate_hz + _STEP_EPS))

    def noise_at_step(self, k: int) -> np.ndarray:
        """The noise part of w for control step ``k`` (9 values)."""
        if self._noise_cache is not None and self._noise_cache[0] == k:
            return self._noise_cache[1].copy()
        out = np.zeros(len(DISTURBANCE_NAMES))
        for ch, std, seed in self._noise:
            if std:
                out[ch] += std * counter_normal(_TAG_NOISE, seed, ch, k)
        self._noise_cache = (k, out)
        return out.copy()

    def at(self, t: float, step: Optional[int] = None) -> np.ndarray:
        """w(t), shape (9,), DISTURBANCE_NAMES order.

        ``step`` (optional) is the control step index used for the noise; by default it is
        :meth:`step_index` of ``t``.
        """
        t = float(t)
        w = self._harmonic_gain * harmonic_sum(t, self._frequencies) if self._harmonic_gain.any() \
            else np.zeros(len(DISTURBANCE_NAMES))
        for ch, t0, t1, value in self._steps:
            if t0 <= t < t1:
                w[ch] += value
        if self._noise:
            w += self.noise_at_step(self.step_index(t) if step is None else int(step))
        return w

    def sample(self, times: Sequence[float]) -> np.ndarray:
        """w at each time, shape (len(times), 9)."""
        return np.array([self.at(t) for t in times]).reshape(len(times), len(DISTURBANCE_NAMES))
