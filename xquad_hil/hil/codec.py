"""Simulator samples -> MAVLink messages, in wire units. The only place where
degE7, mm, cm/s, cdeg and mG appear. Field meanings: docs/hil-contract.md.
"""
from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import common as mavlink

from ..link import fastpath
from ..sim.environment import G0_M_S2
from ..sim.frames import euler_from_quat

# HIL_SENSOR fields_updated groups (each used only when all its bits are set)
ACCEL, GYRO, MAG, BARO, DIFF_PRESSURE = 0x7, 0x38, 0x1C0, 0x1A00, 0x400
SENSOR_FIELDS = ACCEL | GYRO | MAG | BARO        # 0x1BFF, as jMAVSim sends
MODE_FLAG_SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED          # 128
G_MG = 1000.0 / G0_M_S2

HilSensor = fastpath.HilSensor                    # pymavlink's messages, framed faster
HilGps = mavlink.MAVLink_hil_gps_message
HilState = fastpath.HilStateQuaternion
HilRc = mavlink.MAVLink_hil_rc_inputs_raw_message
ManualControl = mavlink.MAVLink_manual_control_message
SystemTime = mavlink.MAVLink_system_time_message
Heartbeat = mavlink.MAVLink_heartbeat_message


# -- one rounding, two placements: a sample's wire values, whether they then become bytes
# (the HIL messages below) or go straight to a controller in this process (control/direct.py)
_F32 = {n: struct.Struct(f"<{n}f") for n in (4, 13, 58)}   # the common lengths; others added once
_F32_13 = _F32[13]


def f32(values) -> tuple:
    """Each value rounded to float32, as a MAVLink float field carries it."""
    s = _F32.get(len(values))
    if s is None:
        s = _F32[len(values)] = struct.Struct(f"<{len(values)}f")
    return s.unpack(s.pack(*values))


def imu_wire(imu) -> tuple:
    """HIL_SENSOR's float fields of an ImuSample, float32: xacc..zacc (m/s^2), xgyro..zgyro
    (rad/s), xmag..zmag (G), abs_pressure (hPa), diff_pressure, pressure_alt (m), temperature (C)."""
    a, g, m = imu.accel_frd_m_s2, imu.gyro_frd_rad_s, imu.mag_frd_ga
    return _F32_13.unpack(_F32_13.pack(a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2],
                                       imu.abs_pressure_hpa, 0.0, imu.pressure_alt_m, imu.temperature_c))


def hil_sensor(time_usec: int, imu, sensor_id: int = 0, fields: int = SENSOR_FIELDS):
    return HilSensor(time_usec, *imu_wire(imu), fields, sensor_id)



def hil_sensor_wire(m) -> tuple:
    """A received HIL_SENSOR's float fields, in imu_wire's order."""
    return (m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro, m.xmag, m.ymag, m.zmag,
            m.abs_pressure, m.diff_pressure, m.pressure_alt, m.temperature)


def _i16(x: float) -> int:
    return max(-32768, min(32767, int(round(x))))


def gps_wire(gps) -> tuple:
    """HIL_GPS's fields after time_usec (fix_type, lat/lon degE7, alt mm, eph/epv cm,
    vel cm/s, vn/ve/vd cm/s, cog cdeg, satellites) of a GpsSample."""
    vn, ve, vd = gps.vel_ned_m_s
    ground = math.hypot(vn, ve)
    cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000 if ground > 0.1 else 65535
    return (gps.fix_type, int(round(gps.lat_deg * 1e7)), int(round(gps.lon_deg * 1e7)),
            int(round(gps.alt_m * 1000)), min(65535, int(round(gps.eph_m * 100))),
            min(65535, int(round(gps.epv_m * 100))), min(65535, int(round(ground * 100))),
            _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), cog, gps.satellites)


def hil_gps(time_usec: int, gps):
    return HilGps(time_usec, *gps_wire(gps), 0, 0)


