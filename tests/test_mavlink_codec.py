"""The mrs_cosim dialect and the codec: sizes, bit-exact round trips, NED/FRD conversion, cache."""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from interfaces import codec, contract, mavlink_dialect

from mavlink_helpers import random_fields

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mod():
    return mavlink_dialect.load()


def wire(mod, msgs):
    """Pack messages into frames and parse them back with a fresh parser (the full wire path)."""
    tx = mod.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mod.MAVLink(None)
    out = []
    for m in msgs:
        buf = m.pack(tx)
        tx.seq = (tx.seq + 1) & 0xFF
        got = rx.parse_buffer(buf)
        assert got is not None and len(got) == 1, m.get_type()
        out.append(got[0])
    return out


def bits(a):
    return np.asarray(a, dtype=np.float64).view(np.uint64)


def special_state(rng):
    x = rng.standard_normal(contract.N_X) * 10.0 ** rng.integers(-300, 300, contract.N_X)
    specials = [0.0, -0.0, np.inf, -np.inf, 5e-324, -5e-324, 1.7976931348623157e308, 2.2250738585072014e-308]
    x[:len(specials)] = specials
    # a NaN with a payload must survive too
    x[len(specials)] = np.array([0x7FF8_0000_DEAD_BEEF], dtype=np.uint64).view(np.float64)[0]
    return rng.permutation(x)


# --- the dialect --------------------------------------------------------------------------------
def test_dialect_is_mavlink2_with_the_four_messages(mod):
    assert mod.WIRE_PROTOCOL_VERSION == "2.0"
    assert mod.MAVLINK_MSG_ID_PLANT_STATE_A == 61000
    assert mod.MAVLINK_MSG_ID_PLANT_STATE_B == 61001
    assert mod.MAVLINK_MSG_ID_ACTUATOR_COMMAND == 61002
    assert mod.MAVLINK_MSG_ID_CONTROLLER_TELEMETRY == 61003
    for mid in range(61000, 61004):
        assert mid in mod.mavlink_map
    # common.xml came along
    assert mod.MAVLINK_MSG_ID_HEARTBEAT == 0 and mod.MAVLINK_MSG_ID_ATTITUDE_QUATERNION == 31


def test_payload_sizes_fit_255_bytes(mod):
    # by hand from the XML: A 8+4+15*8+15*8, B 8+4+8*8, command 8+4+7*8+2+4 (+6*8 wrench extension)
    expected = {"PLANT_STATE_A": 252, "PLANT_STATE_B": 78, "ACTUATOR_COMMAND": 122, "CONTROLLER_TELEMETRY": 74}
    sizes = {name: codec.payload_size(cls) for name, cls in codec.dialect_message_classes().items()}
    assert sizes == expected
    for mid, cls in mod.mavlink_map.items():  # mavgen does not check the limit: every message
        assert cls.unpacker.size <= 255, cls.msgname


def test_included_xml_are_the_pinned_pymavlink_copies():
    import pymavlink

    shipped = Path(pymavlink.__file__).parent / "dialects" / "v20"
    for name in mavlink_dialect.INCLUDE_FILES:
        assert (mavlink_dialect.XML_DIR / name).read_bytes() == (shipped / name).read_bytes(), name


def test_status_flags_match_the_dialect_enum(mod):
    for flag in codec.StatusFlag:
        assert getattr(mod, f"MRS_COSIM_STATUS_FLAG_{flag.name}") == flag.value
    names = {e.name for e in mod.enums["MRS_COSIM_STATUS_FLAG"].values() if not e.name.endswith("ENUM_END")}
    assert names == {f"MRS_COSIM_STATUS_FLAG_{f.name}" for f in codec.StatusFlag}
    assert codec.StatusFlag.rotors_saturated([True, False, False, True]) == (
        codec.StatusFlag.ROTOR1_SATURATED | codec.StatusFlag.ROTOR4_SATURATED)


def test_load_returns_one_module_and_mavutil_sees_it(mod):
    assert mavlink_dialect.load() is mod
    assert mod.__name__ == "pymavlink.dialects.v20.mrs_cosim"
    assert Path(mod.__file__).parent.name == f"mavlink-{mavlink_dialect.content_hash()}"
    mavutil = mavlink_dialect.use_with_mavutil()
    assert mavutil.mavlink is mod


