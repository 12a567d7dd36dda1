"""Errors of a co-simulation run: each says what failed and carries the exit code of ``mrs run``."""
from __future__ import annotations


class FmuMappingError(ValueError):
    """The FMU does not provide the contract (every missing or mistyped variable, at once)."""

    def __init__(self, fmu: str, problems: list[str]):
        self.fmu = fmu
        self.problems = list(problems)
        head = f"plant FMU {fmu}: {len(self.problems)} problem(s) mapping its variables onto the contract"
        super().__init__("\n".join([head] + [f"  {p}" for p in self.problems]))


class UnsupportedScenarioError(ValueError):
    """A valid scenario the HIL path cannot run (says why and what to do instead)."""


class RunError(RuntimeError):
    """A run stopped early; ``exit_code`` is what ``mrs run`` returns."""

    exit_code = 1


class ControllerLostError(RunError):
    """The controller died or went silent (exit code 3)."""

    exit_code = 3


class PlantInputError(RunError):
    """A plant input was NaN or infinite."""


class PlantStepError(RunError):
    """The FMU refused a step (fmi2Discard / error)."""