def hil_gps_wire(m) -> tuple:
    """A received HIL_GPS's fields, in gps_wire's order."""
    return (m.fix_type, m.lat, m.lon, m.alt, m.eph, m.epv, m.vel, m.vn, m.ve, m.vd, m.cog,
            m.satellites_visible)



def gps_si(w) -> tuple:
    """gps_wire's values in SI: lat, lon (deg), alt (m), (vn, ve, vd) (m/s), eph, epv (m),
    fix type, satellites."""
    return (w[1] * 1e-7, w[2] * 1e-7, w[3] * 1e-3, (w[7] * 0.01, w[8] * 0.01, w[9] * 0.01), w[4] * 0.01,
            w[5] * 0.01, w[0], w[11])


def state_wire(truth) -> tuple:
    """The true state for a truth-fed controller, float32 as ODOMETRY carries it:
    x, y, z (NED m), q (w, x, y, z), vx, vy, vz (NED m/s), rollspeed..yawspeed (FRD rad/s)."""
    p, v, q, w = truth.pos_ned_m, truth.vel_ned_m_s, truth.q_ned_frd, truth.omega_frd_rad_s
    return _F32_13.unpack(_F32_13.pack(p[0], p[1], p[2], q[0], q[1], q[2], q[3], v[0], v[1], v[2],
                                       w[0], w[1], w[2]))



def odometry(time_usec: int, w):
    """state_wire's values as ODOMETRY: frame and velocity in local NED, rates in body FRD."""
    return mavlink.MAVLink_odometry_message(
        time_usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED, w[0], w[1], w[2],
        [w[3], w[4], w[5], w[6]], w[7], w[8], w[9], w[10], w[11], w[12], [math.nan] * 21,
        [math.nan] * 21, 0, mavlink.MAV_ESTIMATOR_TYPE_UNKNOWN, 100)


def odometry_wire(m) -> tuple:
    q = m.q
    return (m.x, m.y, m.z, q[0], q[1], q[2], q[3], m.vx, m.vy, m.vz, m.rollspeed, m.pitchspeed,
            m.yawspeed)


REF_TYPE_MASK = 0                  # position, velocity, acceleration, yaw and yaw rate all used
REF_NONE_MASK = 0x0DFF             # every field ignored: no reference now


def reference_wire(ref) -> tuple:
    """A Reference, float32 as SET_POSITION_TARGET_LOCAL_NED carries it: x, y, z, vx, vy, vz,
    afx, afy, afz (NED), yaw, yaw_rate."""
    p, v, a = ref.pos_ned_m, ref.vel_ned_m_s, ref.acc_ned_m_s2
    return struct.unpack("<11f", struct.pack("<11f", p[0], p[1], p[2], v[0], v[1], v[2], a[0], a[1],
                                             a[2], ref.yaw_rad, ref.yaw_rate_rad_s))



def position_target(time_boot_ms: int, target: int, w):
    """reference_wire's values as SET_POSITION_TARGET_LOCAL_NED (all fields used); w None:
    no reference now (every field ignored)."""
    if w is None:
        return mavlink.MAVLink_set_position_target_local_ned_message(
            time_boot_ms, target, 1, mavlink.MAV_FRAME_LOCAL_NED, REF_NONE_MASK, *([0.0] * 11))
    return mavlink.MAVLink_set_position_target_local_ned_message(
        time_boot_ms, target, 1, mavlink.MAV_FRAME_LOCAL_NED, REF_TYPE_MASK, *w)


def position_target_wire(m) -> tuple | None:
    """A received SET_POSITION_TARGET_LOCAL_NED's values in reference_wire's order (None: none)."""
    if m.type_mask == REF_NONE_MASK:
        return None
    return (m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.yaw, m.yaw_rate)


controls_wire = f32       # a controller's rotor commands as HIL_ACTUATOR_CONTROLS carries them