def test_cold_cache_generation_is_race_safe(tmp_path):
    """Two processes generating into one empty cache both import the same complete module."""
    code = ("import sys; from interfaces import mavlink_dialect as d; m = d.load(); "
            "print(m.__file__); assert m.MAVLINK_MSG_ID_PLANT_STATE_A == 61000")
    env = dict(os.environ, MRS_COSIM_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=60) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
    files = {o.strip() for o, _ in outs}
    assert len(files) == 1
    entries = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert entries == [f"mavlink-{mavlink_dialect.content_hash()}"]  # no temporary folder left behind
    d = tmp_path / "cache" / entries[0]
    assert (d / "mrs_cosim.py").is_file() and list((d / "__pycache__").glob("mrs_cosim.*.pyc"))


def test_write_mdef(tmp_path):
    d = mavlink_dialect.write_mdef(tmp_path / "mdef")
    assert sorted(p.name for p in (d / "v1.0").iterdir()) == sorted(["mrs_cosim.xml", *mavlink_dialect.INCLUDE_FILES])


# --- state --------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(5))
def test_state_round_trip_is_bit_exact(mod, seed):
    rng = np.random.default_rng(seed)
    x = special_state(rng) if seed % 2 else rng.standard_normal(contract.N_X)
    t = float(rng.uniform(0, 100))
    step = int(rng.integers(0, 2**32))
    msgs = codec.encode_state(t, step, x)
    assert [m.get_type() for m in msgs] == ["PLANT_STATE_A", "PLANT_STATE_B"]
    a, b = wire(mod, msgs)
    got = codec.decode_state(a, b)
    assert got.step == step and bits(got.time_s) == bits(t)
    np.testing.assert_array_equal(bits(got.x), bits(x))


def test_zero_state_survives_trailing_zero_truncation(mod):
    x = np.zeros(contract.N_X)
    msgs = codec.encode_state(0.0, 0, x)
    frames = [m.pack(mod.MAVLink(None)) for m in msgs]
    assert len(frames[0]) < 252 + 12  # MAVLink 2 dropped the trailing zeros
    a, b = wire(mod, msgs)
    got = codec.decode_state(a, b)
    np.testing.assert_array_equal(bits(got.x), bits(x))
    assert got.step == 0 and got.time_s == 0.0


def test_state_halves_go_where_the_contract_says(mod):
    x = np.arange(contract.N_X, dtype=float)
    a, b = codec.encode_state(1.0, 3, x)
    assert a.q[contract.STATE_INDEX["delta_3"]] == contract.STATE_INDEX["delta_3"]
    assert a.q_dot[contract.STATE_INDEX["rho1_dot_x"] - contract.N_Q] == contract.STATE_INDEX["rho1_dot_x"]
    assert b.xi[contract.STATE_INDEX["xi2_z"] - 2 * contract.N_Q] == contract.STATE_INDEX["xi2_z"]


def test_state_assembler_pairs_halves_in_any_order(mod):
    rng = np.random.default_rng(7)
    xs = {k: rng.standard_normal(contract.N_X) for k in range(4)}
    m = {k: codec.encode_state(0.005 * k, k, xs[k]) for k in xs}
    asm = codec.StateAssembler()
    assert asm.push(m[0][0]) is None
    got = asm.push(m[0][1])
    assert got is not None and got.step == 0 and np.array_equal(got.x, xs[0])
    # B before A, with the next step's A interleaved
    assert asm.push(m[1][1]) is None
    assert asm.push(m[2][0]) is None
    got = asm.push(m[1][0])
    assert got.step == 1 and np.array_equal(got.x, xs[1])
    got = asm.push(m[2][1])
    assert got.step == 2 and np.array_equal(got.x, xs[2])
    # a half of another time with the same step is not a partner
    other = codec.encode_state(99.0, 3, xs[3])
    assert asm.push(m[3][0]) is None
    assert asm.push(other[1]) is None
    got = asm.push(m[3][1])
    assert got.step == 3 and got.time_s == 0.015
    # only one half of step 5, then step 6 completes: step 5 is discarded
    m5, m6 = codec.encode_state(0.025, 5, xs[0]), codec.encode_state(0.03, 6, xs[1])
    assert asm.push(m5[0]) is None
    asm.push(m6[0])
    assert asm.push(m6[1]).step == 6
    assert asm.discarded_incomplete >= 1 and asm.completed == 5
    assert asm.push(codec.encode_command(0, 0, np.zeros(7))) is None  # other types are ignored


