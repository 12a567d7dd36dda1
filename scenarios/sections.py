"""The other sections of a scenario (timing, disturbance, link, failsafe, metrics, output) and the Scenario itself."""
from __future__ import annotations
import math
from pathlib import Path
from typing import Annotated, Literal, Optional
from pydantic import Field, PrivateAttr, ValidationInfo, field_validator
from interfaces.contract import DISTURBANCE_NAMES, STATE_NAMES

from .fields import DisturbanceChannel, MAX_STEPS, NonNegFloat, PROJECT_ROOT, PositiveFloat, RECORD_BYTES_PER_STEP, Seed, _PLANT_STEP_S, _Strict, _check
from .plant_config import PlantConfig
from .controller_config import ControllerConfig


class TimingConfig(_Strict):
    """How the orchestrator paces plant and controller."""

    mode: Literal["lockstep", "realtime"] = Field("lockstep", description=(
        "lockstep: each control period waits for the controller's reply (deterministic). "
        "realtime: the plant advances on the wall clock and late replies are late."))
    timeout_s: PositiveFloat = Field(0.5, description="Lockstep: wall-clock wait for one reply (s).")
    silence_periods: Annotated[int, Field(ge=1)] = Field(10, description=(
        "The controller is declared dead after this many control periods without a reply; "
        "then failsafe.action applies."))


class HarmonicAmplitudes(_Strict):
    """Per-group amplitudes of the harmonic disturbance (spec 2.5)."""

    w_1f: float = Field(1.0, description="World force at the UAV COM (N) [paper: 1].")
    w_1tau: float = Field(0.5, description="UAV body torque (N m) [paper: 0.5].")
    w_2tau: float = Field(0.05, description="Joint torques (N m) [paper: 0.05].")


class HarmonicConfig(_Strict):
    """w_g(t) = scale * amplitude_g * s(t) * 1_3 with s(t) = sum_i sin(omega_i t) (spec 2.5)."""

    enabled: bool = Field(True, description="Apply the harmonic disturbance [paper: on in the disturbed runs].")
    scale: NonNegFloat = Field(1.0, description="Common multiplier on all amplitudes [choice].")
    amplitudes: HarmonicAmplitudes = Field(default_factory=HarmonicAmplitudes, description="Per-group amplitudes.")
    frequencies_rad_s: list[PositiveFloat] = Field([5.0, 7.5, 10.0], min_length=1, max_length=64, description=(
        "Frequencies omega_i of s(t) (rad/s) [paper: 5, 7.5, 10]."))


class StepConfig(_Strict):
    """A step (or pulse) added to one disturbance channel."""

    channel: DisturbanceChannel = Field(description="A DISTURBANCE_NAMES entry, e.g. w_1f_x.")
    t_s: NonNegFloat = Field(description="Start time (s); the value is added for t >= t_s.")
    value: float = Field(description="Added value (channel unit: N or N m).")
    duration_s: Optional[PositiveFloat] = Field(None, description="If given, the step ends at t_s + duration_s (a pulse).")


class NoiseConfig(_Strict):
    """Zero-mean Gaussian noise on one disturbance channel, held over each control period."""

    channel: DisturbanceChannel = Field(description="A DISTURBANCE_NAMES entry.")
    std: NonNegFloat = Field(description="Standard deviation (channel unit).")
    seed: Optional[Seed] = Field(None, description="Noise seed; absent: the scenario seed.")


class DisturbanceConfig(_Strict):
    """The disturbance w fed to the plant's inputs (DISTURBANCE_NAMES order)."""

    harmonic: HarmonicConfig = Field(default_factory=HarmonicConfig, description="Spec 2.5 harmonic set.")
    steps: list[StepConfig] = Field([], max_length=1000, description="Steps/pulses, summed per channel (at most 1000).")
    noise: list[NoiseConfig] = Field([], max_length=len(DISTURBANCE_NAMES), description=(
        "Gaussian noise, at most one entry per channel."))

    @field_validator("noise")
    @classmethod
    def _one_noise_per_channel(cls, v: list[NoiseConfig]) -> list[NoiseConfig]:
        seen: set[str] = set()
        for i, n in enumerate(v):
            if n.channel in seen:
                raise _check("channel {ch} has more than one noise entry", at=(i, "channel"), ch=n.channel)
            seen.add(n.channel)
        return v


