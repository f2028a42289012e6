"""Simulator samples -> MAVLink messages, in wire units. The only place where
degE7, mm, cm/s, cdeg and mG appear. Field meanings: docs/hil-contract.md.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

# HIL_SENSOR fields_updated groups (each used only when all its bits are set)
ACCEL, GYRO, MAG, BARO, DIFF_PRESSURE = 0x7, 0x38, 0x1C0, 0x1A00, 0x400
SENSOR_FIELDS = ACCEL | GYRO | MAG | BARO        # 0x1BFF, as jMAVSim sends
MODE_FLAG_SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED          # 128
G_MG = 1000.0 / 9.80665

HilSensor = mavlink.MAVLink_hil_sensor_message
HilGps = mavlink.MAVLink_hil_gps_message
HilState = mavlink.MAVLink_hil_state_quaternion_message
HilRc = mavlink.MAVLink_hil_rc_inputs_raw_message
ManualControl = mavlink.MAVLink_manual_control_message
SystemTime = mavlink.MAVLink_system_time_message
Heartbeat = mavlink.MAVLink_heartbeat_message


def hil_sensor(time_usec: int, imu, sensor_id: int = 0, fields: int = SENSOR_FIELDS):
    a, g, m = imu.accel_frd_m_s2, imu.gyro_frd_rad_s, imu.mag_frd_ga
    return HilSensor(time_usec, a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2],
                     imu.abs_pressure_hpa, 0.0, imu.pressure_alt_m, imu.temperature_c,
                     fields, sensor_id)


def _i16(x: float) -> int:
    return max(-32768, min(32767, int(round(x))))


def hil_gps(time_usec: int, gps):
    vn, ve, vd = gps.vel_ned_m_s
    ground = math.hypot(vn, ve)
    cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000 if ground > 0.1 else 65535
    return HilGps(time_usec, gps.fix_type, int(round(gps.lat_deg * 1e7)), int(round(gps.lon_deg * 1e7)),
                  int(round(gps.alt_m * 1000)), min(65535, int(round(gps.eph_m * 100))),
                  min(65535, int(round(gps.epv_m * 100))), min(65535, int(round(ground * 100))),
                  _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), cog, gps.satellites, 0, 0)


def hil_state_quaternion(time_usec: int, sim):
    x = sim.x
    lat, lon, alt = sim.geo.ned_to_geodetic(x[0], x[1], x[2])
    f = sim.specific_force_frd_m_s2()
    speed = math.sqrt(x[3] ** 2 + x[4] ** 2 + x[5] ** 2) * 100
    return HilState(time_usec, [x[6], x[7], x[8], x[9]], x[10], x[11], x[12],
                    int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                    _i16(x[3] * 100), _i16(x[4] * 100), _i16(x[5] * 100),
                    min(65535, int(speed)), min(65535, int(speed)),
                    _i16(f[0] * G_MG), _i16(f[1] * G_MG), _i16(f[2] * G_MG))


def rc_inputs_raw(time_usec: int, pulses_us: list[int]):
    ch = (list(pulses_us) + [0] * 12)[:12]
    return HilRc(time_usec, *ch, 255)


def manual_control(target: int, roll: float, pitch: float, throttle: float, yaw: float):
    """Sticks -1..1 (throttle 0..1) as MANUAL_CONTROL x=pitch, y=roll, z=throttle, r=yaw."""
    return ManualControl(target, int(pitch * 1000), int(roll * 1000), int(throttle * 1000),
                         int(yaw * 1000), 0)


def heartbeat(type_=mavlink.MAV_TYPE_GENERIC, autopilot=mavlink.MAV_AUTOPILOT_INVALID,
              base_mode=0, state=mavlink.MAV_STATE_ACTIVE):
    return Heartbeat(type_, autopilot, base_mode, 0, state, 3)