def test_state_shape_and_range_errors_name_the_signal():
    with pytest.raises(codec.CodecError, match=r"x: expected shape \(38,\), got \(37,\)"):
        codec.encode_state(0.0, 0, np.zeros(37))
    with pytest.raises(codec.CodecError, match="step"):
        codec.encode_state(0.0, -1, np.zeros(38))
    with pytest.raises(codec.CodecError, match="step"):
        codec.encode_state(0.0, 2**32, np.zeros(38))
    a, _ = codec.encode_state(0.0, 1, np.zeros(38))
    _, b = codec.encode_state(0.0, 2, np.zeros(38))
    with pytest.raises(codec.CodecError, match="not halves of one state"):
        codec.decode_state(a, b)
    with pytest.raises(codec.CodecError, match="expected a PLANT_STATE_B"):
        codec.decode_state(a, a)


# --- command and telemetry ------------------------------------------------------------------------
def test_command_round_trip_is_bit_exact(mod):
    rng = np.random.default_rng(3)
    u = rng.standard_normal(7) * 40
    u[2] = -0.0
    status = codec.StatusFlag.ARMED | codec.StatusFlag.ROTOR2_SATURATED | codec.StatusFlag.ESTIMATOR_PROJECTION
    (m,) = wire(mod, [codec.encode_command(1.005, 201, u, status=status, cycle_time_us=37.25)])
    c = codec.decode_command(m)
    assert c.step == 201 and c.time_s == 1.005 and c.status == status and c.cycle_time_us == 37.25
    np.testing.assert_array_equal(bits(c.u), bits(u))
    assert list(c.as_dict()) == list(contract.ACTUATOR_NAMES)
    assert c.as_dict()["u_tau1"] == u[contract.ACTUATOR_NAMES.index("u_tau1")]


def test_command_from_named_mapping():
    named = {n: float(i) for i, n in enumerate(contract.ACTUATOR_NAMES)}
    m = codec.encode_command(0.0, 1, dict(reversed(list(named.items()))))
    assert m.u == [float(i) for i in range(7)]
    with pytest.raises(codec.CodecError, match="missing"):
        codec.encode_command(0.0, 1, {"u_f1": 1.0})
    with pytest.raises(codec.CodecError, match=r"u: expected shape \(7,\)"):
        codec.encode_command(0.0, 1, np.zeros(6))
    with pytest.raises(codec.CodecError, match="status"):
        codec.encode_command(0.0, 1, np.zeros(7), status=1 << 16)


def test_telemetry_round_trip_at_float32_precision(mod):
    t = codec.ControllerTelemetry(2.5, 500, np.array([0.1, -0.2, 0.3]), np.array([1e-3, 2e-3, -3e-3]),
                                  np.array([0.01, 0.02, 0.03]), np.array([7.0, 0.25, 0.025, 1e-7]),
                                  s_w=0.123456789, hg_bound=0.8, flags=codec.StatusFlag.SAMPLING_BOUND_EXCEEDED)
    (m,) = wire(mod, [codec.encode_telemetry(t)])
    got = codec.decode_telemetry(m)
    assert got.time_s == 2.5 and got.step == 500 and got.flags == codec.StatusFlag.SAMPLING_BOUND_EXCEEDED
    for name in ("position_error", "joint_error", "attitude_error", "theta_hat"):
        np.testing.assert_array_equal(getattr(got, name), getattr(t, name).astype(np.float32))
    assert got.s_w == float(np.float32(t.s_w)) and got.hg_bound == float(np.float32(0.8))


def test_telemetry_overflow_becomes_inf_not_an_exception(mod):
    t = codec.ControllerTelemetry(0.0, 1, np.array([1e39, -1e300, np.nan]), np.zeros(3), np.zeros(3), np.zeros(4),
                                  s_w=1e40, hg_bound=np.inf)
    (m,) = wire(mod, [codec.encode_telemetry(t)])
    got = codec.decode_telemetry(m)
    assert got.position_error[0] == np.inf and got.position_error[1] == -np.inf and np.isnan(got.position_error[2])
    assert got.s_w == np.inf and got.hg_bound == np.inf


