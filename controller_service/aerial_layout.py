"""The aerial manipulator law's index sets by name: q / q_dot through interfaces.contract, and the
loops' own outputs, inputs and error stacks (controller_service/aerial.py, paper Sec. 4.1); and the
bits of its telemetry flags."""
from __future__ import annotations

import numpy as np

from interfaces.contract import STATE_INDEX, command_slice, coordinate_slice, named_slices, state_slice, velocity_slice

# index sets of q / q_dot, by name (interfaces.contract)
I_RHO1 = np.r_[coordinate_slice("rho1")]
I_OMEGA1 = np.r_[velocity_slice("omega1")]
I_DELTA = np.r_[coordinate_slice("delta")]
I_DELTA_DOT = np.r_[velocity_slice("delta_dot")]
I_Z = STATE_INDEX["rho1_z"]                       # the UAV height in q
I_XY = [STATE_INDEX["rho1_x"], STATE_INDEX["rho1_y"]]
XI1 = state_slice("xi1")
U_F = command_slice("underactuated", "u_f")      # the rotor thrusts of the underactuated command
U_TAU = command_slice("underactuated", "u_tau")  # its joint torques
# the loops' outputs, inputs and error stacks by name (module docstring)
Y1 = named_slices(("rho1", 3), ("delta", 3))                  # outer loop y1
U1 = named_slices(("u_vf", 3), ("u_tau", 3))                 # outer loop u1
E1 = named_slices(("e_I", 6), ("e_P", 6), ("e_D", 6))         # [e_I, e_P, e_D] of y1
E1_D_RHO1 = slice(E1["e_D"].start + Y1["rho1"].start, E1["e_D"].start + Y1["rho1"].stop)
Y2 = named_slices(("z", 1), ("delta", 3), ("xi_err", 3))      # inner loop y2
YFA = named_slices(("rho1", 3), ("xi_err", 3), ("delta", 3))  # fully actuated y
UFA = named_slices(("u_vf", 3), ("u_vtau", 3), ("u_tau", 3))  # fully actuated u

FLAG_SATURATED = 1 << 0
FLAG_PROJECTED = 1 << 1
FLAG_BOUND_EXCEEDED = 1 << 2
FLAG_FROZEN = 1 << 3
FLAG_TILT_LIMITED = 1 << 4
FLAG_G_SCALED = 1 << 5
FLAG_TORQUE_LIMITED = 1 << 6