def hil_state_quaternion(time_usec: int, truth):
    """Ground truth (a Truth sample) as HIL_STATE_QUATERNION."""
    vn, ve, vd = truth.vel_ned_m_s
    w, f = truth.omega_frd_rad_s, truth.specific_force_frd_m_s2
    speed = min(65535, int(math.sqrt(vn * vn + ve * ve + vd * vd) * 100))
    return HilState(time_usec, list(truth.q_ned_frd), w[0], w[1], w[2],
                    int(round(truth.lat_deg * 1e7)), int(round(truth.lon_deg * 1e7)),
                    int(round(truth.alt_m * 1000)), _i16(vn * 100), _i16(ve * 100), _i16(vd * 100),
                    speed, speed, _i16(f[0] * G_MG), _i16(f[1] * G_MG), _i16(f[2] * G_MG))


# -- wire units -> SI (decoding what others send) -------------------------------------
def geodetic(m) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m) of any message with lat/lon degE7 and alt mm."""
    return m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3


def velocity_ned_m_s(m) -> tuple[float, float, float]:
    """(north, east, down) m/s of a message with vx/vy/vz in cm/s (HIL_STATE_QUATERNION,
    GLOBAL_POSITION_INT)."""
    return m.vx * 0.01, m.vy * 0.01, m.vz * 0.01


def specific_force_frd_m_s2(m) -> tuple[float, float, float]:
    """HIL_STATE_QUATERNION's xacc/yacc/zacc (mG) in m/s^2."""
    return m.xacc / G_MG, m.yacc / G_MG, m.zacc / G_MG


def sticks_from_pulses(ch) -> tuple:
    """Receiver pulses (us) of channels 1-5 (aileron, elevator, throttle, rudder, aux; aux 0 =
    absent) as (roll, pitch, throttle, yaw, aux): roll, pitch, yaw -1..1, throttle 0..1,
    aux -1..1 or None."""
    return ((ch[0] - 1500) / 500, (ch[1] - 1500) / 500, (ch[2] - 1000) / 1000,
            (ch[3] - 1500) / 500, None if ch[4] == 0 else (ch[4] - 1500) / 500)


def sticks_from_rc(m) -> tuple[float, float, float, float]:
    """HIL_RC_INPUTS_RAW channels 1-4 (us) as (roll, pitch, throttle, yaw) sticks."""
    return ((m.chan1_raw - 1500) / 500, (m.chan2_raw - 1500) / 500, (m.chan3_raw - 1000) / 1000,
            (m.chan4_raw - 1500) / 500)


def _unit(v: float, lo: float = -1.0) -> float:
    return lo if v < lo else 1.0 if v > 1.0 else v


def sticks_from_manual_control(m) -> tuple[float, float, float, float]:
    """MANUAL_CONTROL as (roll, pitch, throttle, yaw) sticks (pitch positive = nose up).

    x is the pitch stick, forward (+1000) = nose down, as on a transmitter and in
    QGroundControl's virtual joystick; y roll (right +), z throttle 0..1000, r yaw
    (right +). Out-of-range values are clamped."""
    return (_unit(m.y * 1e-3), _unit(-m.x * 1e-3), _unit(m.z * 1e-3, 0.0), _unit(m.r * 1e-3))


def rc_inputs_raw(time_usec: int, pulses_us: list[int]):
    ch = (list(pulses_us) + [0] * 12)[:12]
    return HilRc(time_usec, *ch, 255)


def manual_control(target: int, roll: float, pitch: float, throttle: float, yaw: float):
    """Sticks -1..1 (throttle 0..1, pitch positive = nose up) as MANUAL_CONTROL: x pitch
    stick (forward = nose down, so x = -pitch), y roll, z throttle 0..1000, r yaw."""
    return ManualControl(target, int(round(-pitch * 1000)), int(round(roll * 1000)),
                         int(round(throttle * 1000)), int(round(yaw * 1000)), 0)


def heartbeat(type_=mavlink.MAV_TYPE_GENERIC, autopilot=mavlink.MAV_AUTOPILOT_INVALID,
              base_mode=0, state=mavlink.MAV_STATE_ACTIVE):
    return Heartbeat(type_, autopilot, base_mode, 0, state, 3)


# -- what a ground station sees (the GCS face, `gcs.py`) --------------------------------
def _cdeg_heading(yaw_rad: float) -> int:
    return int(round(math.degrees(yaw_rad) % 360.0 * 100)) % 36000