# --- NED / FRD ------------------------------------------------------------------------------------
def quat_to_matrix(q):
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def quat_about(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def ned_yaw_pitch_roll(R):
    """ZYX Euler angles of a NED/FRD rotation matrix (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    return math.atan2(R[1, 0], R[0, 0]), math.asin(-R[2, 0]), math.atan2(R[2, 1], R[2, 2])


def test_point_above_ground_has_negative_down():
    pose = codec.model_to_ned([1.0, 2.0, 3.0], [0.5, -0.5, 1.5], [1, 0, 0, 0], [0, 0, 0])
    np.testing.assert_array_equal(pose.position_ned, [1.0, -2.0, -3.0])  # N = x, E = -y (west), D = -z
    assert pose.position_ned[2] < 0
    assert pose.velocity_ned[2] == -1.5  # climbing is a negative down speed


def test_identity_attitude_maps_to_identity():
    pose = codec.model_to_ned(np.zeros(3), np.zeros(3), [1.0, 0, 0, 0], np.zeros(3))
    np.testing.assert_array_equal(pose.q_ned_frd, [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(quat_to_matrix(pose.q_ned_frd), np.eye(3))


def test_yaw_plus_90_about_z_up_is_ned_yaw_minus_90():
    q = quat_about([0, 0, 1], math.pi / 2)
    pose = codec.model_to_ned(np.zeros(3), np.zeros(3), q, [0, 0, 0.3])
    yaw, pitch, roll = ned_yaw_pitch_roll(quat_to_matrix(pose.q_ned_frd))
    assert yaw == pytest.approx(-math.pi / 2) and pitch == pytest.approx(0) and roll == pytest.approx(0)
    # nose points West: NED (0, -1, 0)
    np.testing.assert_allclose(quat_to_matrix(pose.q_ned_frd)[:, 0], [0, -1, 0], atol=1e-15)
    assert pose.omega_frd[2] == -0.3  # turning left is a negative yaw rate about body down


def test_nose_down_pitch_stays_nose_down():
    q = quat_about([0, 1, 0], 0.3)  # +0.3 rad about body y (left): the nose goes down in the model
    R_model = quat_to_matrix(q)
    assert R_model[2, 0] < 0  # forward axis has a negative up component
    yaw, pitch, roll = ned_yaw_pitch_roll(quat_to_matrix(codec.quat_model_to_ned(q)))
    assert pitch == pytest.approx(-0.3) and yaw == pytest.approx(0) and roll == pytest.approx(0)


@pytest.mark.parametrize("seed", range(3))
def test_conversion_matches_rotation_matrices(seed):
    """R_ned_frd = T R T with T = diag(1,-1,-1); every body axis points the same physical way."""
    rng = np.random.default_rng(seed)
    T = np.diag([1.0, -1.0, -1.0])
    for _ in range(20):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        omega = rng.standard_normal(3)
        p = rng.standard_normal(3)
        pose = codec.model_to_ned(p, 2 * p, q, omega)
        R, R_ned = quat_to_matrix(q), quat_to_matrix(pose.q_ned_frd)
        np.testing.assert_allclose(R_ned, T @ R @ T, atol=1e-14)
        # a vector fixed in the body, v_b (FLU), seen in the world: R v_b (NWU) -> T R v_b (NED);
        # the same vector in FRD is T v_b and R_ned maps it to the same NED vector
        v_b = rng.standard_normal(3)
        np.testing.assert_allclose(R_ned @ (T @ v_b), T @ (R @ v_b), atol=1e-14)
        # angular velocity: world rate R omega (NWU) -> NED equals R_ned omega_frd
        np.testing.assert_allclose(R_ned @ pose.omega_frd, T @ (R @ omega), atol=1e-14)
        back = codec.ned_to_model(pose)
        np.testing.assert_allclose(back[0], p)
        np.testing.assert_allclose(back[2], q)


def test_pose_messages_from_the_state(mod):
    x = np.array(contract.X0_DEFAULT)
    x[contract.STATE_INDEX["rho1_z"]] = 2.0
    x[contract.STATE_INDEX["rho1_dot_y"]] = 0.5
    q = quat_about([0, 0, 1], math.pi / 2)
    x[contract.state_slice("xi1")] = q
    att, pos = wire(mod, codec.encode_pose(1.5, x))
    assert att.get_type() == "ATTITUDE_QUATERNION" and pos.get_type() == "LOCAL_POSITION_NED"
    assert att.time_boot_ms == 1500 and pos.time_boot_ms == 1500
    pose = codec.decode_pose(att, pos)
    np.testing.assert_allclose(pose.position_ned, [0, 0, -2.0])
    np.testing.assert_allclose(pose.velocity_ned, [0, -0.5, 0])
    np.testing.assert_allclose(pose.q_ned_frd, codec.quat_model_to_ned(q), atol=1e-7)


def test_heartbeat(mod):
    (hb,) = wire(mod, [codec.encode_heartbeat(mod.MAV_TYPE_ONBOARD_CONTROLLER, armed=True)])
    assert hb.type == mod.MAV_TYPE_ONBOARD_CONTROLLER and hb.autopilot == mod.MAV_AUTOPILOT_INVALID
    assert hb.base_mode & mod.MAV_MODE_FLAG_SAFETY_ARMED and hb.mavlink_version == 3


def test_element_names_use_the_contract():
    assert codec.element_names("PLANT_STATE_A", "q", 15) == contract.STATE_NAMES[:15]
    assert codec.element_names("ACTUATOR_COMMAND", "u", 7) == contract.ACTUATOR_NAMES
    assert codec.element_names("ATTITUDE_QUATERNION", "repr_offset_q", 4)[0] == "repr_offset_q_0"


# --- fast message objects (MessageFormat) -----------------------------------------------------------
def message_state(m):
    """Every attribute of a message object, the header's too (NaN-safe through repr)."""
    d = {k: repr(v) for k, v in vars(m).items() if k != "_header"}
    d["_header"] = repr(sorted(vars(m._header).items()))
    return d


@pytest.mark.parametrize("name", codec.FAST_MESSAGE_NAMES)
def test_message_formats_build_what_pymavlink_builds(mod, name):
    fmt = codec.message_formats()[name]
    rng = np.random.default_rng(7)
    for trial in range(100):
        args = random_fields(fmt.cls, rng, zeros=trial < 3)
        a, b = fmt.cls(*args), fmt.new(*args)
        assert message_state(a) == message_state(b)
        assert type(a) is type(b) and b.get_type() == name and b.get_msgId() == fmt.msg_id
        # the payload pymavlink packs (it keeps it, zero-truncated, in _payload)
        tx = mod.MAVLink(None, srcSystem=1, srcComponent=1)
        frame = a.pack(tx)
        stripped = fmt.payload(b).rstrip(b"\x00") or fmt.payload(b)[:1]
        assert bytes(a._payload) == stripped
        # the object decode() returns for that frame, from the unpacked payload
        ref = mod.MAVLink(None).decode(bytearray(frame))
        payload = frame[10:-2] + bytes(fmt.size - (len(frame) - 12))
        got = fmt.build(fmt.unpacker.unpack(payload[:fmt.size]), ref._header, bytearray(frame), ref._crc, False, None)
        assert message_state(got) == message_state(ref)


def test_message_formats_refuse_char_fields(mod):
    with pytest.raises(ValueError, match="char"):
        codec.MessageFormat(mod.MAVLink_statustext_message, mod.MAVLink_header)


def test_fast_encoders_equal_the_plain_pymavlink_objects(mod):
    """encode_* build their messages through MessageFormat: the same objects as the constructors."""
    rng = np.random.default_rng(11)
    x = special_state(rng)
    a, b = codec.encode_state(0.25, 50, x)
    xl = x.tolist()
    assert message_state(a) == message_state(mod.MAVLink_plant_state_a_message(0.25, 50, xl[0:15], xl[15:30]))
    assert message_state(b) == message_state(mod.MAVLink_plant_state_b_message(0.25, 50, xl[30:38]))
    u = rng.normal(size=7)
    c = codec.encode_command(0.25, 50, u, status=64, cycle_time_us=1e39)
    ref = mod.MAVLink_actuator_command_message(0.25, 50, u.tolist(), 64, codec._f32(1e39))
    assert message_state(c) == message_state(ref) and c.cycle_time_us == math.inf
    for vals in (rng.normal(size=15) * 1e3, np.array([1e39, -1e300, np.nan, 0.0, -0.0, 3.4028235e38, 1e-46] + [1.0] * 8)):
        assert codec._f32_list(vals.tolist()) == pytest.approx(codec._f32(vals), nan_ok=True)
        np.testing.assert_array_equal(bits(codec._f32_list(vals.tolist())), bits(codec._f32(vals)))
    pose = codec.encode_pose(1.0, x)
    ned = codec.uav_pose_ned(x)
    q, w, p, v = (codec._f32(a_) for a_ in (ned.q_ned_frd, ned.omega_frd, ned.position_ned, ned.velocity_ned))
    assert message_state(pose[0]) == message_state(
        mod.MAVLink_attitude_quaternion_message(1000, *q, *w, [0.0] * 4))
    assert message_state(pose[1]) == message_state(mod.MAVLink_local_position_ned_message(1000, *p, *v))
