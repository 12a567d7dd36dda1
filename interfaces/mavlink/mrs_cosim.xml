<?xml version="1.0"?>
<!--
  mrs-cosim MAVLink 2 dialect: the plant <-> RD2 controller lockstep link.

  Includes common.xml (and through it standard.xml and minimal.xml). The three included files are
  verbatim copies of the ones shipped in pymavlink 2.4.50 (pymavlink/dialects/v20/), kept beside
  this file so that <include> resolves relative to it and the definitions are pinned.

  Message ids 61000-61003: the shipped XMLs use ids up to 60047 and all.xml reserves 60050-60099;
  the 61000 range is unused. Generate with MAVLink 2 explicitly (mavgen defaults to MAVLink 1,
  which silently drops every id above 255): interfaces/mavlink_dialect.py does that.

  Payload sizes (mavgen does not check the 255-byte limit; tests/test_mavlink_codec.py does):
    PLANT_STATE_A         252 B   (8 + 4 + 15*8 + 15*8)
    PLANT_STATE_B          78 B   (8 + 4 + 8*8 + 2 with the command_age extension)
    ACTUATOR_COMMAND       74 B   (8 + 4 + 7*8 + 2 + 4), 122 B with the wrench extension
    CONTROLLER_TELEMETRY   74 B   (8 + 4 + 13*4 + 4 + 4 + 2)
  Precision choices are explained in docs/mavlink.md.