def vehicle_heartbeat(base_mode: int, system_status: int):
    """The emulated vehicle as a ground station sees it: a quadrotor, generic autopilot."""
    return Heartbeat(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, base_mode, 0,
                     system_status, 3)


def attitude(time_boot_ms: int, truth):
    """ATTITUDE: ZYX Euler angles (rad) of q_ned_frd and body rates (rad/s, FRD)."""
    roll, pitch, yaw = euler_from_quat(truth.q_ned_frd)
    p, q, r = truth.omega_frd_rad_s
    return mavlink.MAVLink_attitude_message(time_boot_ms, roll, pitch, yaw, p, q, r)


def global_position_int(time_boot_ms: int, truth):
    """GLOBAL_POSITION_INT: lat/lon degE7, alt and height above home (mm), velocity cm/s."""
    vn, ve, vd = truth.vel_ned_m_s
    yaw = euler_from_quat(truth.q_ned_frd)[2]
    return mavlink.MAVLink_global_position_int_message(
        time_boot_ms, int(round(truth.lat_deg * 1e7)), int(round(truth.lon_deg * 1e7)),
        int(round(truth.alt_m * 1000)), int(round(-truth.pos_ned_m[2] * 1000)),
        _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), _cdeg_heading(yaw))


def local_position_ned(time_boot_ms: int, truth):
    x, y, z = truth.pos_ned_m
    vn, ve, vd = truth.vel_ned_m_s
    return mavlink.MAVLink_local_position_ned_message(time_boot_ms, x, y, z, vn, ve, vd)


def vfr_hud(truth, throttle: float):
    """VFR_HUD: air and ground speed (m/s), heading (deg), throttle 0..1 as %, alt (m), climb."""
    vn, ve, vd = truth.vel_ned_m_s
    wn, we, wd = truth.wind_ned_m_s
    air = math.sqrt((vn - wn) ** 2 + (ve - we) ** 2 + (vd - wd) ** 2)
    heading = int(math.degrees(euler_from_quat(truth.q_ned_frd)[2]) % 360.0) % 360
    return mavlink.MAVLink_vfr_hud_message(air, math.hypot(vn, ve), heading,
                                           int(round(max(0.0, min(1.0, throttle)) * 100)),
                                           truth.alt_m, -vd)


def gps_raw_int(time_usec: int, truth, satellites: int = 10, hdop: float = 0.8):
    """GPS_RAW_INT from truth (a KK-2 has no GPS: the map shows where the vehicle is)."""
    vn, ve, vd = truth.vel_ned_m_s
    ground = math.hypot(vn, ve)
    cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000 if ground > 0.1 else 65535
    return mavlink.MAVLink_gps_raw_int_message(
        time_usec, mavlink.GPS_FIX_TYPE_3D_FIX, int(round(truth.lat_deg * 1e7)),
        int(round(truth.lon_deg * 1e7)), int(round(truth.alt_m * 1000)), int(round(hdop * 100)),
        int(round(hdop * 100)), min(65535, int(round(ground * 100))), cog, satellites)


def sys_status(present: int, enabled: int, health: int, battery=None):
    """SYS_STATUS with the sensor bit masks; the pack's voltage (mV), current (cA) and charge left
    (%) from battery_wire's values, or unknown without a battery model."""
    mv, ca, pct = 65535, -1, -1
    if battery is not None:
        cells, ca, _, pct = battery
        mv = min(sum(c for c in cells if c != UNKNOWN_CELL_MV), 65534)
    return mavlink.MAVLink_sys_status_message(present, enabled, health, 0, mv, ca, pct, 0, 0, 0, 0, 0, 0)


UNKNOWN_CELL_MV = 65535             # BATTERY_STATUS: a cell not there
SIM_BATTERY_ID = 0


