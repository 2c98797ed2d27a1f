"""Codec, channel map and elastic layout: SI -> wire -> SI with no socket.

Expected wire values are computed here by independent arithmetic (1 hPa =
100 Pa, degE7, cdeg from atan2 of the NED velocity, mG from g0 = 9.80665).
"""

import io
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from hale_sitl.mavlink import channels, codec, elastic
from hale_sitl.records import ElasticSample, GpsSample, ImuSample, StateTruth


def wire(msg):
    """Pack with one MAVLink instance and parse with another (real bytes)."""
    buf = io.BytesIO()
    mavlink.MAVLink(buf, srcSystem=1, srcComponent=1).send(msg)
    parsed = mavlink.MAVLink(None).parse_buffer(buf.getvalue())
    assert parsed is not None and len(parsed) == 1
    assert parsed[0].get_type() == msg.get_type()
    return parsed[0]


def quat_from_euler(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def truth(**kw):
    base = dict(time_s=12.345678, lat_deg=32.7157, lon_deg=-117.1611, alt_m=18288.4,
                vel_ned_m_s=np.array([8.0, -6.0, -0.5]), quat_wxyz=quat_from_euler(0.1, 0.05, -2.5),
                omega_b_rad_s=np.array([0.01, -0.02, 0.03]), accel_b_m_s2=np.array([0.3, -0.2, -9.9]),
                airspeed_true_m_s=25.5, airspeed_indicated_m_s=7.25)
    base.update(kw)
    return StateTruth(**base)


def test_hil_sensor_units_and_round_trip():
    imu = ImuSample(time_s=1.004, accel_b_m_s2=np.array([0.1, -0.2, -9.7]),
                    gyro_b_rad_s=np.array([0.01, 0.02, -0.03]), mag_b_gauss=np.array([0.2, -0.05, 0.4]),
                    abs_pressure_pa=7565.2, diff_pressure_pa=33.5, pressure_alt_m=18000.0, temperature_c=-56.5)
    m = wire(codec.encode_hil_sensor(imu))
    assert m.time_usec == 1004000
    assert m.abs_pressure == pytest.approx(75.652, rel=1e-6)  # 1 hPa = 100 Pa
    assert m.diff_pressure == pytest.approx(0.335, rel=1e-6)
    assert m.fields_updated == 0x1FFF  # bits 0..12 per HIL_SENSOR_UPDATED_FLAGS
    assert m.id == 0
    back = codec.decode_hil_sensor(m)
    np.testing.assert_allclose(back.accel_b_m_s2, imu.accel_b_m_s2, rtol=1e-6)
    np.testing.assert_allclose(back.gyro_b_rad_s, imu.gyro_b_rad_s, rtol=1e-6)
    np.testing.assert_allclose(back.mag_b_gauss, imu.mag_b_gauss, rtol=1e-6)
    assert back.abs_pressure_pa == pytest.approx(imu.abs_pressure_pa, rel=1e-6)
    assert back.temperature_c == pytest.approx(-56.5)


def test_hil_sensor_fields_updated_groups():
    m = codec.encode_hil_sensor(ImuSample(time_s=0.0), codec.HIL_SENSOR_ACCEL | codec.HIL_SENSOR_GYRO)
    assert m.fields_updated == 0b111111
    assert codec.HIL_SENSOR_MAG == (1 << 6) | (1 << 7) | (1 << 8)
    assert codec.HIL_SENSOR_BARO == (1 << 9) | (1 << 11) | (1 << 12)
    assert codec.HIL_SENSOR_DIFF_PRESSURE == 1 << 10


def test_hil_gps_units():
    v = np.array([-3.0, -4.0, 0.25])
    gps = GpsSample(time_s=2.0, lat_deg=-33.8688, lon_deg=151.2093, alt_m=123.456, vel_ned_m_s=v,
                    eph_m=0.8, epv_m=1.2, fix_type=3, satellites=14)
    m = wire(codec.encode_hil_gps(gps))
    assert m.lat == round(-33.8688 * 1e7) and m.lon == round(151.2093 * 1e7)
    assert m.alt == 123456
    assert (m.vn, m.ve, m.vd) == (-300, -400, 25)
    assert m.vel == 500  # 3-4-5 ground speed [cm/s]
    cog = math.degrees(math.atan2(-4.0, -3.0)) % 360.0  # 233.13 deg
    assert m.cog == round(cog * 100)
    assert (m.eph, m.epv, m.fix_type, m.satellites_visible) == (80, 120, 3, 14)
    back = codec.decode_hil_gps(m)
    assert back.lat_deg == pytest.approx(gps.lat_deg, abs=1e-7)
    np.testing.assert_allclose(back.vel_ned_m_s, v)


def test_gps_course_unknown_when_still():
    gps = GpsSample(time_s=0.0, lat_deg=0.0, lon_deg=0.0, alt_m=0.0)
    assert codec.encode_hil_gps(gps).cog == 65535


def test_hil_state_quaternion_units():
    t = truth()
    m = wire(codec.encode_hil_state_quaternion(t))
    assert m.time_usec == 12345678
    assert (m.lat, m.lon, m.alt) == (327157000, -1171611000, 18288400)
    assert (m.vx, m.vy, m.vz) == (800, -600, -50)
    assert (m.ind_airspeed, m.true_airspeed) == (725, 2550)
    assert m.zacc == round(-9.9 / 9.80665 * 1000)  # mG
    np.testing.assert_allclose(m.attitude_quaternion, t.quat_wxyz, rtol=1e-6)
    back = codec.decode_hil_state_quaternion(m)
    np.testing.assert_allclose(back.euler_rad, [0.1, 0.05, -2.5], atol=1e-6)
    np.testing.assert_allclose(back.accel_b_m_s2, t.accel_b_m_s2, atol=9.80665e-3 / 2)


def test_values_saturate_instead_of_failing_to_pack():
    t = truth(vel_ned_m_s=np.array([1e4, -1e4, np.nan]), airspeed_true_m_s=1e6)
    m = wire(codec.encode_hil_state_quaternion(t))
    assert (m.vx, m.vy, m.vz) == (32767, -32768, 0)
    assert m.true_airspeed == 65534


def test_gcs_stream_messages():
    t = truth()
    att = wire(codec.encode_attitude(t))
    assert att.time_boot_ms == 12346
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((0.1, 0.05, -2.5), abs=1e-6)
    gpi = wire(codec.encode_global_position_int(t, home_alt_m=18000.0))
    assert gpi.relative_alt == 288400
    assert gpi.hdg == round((math.degrees(-2.5) % 360) * 100)
    raw = wire(codec.encode_gps_raw_int(t))
    assert raw.vel == 1000 and raw.cog == round((math.degrees(math.atan2(-6, 8)) % 360) * 100)
    controls = np.array([0.5, 0.6, 0.7, 0.8, 0.0, 0.0, 0.0])
    hud = wire(codec.encode_vfr_hud(t, controls))
    assert hud.throttle == 65 and hud.climb == pytest.approx(0.5)
    assert hud.groundspeed == pytest.approx(10.0) and hud.airspeed == pytest.approx(7.25)
    assert hud.heading == round(math.degrees(-2.5) % 360)
    sys = wire(codec.encode_sys_status(25.2, 3.5, 80, drop_rate=0.01, errors_comm=3))
    assert (sys.voltage_battery, sys.current_battery, sys.battery_remaining) == (25200, 350, 80)
    assert (sys.drop_rate_comm, sys.errors_comm) == (100, 3)
    q = wire(codec.encode_attitude_quaternion(t))
    np.testing.assert_allclose([q.q1, q.q2, q.q3, q.q4], t.quat_wxyz, rtol=1e-6)


def test_channel_map_pwm_round_trip():
    assert channels.CHANNEL_NAMES[channels.THRUST_PAIR_1] == "thrust_pair_1"
    assert (channels.AILERON, channels.ELEVATOR, channels.RUDDER) == (4, 5, 6)
    controls = np.array([0.0, 0.25, 0.5, 1.0, -1.0, 0.5, -0.2])
    pwm = channels.pwm_from_controls(controls)
    assert pwm[:7] == [1000, 1250, 1500, 2000, 1000, 1750, 1400]
    msg = wire(channels.encode_servo_output_raw(3.0, controls))
    assert msg.time_usec == 3000000
    cmd = channels.decode_servo_output_raw(msg)
    np.testing.assert_allclose(cmd.controls[:7], controls, atol=1e-12)
    assert cmd.source == "SERVO_OUTPUT_RAW" and not cmd.lockstep


def test_channel_decoding_keeps_raw_values_and_flags():
    # the decoder passes what the autopilot sent; the plant's actuator model clamps and counts
    raw = [1.5, -0.5, np.nan, 0.3, 2.0, -3.0, 0.1] + [0.0] * 9
    msg = wire(mavlink.MAVLink_hil_actuator_controls_message(5000, raw, 0, 1))
    cmd = channels.decode_hil_actuator_controls(msg)
    np.testing.assert_allclose(cmd.controls[:7], raw[:7], rtol=1e-6)
    np.testing.assert_allclose(channels.clip_controls(cmd.controls)[:7], [1.0, 0.0, 0.0, 0.3, 1.0, -1.0, 0.1],
                               rtol=1e-6)
    assert cmd.lockstep and cmd.time_s == pytest.approx(0.005)
    msg0 = wire(mavlink.MAVLink_hil_actuator_controls_message(5000, [0.0] * 16, 0, 0))
    assert not channels.decode_hil_actuator_controls(msg0).lockstep
    # unused PWM channels decode to neutral
    assert channels.controls_from_pwm([0, 65535, 1500, 1500, 0, 65535, 2000])[:7].tolist() == \
        [0.0, 0.0, 0.5, 0.5, 0.0, 0.0, 1.0]


def elastic_sample(nb, nt, time_s=4.0):
    rng = np.random.default_rng(7)
    f = lambda n: rng.normal(size=n)  # noqa: E731
    return ElasticSample(time_s=time_s, q_r=f(nb), q_l=f(nb), xi_r=f(nt), xi_l=f(nt), s_r=f(nb), s_l=f(nb),
                         eta_r=f(nt), eta_l=f(nt), tip_deflection_r_m=-1.5, tip_deflection_l_m=-1.4,
                         tip_twist_r_rad=0.02, tip_twist_l_rad=0.01, tip_accel_z_r_m_s2=0.5,
                         root_bending_moment_l_nm=1234.0)


@pytest.mark.parametrize("nb,nt", [(2, 2), (3, 1), (1, 0), (10, 10)])
def test_elastic_round_trip_any_mode_count(nb, nt):
    sample = elastic_sample(nb, nt)
    msgs = [wire(m) for m in elastic.encode_elastic(sample)]
    n_floats = 10 + 4 * (nb + nt)
    assert len(msgs) == math.ceil(n_floats / 58)
    assert [m.array_id for m in msgs] == list(range(len(msgs)))
    assert all(m.name == "ELASTIC" and m.time_usec == 4000000 for m in msgs)
    # layout by hand: header, then q_r, q_l, xi_r, xi_l, s_r, s_l, eta_r, eta_l
    flat = np.concatenate([m.data for m in msgs])
    assert flat[0] == nb and flat[1] == nt and flat[2] == np.float32(-1.5)
    assert flat[9] == np.float32(1234.0)
    np.testing.assert_allclose(flat[10:10 + nb], sample.q_r, rtol=1e-6)
    np.testing.assert_allclose(flat[10 + 2 * nb:10 + 2 * nb + nt], sample.xi_r, rtol=1e-6)
    np.testing.assert_allclose(flat[n_floats - nt:n_floats], sample.eta_l, rtol=1e-6)
    assert len(elastic.elastic_layout(nb, nt)) == n_floats
    dec = elastic.ElasticDecoder()
    out = [dec.feed(m) for m in msgs]
    assert all(o is None for o in out[:-1])
    back = out[-1]
    for name, _ in elastic.ELASTIC_ARRAYS:
        np.testing.assert_allclose(getattr(back, name), getattr(sample, name), rtol=1e-6)
    assert back.tip_twist_r_rad == pytest.approx(0.02, rel=1e-6)


def test_elastic_rejects_inconsistent_sample():
    s = elastic_sample(2, 2)
    bad = ElasticSample(**{**s.__dict__, "s_l": np.zeros(3)})
    with pytest.raises(ValueError, match="s_l"):
        elastic.encode_elastic(bad)
