"""Who is who on the HIL link, and the commands both sides speak (docs/hil.md).

The ids are the dialect's own enum values (common.xml / minimal.xml), read from the generated
bindings, so the plant side and the controller side cannot disagree on a number.
"""
from __future__ import annotations

from . import mavlink_dialect
from .params import VARIANTS as _VARIANTS

_mav = mavlink_dialect.load()

#: The plant (the orchestrator) is the vehicle's autopilot component.
PLANT_SYSTEM_ID = 1
PLANT_COMPONENT_ID = int(_mav.MAV_COMP_ID_AUTOPILOT1)
#: The controller is an onboard computer of the same vehicle.
CONTROLLER_SYSTEM_ID = 1
CONTROLLER_COMPONENT_ID = int(_mav.MAV_COMP_ID_ONBOARD_COMPUTER)
#: A ground station's conventional system id.
GCS_SYSTEM_ID = 255

#: COMMAND_LONG ids and what they do on the controller.
CMD_ARM_DISARM = int(_mav.MAV_CMD_COMPONENT_ARM_DISARM)   # param1 = 1 arm, 0 disarm
CMD_RESET = int(_mav.MAV_CMD_USER_1)                      # reset integrators and theta_hat to theta_hat0
CMD_STATUS = int(_mav.MAV_CMD_USER_2)                     # report the counters (STATUSTEXT + NAMED_VALUE_INT)
CMD_SET_MODE = int(_mav.MAV_CMD_DO_SET_MODE)              # param2 = variant index (VARIANTS)
#: The controller's variants, by MAV_CMD_DO_SET_MODE param2 and HEARTBEAT custom_mode.
VARIANTS = _VARIANTS   # the variant enum of the one parameter table (interfaces/params.py)