class LinkConfig(_Strict):
    """Faults of the MAVLink link between orchestrator and controller (scenarios.linkfaults)."""

    loss: Annotated[float, Field(ge=0, le=1)] = Field(0.0, description="Probability that a message is dropped.")
    delay_s: NonNegFloat = Field(0.0, description="Fixed delay added to every message (s).")
    delay_periods: Annotated[int, Field(ge=0)] = Field(0, description="Fixed delay in whole control periods (added to delay_s).")
    jitter_s: NonNegFloat = Field(0.0, description="Extra delay drawn uniformly from [0, jitter_s) per message (s).")
    duplicate: Annotated[float, Field(ge=0, le=1)] = Field(0.0, description="Probability that a delivered message arrives twice.")
    directions: list[Literal["outgoing", "incoming"]] = Field(["outgoing", "incoming"], min_length=1, description=(
        "Which directions the faults apply to, seen from the orchestrator: outgoing = state to "
        "the controller, incoming = commands from it."))
    seed: Optional[Seed] = Field(None, description="Fault seed; absent: the scenario seed.")
    signing: Literal["on", "off"] = Field("on", description=(
        "MAVLink 2 signing of the link: on (default) signs a spawned controller's link with a fresh "
        "per-run key (or controller.signing_key when given); off: unsigned, for ground-station tooling. "
        "An unsigned loopback link is open to every local process (docs/hil.md)."))

    @field_validator("directions")
    @classmethod
    def _unique_directions(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise _check("directions lists a direction twice: {v}", v=v)
        return v


class FailsafeConfig(_Strict):
    """What the orchestrator feeds the plant once the controller is declared dead."""

    action: Literal["hold", "zero_torque_hover"] = Field("hold", description=(
        "hold: keep applying the last command received. zero_torque_hover: every rotor at "
        "(total mass * gravity / 4) of the true plant, joint torques zero."))


class MetricsConfig(_Strict):
    """Where the steady-state metrics (RMS, max) start."""

    steady_state_start_s: Optional[NonNegFloat] = Field(None, description=(
        "Start of the steady-state window (s); absent: half the duration."))


class OutputConfig(_Strict):
    """What a run writes besides its log."""

    plots: bool = Field(True, description="Write the standard plots.")
    csv_decimation: Annotated[int, Field(ge=1)] = Field(1, description="Write every n-th control period to the CSV.")


# ----------------------------------------------------------------------------------------------
# scenario
# ----------------------------------------------------------------------------------------------
class Scenario(_Strict):
    """One run of the testbed. See docs/scenarios.md."""

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.+=,-]*$", max_length=128, description=(
        "Identifier of the run (used in run directory names)."))
    description: str = Field("", description="Free text.")
    duration_s: PositiveFloat = Field(description="Simulated time (s).")
    seed: Seed = Field(0, description="Master seed: default for the noise and link-fault seeds.")
    plant: PlantConfig = Field(default_factory=PlantConfig, description="The true plant (spec 2).")
    controller: ControllerConfig = Field(default_factory=ControllerConfig, description="The controller (spec 3).")
    timing: TimingConfig = Field(default_factory=TimingConfig, description="Pacing.")
    disturbance: DisturbanceConfig = Field(default_factory=DisturbanceConfig, description="Disturbance inputs (spec 2.5).")
    link: LinkConfig = Field(default_factory=LinkConfig, description="Link faults.")
    failsafe: FailsafeConfig = Field(default_factory=FailsafeConfig, description="Dead-controller behaviour.")
    metrics: MetricsConfig = Field(default_factory=MetricsConfig, description="Steady-state window.")
    output: OutputConfig = Field(default_factory=OutputConfig, description="Outputs.")

    @field_validator("link")
    @classmethod
    def _signing_off_has_no_key(cls, v: LinkConfig, info: ValidationInfo) -> LinkConfig:
        ctrl = info.data.get("controller")
        if v.signing == "off" and ctrl is not None and ctrl.signing_key:
            raise _check("signing is off but controller.signing_key is set: remove one of them", at=("signing",))
        return v

    @field_validator("controller")
    @classmethod
    def _run_length(cls, v: ControllerConfig, info: ValidationInfo) -> ControllerConfig:
        """duration_s x rate_hz: at least one control period, at most MAX_STEPS (checked before
        anything is allocated: a run keeps a record of ~763 B per period)."""
        d = info.data.get("duration_s")
        if d is None:
            return v
        n = math.floor(d * v.rate_hz + 1e-6)
        if n < 1:
            raise _check("duration_s ({d} s) x rate_hz ({r} Hz) is {n} control periods: a run needs at least one "
                         "(duration_s >= {h:g} s)", at=("rate_hz",), d=d, r=v.rate_hz, n=n, h=1.0 / v.rate_hz)
        if n > MAX_STEPS:
            raise _check("duration_s ({d} s) x rate_hz ({r} Hz) is {n} control periods, more than the {m} a run may "
                         "have (about {gb:.1f} GB of run record); shorten the run", at=("rate_hz",), d=d,
                         r=v.rate_hz, n=n, m=MAX_STEPS, gb=MAX_STEPS * RECORD_BYTES_PER_STEP / 1e9)
        return v

    @field_validator("metrics")
    @classmethod
    def _window_inside_run(cls, v: MetricsConfig, info: ValidationInfo) -> MetricsConfig:
        d = info.data.get("duration_s")
        if d is not None and v.steady_state_start_s is not None and not v.steady_state_start_s < d:
            raise _check("steady_state_start_s ({s}) must be below duration_s ({d})",
                         at=("steady_state_start_s",), s=v.steady_state_start_s, d=d)
        return v

    _source_dir: Optional[str] = PrivateAttr(default=None)   # folder of the file it was loaded from

    def fmu_path(self) -> Path:
        """``plant.fmu`` resolved: an absolute path as given; a relative one beside the scenario file
        when a file is there, else in the project root (where ``mrs fmu build`` puts the default)."""
        p = Path(self.plant.fmu).expanduser()
        if p.is_absolute():
            return p
        if self._source_dir is not None and (Path(self._source_dir) / p).is_file():
            return Path(self._source_dir) / p
        return PROJECT_ROOT / p

    @property
    def steady_state_start_s(self) -> float:
        """Resolved start of the metrics window (s)."""
        s = self.metrics.steady_state_start_s
        return 0.5 * self.duration_s if s is None else s

    @property
    def n_steps(self) -> int:
        """Number of control periods in the run."""
        return int(math.floor(self.duration_s * self.controller.rate_hz + 1e-6))

    def noise_seed(self, noise: NoiseConfig) -> int:
        return self.seed if noise.seed is None else noise.seed

    def link_seed(self) -> int:
        return self.seed if self.link.seed is None else self.link.seed

    def warnings(self) -> list[str]:
        """Soft problems: legal but probably not meant (key path: message)."""
        out: list[str] = []
        c = self.controller
        if c.c1 < 2:
            out.append(f"controller.c1: {c.c1} < 2: Theorem 3.1 asks c1 > 2 (Table 2 uses 2)")
        ratio = (1.0 / c.rate_hz) / _PLANT_STEP_S
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            out.append(f"controller.rate_hz: the control period {1.0 / c.rate_hz:g} s is not a whole "
                       f"number of the default plant step {_PLANT_STEP_S:g} s")
        if c.law == "pd" and c.adaptation != "off":
            out.append("controller.adaptation: ignored by law 'pd'")
        for i, st in enumerate(self.disturbance.steps):
            if st.t_s >= self.duration_s:
                out.append(f"disturbance.steps.{i}.t_s: {st.t_s} s is after the end of the run")
        x0 = dict(zip(STATE_NAMES, self.plant.initial_state_vector()))
        if any(abs(x0[f"rho1_{a}"] - x0[f"rho2_{a}"]) > 1e-9 for a in "xyz") or any(
                abs(x0[f"xi1_{a}"] - x0[f"xi2_{a}"]) > 1e-9 for a in "wxyz"):
            out.append("plant.initial_state: x(0) violates the fixture constraint (rho1 = rho2, xi1 = xi2, Eq 69)")
        if self.timing.mode == "lockstep" and (self.link.delay_s or self.link.delay_periods or self.link.jitter_s):
            out.append("link: delays in lockstep mode lengthen each period's wait; check timing.timeout_s")
        return out