-->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>61</dialect>
  <enums>
    <enum name="MRS_COSIM_STATUS_FLAG" bitmask="true">
      <description>Status bits of ACTUATOR_COMMAND.status and CONTROLLER_TELEMETRY.flags (uint16 bitmask).</description>
      <entry value="1" name="MRS_COSIM_STATUS_FLAG_ROTOR1_SATURATED">
        <description>Rotor 1 thrust command was clipped to [thrust_min, thrust_max].</description>
      </entry>
      <entry value="2" name="MRS_COSIM_STATUS_FLAG_ROTOR2_SATURATED">
        <description>Rotor 2 thrust command was clipped to [thrust_min, thrust_max].</description>
      </entry>
      <entry value="4" name="MRS_COSIM_STATUS_FLAG_ROTOR3_SATURATED">
        <description>Rotor 3 thrust command was clipped to [thrust_min, thrust_max].</description>
      </entry>
      <entry value="8" name="MRS_COSIM_STATUS_FLAG_ROTOR4_SATURATED">
        <description>Rotor 4 thrust command was clipped to [thrust_min, thrust_max].</description>
      </entry>
      <entry value="16" name="MRS_COSIM_STATUS_FLAG_ESTIMATOR_PROJECTION">
        <description>The parameter estimator's projection onto the admissible set of theta_hat was active in this cycle.</description>
      </entry>
      <entry value="32" name="MRS_COSIM_STATUS_FLAG_FAILSAFE">
        <description>The controller is in failsafe: the command is the failsafe command, not the control law's.</description>
      </entry>
      <entry value="64" name="MRS_COSIM_STATUS_FLAG_ARMED">
        <description>The controller is armed (commands are meant to be applied).</description>
      </entry>
      <entry value="128" name="MRS_COSIM_STATUS_FLAG_SAMPLING_BOUND_EXCEEDED">
        <description>The sampling condition h*g below its bound was violated in this cycle.</description>
      </entry>
      <entry value="256" name="MRS_COSIM_STATUS_FLAG_STATE_STALE">
        <description>The command answers a state older than the newest one the controller has seen (it fell behind).</description>
      </entry>
      <entry value="512" name="MRS_COSIM_STATUS_FLAG_NONFINITE_INPUT">
        <description>The state held a NaN or infinite entry; the command is the failsafe command.</description>
      </entry>
      <entry value="1024" name="MRS_COSIM_STATUS_FLAG_JOINT_TORQUE_LIMITED">
        <description>A joint torque command was clipped to the controller's joint torque limit (its integrals and estimate were frozen in this cycle).</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="61000" name="PLANT_STATE_A">
      <description>First half of the plant state x = [q, q_dot, xi] at one communication step: q and q_dot in the order of interfaces/contract.py STATE_NAMES[0:30]. Doubles, so that the HIL path is bit-identical to the in-process one. PLANT_STATE_B with the same step and time_s carries the rest.</description>
      <field type="double" name="time_s" units="s">Simulation time of the state.</field>
      <field type="uint32_t" name="step">Communication step index of the state (0 = initial state).</field>
      <field type="double[15]" name="q">Generalised positions q = [rho1 (m, world), phi1 (rad), rho2 (m, world), phi2 (rad), delta (rad)].</field>
      <field type="double[15]" name="q_dot">Generalised velocities q_dot = [rho1_dot (m/s, world), omega1 (rad/s, body), rho2_dot (m/s, world), omega2 (rad/s, base body), delta_dot (rad/s)].</field>
    </message>
    <message id="61001" name="PLANT_STATE_B">
      <description>Second half of the plant state at one communication step: the attitude quaternions xi in the order of interfaces/contract.py STATE_NAMES[30:38].</description>
      <field type="double" name="time_s" units="s">Simulation time of the state (equal to the one of PLANT_STATE_A of this step).</field>
      <field type="uint32_t" name="step">Communication step index of the state (equal to the one of PLANT_STATE_A of this step).</field>
      <field type="double[8]" name="xi">xi = [xi1 (w, x, y, z), xi2 (w, x, y, z)]: scalar-first unit quaternions, body to world, of the UAV and of the arm base.</field>
      <extensions/>
      <field type="uint16_t" name="command_age">step of this state minus the step of the state that the command applied over the previous period answered: 1 without link delay, 1 + the round trip in periods with it; 0 when unknown (no command applied yet). The controller's delay compensation reads the link delay from it.</field>
    </message>
    <message id="61002" name="ACTUATOR_COMMAND">
      <description>The controller's command answering the plant state of one step (lockstep): u = [u_f1..u_f4 (N), u_tau1..u_tau3 (N.m)] in the order of interfaces/contract.py ACTUATOR_NAMES.</description>
      <field type="double" name="time_s" units="s">time_s of the state this command answers (echoed).</field>
      <field type="uint32_t" name="step">step of the state this command answers (echoed).</field>
      <field type="double[7]" name="u">Command u in ACTUATOR_NAMES order: rotor thrusts (N), joint torques (N.m).</field>
      <field type="uint16_t" name="status" enum="MRS_COSIM_STATUS_FLAG" display="bitmask">Status bits (MRS_COSIM_STATUS_FLAG).</field>
      <field type="float" name="cycle_time_us" units="us">Wall-clock time the controller spent computing this command.</field>
      <extensions/>
      <field type="double[6]" name="wrench">Fully actuated variant only: virtual world force at the UAV COM (N, x y z) and virtual UAV body torque (N.m, x y z), applied through the w_1f / w_1tau input channels; zeros (and truncated off the wire) otherwise.</field>
    </message>
    <message id="61003" name="CONTROLLER_TELEMETRY">
      <description>Diagnostics of the RD2 controller at one step, for logs and plots only (float32: nothing is fed back from it).</description>
      <field type="double" name="time_s" units="s">time_s of the state the controller acted on.</field>
      <field type="uint32_t" name="step">step of the state the controller acted on.</field>
      <field type="float[3]" name="position_error" units="m">UAV position error rho1 - rho1_ref (world x, y, z).</field>
      <field type="float[3]" name="joint_error" units="rad">Joint angle errors delta - delta_ref (joints 1, 2, 3).</field>
      <field type="float[3]" name="attitude_error" units="rad">UAV attitude error (rotation-vector / vee-map components, body x, y, z).</field>
      <field type="float[4]" name="theta_hat">Adaptive parameter estimate theta_hat (units as in the controller's regressor).</field>
      <field type="float" name="s_w">Sliding / composite error norm s_W (weighted norm of the tracking error).</field>
      <field type="float" name="hg_bound">h*g: the product of the sampling period and the gain that the sampling condition bounds.</field>
      <field type="uint16_t" name="flags" enum="MRS_COSIM_STATUS_FLAG" display="bitmask">Status bits (MRS_COSIM_STATUS_FLAG).</field>
    </message>
  </messages>
</mavlink>
