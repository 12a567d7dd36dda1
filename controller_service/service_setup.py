"""What the controller service starts from: its options (ServiceOptions), its counters
(ServiceCounters) and the parameters file ``mrs controller serve --params FILE`` reads."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Union

from dynamics.modules import PlantParams
from interfaces.controller_params import ControllerParams, params_from_scenario
from interfaces.protocol import CONTROLLER_COMPONENT_ID, CONTROLLER_SYSTEM_ID, GCS_SYSTEM_ID, PLANT_SYSTEM_ID

from .protocol_handlers import ServiceError

#: Systems whose frames the service accepts by default: the plant and a ground station.
DEFAULT_ACCEPT_SYSTEMS = frozenset({PLANT_SYSTEM_ID, GCS_SYSTEM_ID})


def load_params_file(path: Union[str, Path]) -> tuple[ControllerParams, PlantParams]:
    """ControllerParams and PlantParams from a scenario YAML or a JSON file.

    JSON: ``{"controller": {ControllerParams names}, "plant": {PlantParams names}}`` (as
    :func:`write_params_file` writes) or a flat mapping of ControllerParams names. YAML: a scenario
    file (its ``controller`` section via :func:`params_from_scenario`, its ``plant.parameters``).
    """
    path = Path(path)
    if path.suffix.lower() in (".yaml", ".yml"):
        from scenarios.schema import load_scenario

        scn = load_scenario(path)
        return params_from_scenario(scn.controller), PlantParams.from_dict(scn.plant.parameter_values())
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ServiceError(f"params file {path}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise ServiceError(f"params file {path}: not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ServiceError(f"params file {path}: expected a JSON object")
    if "controller" in data or "plant" in data:
        ctrl, plant = data.get("controller") or {}, data.get("plant") or {}
    else:
        ctrl, plant = data, {}
    try:
        return ControllerParams.from_dict(ctrl), PlantParams.from_dict(plant)
    except (TypeError, ValueError) as exc:
        raise ServiceError(f"params file {path}: {exc}") from None


@dataclass(frozen=True)
class ServiceOptions:
    """How the service listens and behaves.

    listen: (host, port), port 0 picks a free one. allow_remote: permit a non-loopback address.
    signing_key_file: MAVLink 2 signing (unsigned, wrongly signed, replayed frames rejected and
    counted; a key file readable by group/others is refused). paced: own schedule at rate_hz
    instead of answering each state at once. armed: start armed (else an ARM command is needed;
    disarmed, the service answers with thrust_min and zero torques and does not step the law).
    accept_systems: source system ids accepted. spin_s: the longest busy-poll before sleeping in select, taken only while the CPU is uncontested (interfaces/spin.py).
    tlog: write every frame sent and accepted to this .tlog file.
    """

    listen: tuple[str, int] = ("127.0.0.1", 0)
    allow_remote: bool = False
    signing_key_file: Optional[str] = None
    paced: bool = False
    armed: bool = False
    system_id: int = CONTROLLER_SYSTEM_ID
    component_id: int = CONTROLLER_COMPONENT_ID
    accept_systems: Optional[frozenset] = DEFAULT_ACCEPT_SYSTEMS
    heartbeat_hz: float = 1.0
    spin_s: float = 0.001
    tlog: Optional[str] = None


@dataclass
class ServiceCounters:
    """What the service did (the link's own counters are reported beside these)."""

    states: int = 0              # complete states received (both halves)
    commands: int = 0            # ACTUATOR_COMMAND sent (including repeats)
    law_steps: int = 0
    repeated_states: int = 0     # a state of the step already answered: cached reply sent again
    stale_states: int = 0        # older than the last answered step: dropped
    skipped_states: int = 0      # paced: superseded by a newer state before the tick
    new_runs: int = 0            # step 0 after a later step while disarmed: state reset
    jumped_states: int = 0       # a step beyond the window after the last one (or the first of a run): rejected
    foreign_states: int = 0      # armed: a state half from another address than the session's plant: dropped
    busy_refusals: int = 0       # reset / arm / PARAM_SET from a peer other than the session's owner
    nonfinite_states: int = 0
    law_errors: int = 0
    failsafe_commands: int = 0
    disarmed_commands: int = 0
    params_sent: int = 0
    params_set: int = 0
    params_rejected: int = 0
    command_long: int = 0
    command_unsupported: int = 0
    not_for_us: int = 0          # PARAM / COMMAND_LONG addressed to another system/component
    handler_errors: int = 0      # exceptions caught at the message boundary (the message is ignored)
    commands_denied: int = 0     # COMMAND_LONG refused (bad parameters, structural while armed, busy)
    heartbeats: int = 0
    timesync: int = 0
    ticks: int = 0               # paced: schedule ticks
    late_ticks: int = 0          # paced: a tick started > 1 ms late


def aerial_nominal_mass(p: PlantParams) -> float:
    """UAV and arm without the unknown mass and payload (kg): the failsafe hover of a law without m_nominal."""
    return p.m_uav + p.m_mount + p.m_link1 + p.m_link2 + p.m_link3


def parse_listen(text: str) -> tuple[str, int]:
    """``udp:HOST:PORT`` / ``udpin:HOST:PORT`` / ``HOST:PORT`` -> (host, port)."""
    s = text.strip()
    for prefix in ("udpin:", "udp:"):
        if s.startswith(prefix):
            s = s[len(prefix):]
            break
    else:
        if s.count(":") != 1:
            raise ServiceError(f"--listen {text!r}: expected udp:HOST:PORT (e.g. udp:127.0.0.1:14560)")
    host, sep, port = s.rpartition(":")
    if not sep or not host:
        raise ServiceError(f"--listen {text!r}: expected udp:HOST:PORT (e.g. udp:127.0.0.1:14560)")
    try:
        p = int(port)
    except ValueError:
        raise ServiceError(f"--listen {text!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise ServiceError(f"--listen {text!r}: port {p} is not in 0..65535")
    return host, p
