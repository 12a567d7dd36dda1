"""How the controller service presents itself to ground stations (MAVProxy, QGroundControl).

The service is the vehicle's flight controller: it computes the rotor thrusts and joint torques.
Its data path (states in, commands out) runs on component 191 (MAV_COMP_ID_ONBOARD_COMPUTER,
``MAV_TYPE_ONBOARD_CONTROLLER``), which the orchestrator addresses explicitly. Ground stations,
however, look for the vehicle's *autopilot*:

* MAVProxy sets its target from the first HEARTBEAT whose ``autopilot`` is not
  MAV_AUTOPILOT_INVALID, and keeps the parameters of component 1 for target component 0
  (``MAVProxy/mavproxy.py``, ``mav_param``); QGroundControl creates a vehicle only for a
  heartbeat of component MAV_COMP_ID_AUTOPILOT1 with a vehicle type, then asks for
  AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE) and the parameters of that component
  (MAVLink microservices: heartbeat, "Component Identification", parameter protocol).

So toward a ground-station peer (one that sent a HEARTBEAT of MAV_TYPE_GCS, or whose source
system is 255, the ground-station convention) the service also speaks as component 1
(MAV_COMP_ID_AUTOPILOT1): a HEARTBEAT of ``MAV_TYPE_QUADROTOR`` / ``MAV_AUTOPILOT_GENERIC``, and
its PARAM / COMMAND requests addressed to component 0 or 1 are answered *from* component 1. The
plant never gets that face (it is component 1 of system 1 itself on its own link); requests
addressed to 191 are answered from 191 as before.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Iterator, Optional

from interfaces.protocol import GCS_SYSTEM_ID, PLANT_COMPONENT_ID

#: The component ground stations look for: MAV_COMP_ID_AUTOPILOT1 (the plant's id on its own link).
MAV_COMP_ID_AUTOPILOT1 = PLANT_COMPONENT_ID
CMD_REQUEST_MESSAGE = 512                   # MAV_CMD_REQUEST_MESSAGE: param1 = message id
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520    # MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (older ground stations)
MSG_ID_AUTOPILOT_VERSION = 148
#: The requests that may be addressed to the autopilot face.
REQUESTS = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "COMMAND_LONG")


def is_ground_station(msg: Any, mod: Any) -> bool:
    """A frame from a ground station: a GCS heartbeat, or source system 255."""
    heartbeat = msg.get_type() == "HEARTBEAT"
    return is_ground_station_frame(msg.get_srcSystem(), msg.type if heartbeat else None, mod)


def is_ground_station_frame(sysid: int, heartbeat_type: Optional[int], mod: Any) -> bool:
    """:func:`is_ground_station` by the frame's source system and, for a HEARTBEAT, its ``type``
    (None for any other message)."""
    return is_ground_station_system(sysid) or heartbeat_type == mod.MAV_TYPE_GCS


def is_ground_station_system(sysid: int) -> bool:
    """A frame from this source system is a ground station's (any message but a HEARTBEAT, which
    also says so by its type: :func:`is_ground_station`)."""
    return sysid == GCS_SYSTEM_ID


def reply_component(msg: Any, own_component: int, from_ground_station: bool) -> int:
    """The component a reply to request ``msg`` comes from: the autopilot face for a ground
    station's request to component 0 or 1, else our own component."""
    if from_ground_station and msg.target_component in (0, MAV_COMP_ID_AUTOPILOT1):
        return MAV_COMP_ID_AUTOPILOT1
    return own_component


def addressed_to_us(msg: Any, system_id: int, own_component: int, from_ground_station: bool) -> bool:
    """Whether request ``msg`` is ours: our system (or 0) and our component, 0, or (from a ground
    station) the autopilot face."""
    comps = (0, own_component, MAV_COMP_ID_AUTOPILOT1) if from_ground_station else (0, own_component)
    return msg.target_system in (0, system_id) and msg.target_component in comps


@contextmanager
def sending_as(mav: Any, component: int) -> Iterator[None]:
    """Frames packed by ``mav`` inside the block carry source component ``component``, with that
    component's own sequence numbers (a receiver counts gaps per system and component)."""
    own, own_seq = mav.srcComponent, mav.seq
    if component == own:
        yield
        return
    seqs = mav.__dict__.setdefault("_mrs_component_seq", {})   # component -> its next sequence number
    mav.srcComponent, mav.seq = component, seqs.get(component, 0)
    try:
        yield
    finally:
        seqs[component] = mav.seq
        mav.srcComponent, mav.seq = own, own_seq


def autopilot_heartbeat(mod: Any, *, armed: bool) -> Any:
    """The autopilot face's HEARTBEAT (send it as component 1): a quadrotor with a generic
    autopilot, no custom mode (the variant is in the custom mode of component 191's heartbeat;
    a ground station would read a custom mode here as one of its own flight modes)."""
    status = mod.MAV_STATE_ACTIVE if armed else mod.MAV_STATE_STANDBY
    base_mode = mod.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    return mod.MAVLink_heartbeat_message(mod.MAV_TYPE_QUADROTOR, mod.MAV_AUTOPILOT_GENERIC, base_mode, 0, status, 3)


def autopilot_version(mod: Any, system_id: int) -> Any:
    """AUTOPILOT_VERSION: MAVLink 2, PARAM_VALUE carrying integers cast to float (the service's
    encoding, ``_send_param``), and the package version as flight_sw_version (major, minor, patch,
    FIRMWARE_VERSION_TYPE_DEV in the low byte)."""
    caps = mod.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mod.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    major, minor, patch = _package_version()
    sw = (major << 24) | (minor << 16) | (patch << 8) | 0   # FIRMWARE_VERSION_TYPE_DEV = 0
    return mod.MAVLink_autopilot_version_message(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, system_id)


def requested_message(mod: Any, msg: Any, system_id: int) -> Any:
    """The reply to MAV_CMD_REQUEST_MESSAGE / REQUEST_AUTOPILOT_CAPABILITIES ``msg``, or None when
    the message asked for is not provided (then the command is answered UNSUPPORTED)."""
    if msg.command == CMD_REQUEST_AUTOPILOT_CAPABILITIES or (
            msg.command == CMD_REQUEST_MESSAGE and msg.param1 == MSG_ID_AUTOPILOT_VERSION):   # no int(): param1 may be NaN
        return autopilot_version(mod, system_id)
    return None


def _package_version() -> tuple[int, int, int]:
    try:
        from importlib.metadata import version

        parts = [int(p) for p in version("mrs-cosim").split(".")[:3]]
    except Exception:  # noqa: BLE001 - not installed (a source checkout on sys.path): 0.0.0
        parts = []
    parts += [0] * (3 - len(parts))
    return parts[0] & 0xFF, parts[1] & 0xFF, parts[2] & 0xFF