def battery_wire(b) -> tuple:
    """BATTERY_STATUS's values of a sim BatteryState: cell voltages (mV, 10 of them: each working
    cell's share of the terminal voltage, a failed one 0, the rest unknown), current (cA),
    consumed (mAh), remaining (%)."""
    n = b.cells + b.failed_cells
    cell_mv = min(int(round(b.voltage_v * 1000.0 / b.cells)), 65534) if b.cells else 0
    cells = [cell_mv] * b.cells + [0] * b.failed_cells + [UNKNOWN_CELL_MV] * (10 - n)
    return (tuple(cells[:10]), int(round(b.current_a * 100.0)), int(round(b.consumed_mah)),
            max(0, min(100, int(round(b.remaining_pct)))))


def battery_status(w, charge_state: int = mavlink.MAV_BATTERY_CHARGE_STATE_OK):
    """BATTERY_STATUS from battery_wire's values (the simulator's pack, id 0, LiPo, for the flight)."""
    cells, ca, mah, pct = w
    return mavlink.MAVLink_battery_status_message(
        SIM_BATTERY_ID, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, list(cells),
        ca, mah, -1, pct, 0, charge_state, [0, 0, 0, 0], 0, 0)


def battery_status_wire(m) -> tuple:
    """A received BATTERY_STATUS's battery_wire values."""
    return tuple(m.voltages), m.current_battery, m.current_consumed, m.battery_remaining


def autopilot_version(capabilities: int, uid: int = 0):
    return mavlink.MAVLink_autopilot_version_message(capabilities, 0, 0, 0, 0, [0] * 8, [0] * 8,
                                                     [0] * 8, 0, 0, uid)



def rc_channels(m) -> tuple:
    """A received HIL_RC_INPUTS_RAW's channels 1-5 (us)."""
    return (m.chan1_raw, m.chan2_raw, m.chan3_raw, m.chan4_raw, m.chan5_raw)


# -- text -------------------------------------------------------------------------------
STATUSTEXT_BYTES = 50     # one STATUSTEXT's text; a longer one goes in chunks (MAVLink 2 id, chunk_seq)


def text_wire(text: str) -> str:
    """A text as STATUSTEXT carries it: whole, up to 255 chunks of 50 bytes."""
    return text.encode()[:STATUSTEXT_BYTES * 255 - 1].decode(errors="ignore")


def statustexts(severity: int, text: str, text_id: int) -> list:
    """STATUSTEXT messages carrying `text` whole: one with id 0 when it fits, else chunks of
    50 bytes with id `text_id` (1-65535), the last shorter than 50 (empty if need be), as
    MAVLink 2 sends long texts. At most 255 chunks (chunk_seq is a byte)."""
    b = text_wire(text).encode()
    if len(b) <= STATUSTEXT_BYTES:
        return [mavlink.MAVLink_statustext_message(severity, b)]
    chunks = [b[i:i + STATUSTEXT_BYTES] for i in range(0, len(b), STATUSTEXT_BYTES)]
    if len(chunks[-1]) == STATUSTEXT_BYTES:
        chunks.append(b"")
    return [mavlink.MAVLink_statustext_message(severity, c, text_id, i) for i, c in enumerate(chunks)]


class TextJoiner:
    """A sender's chunked STATUSTEXT joined again: `feed(src, msg)` returns the whole text when
    it is complete, else None. A chunk out of order drops the text it belonged to (counted)."""

    def __init__(self):
        self._parts: dict[tuple, list[bytes]] = {}
        self.dropped = 0

    def feed(self, src, msg) -> str | None:
        text_id = getattr(msg, "id", 0)
        t = msg.text
        raw = (t if isinstance(t, (bytes, bytearray)) else t.encode()).split(b"\0", 1)[0]
        if not text_id:
            return raw.decode(errors="replace")
        key = (src, text_id)
        parts = self._parts.setdefault(key, [])
        if msg.chunk_seq != len(parts):
            self.dropped += 1
            del self._parts[key]
            if msg.chunk_seq != 0:
                return None
            parts = self._parts[key] = []
        parts.append(raw)
        if len(raw) < STATUSTEXT_BYTES:
            del self._parts[key]
            return b"".join(parts).decode(errors="replace")
        return None
