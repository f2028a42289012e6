"""ArduPilot's JSON SITL wire (`--model JSON`, libraries/SITL/SIM_JSON.cpp): the only
place with its packet layout.

ArduPilot -> us, one UDP datagram a frame, little-endian (SIM_JSON.h):
  servo_packet_16: uint16 magic 18458, uint16 frame_rate (Hz), uint32 frame_count, uint16 pwm[16]  (40 B)
  servo_packet_32: uint16 magic 29569, same header, uint16 pwm[32] (72 B; SERVO_32_ENABLE = 1)
us -> ArduPilot, one JSON object a frame, framed by a newline before and after. Its parser is
strstr/sscanf, not JSON: `"key":[a,b,c]` with no space after the colon, every key spelled once.
Fields (SIM_JSON.cpp's keytable), named by their frame as ArduPilot names them:
  timestamp (s, must advance by 0..0.1 s a frame: a step back reads as a physics reset),
  imu.gyro (rad/s, body FRD), imu.accel_body (specific force, m/s^2, body FRD: -g on z at rest),
  position (m, NED from home), velocity (m/s, NED), quaternion [w, x, y, z] body to NED;
  optional rng_1..rng_6 (rangefinder distances, m; we send rng_1 from the ground model).
  This version reads no battery and no wind velocity (its windvane fields are a sailboat's vane).
"""
from __future__ import annotations

import math
import struct
from typing import NamedTuple

MAGIC_16, MAGIC_32 = 18458, 29569
_HEADER = struct.Struct("<HHI")
_LAYOUT = {MAGIC_16: struct.Struct("<HHI16H"), MAGIC_32: struct.Struct("<HHI32H")}
MAX_STEP_S = 0.1              # ArduPilot's clock advances only for 0 < step < 0.1 s


class BadPacket(ValueError):
    """A datagram that is not a servo packet; the message says why, in a few words.
    `kind`: short, magic or length."""

    def __init__(self, kind: str, why: str):
        super().__init__(why)
        self.kind = kind


class ServoPacket(NamedTuple):
    """One frame's outputs from ArduPilot."""
    frame_rate_hz: int        # ArduPilot's physics rate (SIM_RATE_HZ, 1200 by default for copter)
    frame_count: int          # advances by one for each state line ArduPilot accepted
    pwm_us: tuple             # SERVO1.. outputs, microseconds (16 or 32 of them)


def parse_servo(data: bytes) -> ServoPacket:
    """A servo packet of either layout; BadPacket for a wrong magic or length."""
    if len(data) < _HEADER.size:
        raise BadPacket("short", f"{len(data)} bytes, shorter than a servo packet header")
    magic = _HEADER.unpack_from(data)[0]
    layout = _LAYOUT.get(magic)
    if layout is None:
        raise BadPacket("magic", f"magic {magic}, expected {MAGIC_16} (16 channels) or {MAGIC_32} (32)")
    if len(data) != layout.size:
        raise BadPacket("length", f"{len(data)} bytes with magic {magic}, expected {layout.size}")
    v = layout.unpack(data)
    return ServoPacket(v[1], v[2], v[3:])


def servo_packet(frame_rate_hz: int, frame_count: int, pwm_us) -> bytes:
    """The bytes ArduPilot sends (16 or 32 outputs): for tests and stand-ins."""
    n = len(pwm_us)
    if n not in (16, 32):
        raise ValueError(f"a servo packet holds 16 or 32 outputs, got {n}")
    magic = MAGIC_16 if n == 16 else MAGIC_32
    return _LAYOUT[magic].pack(magic, frame_rate_hz, frame_count, *pwm_us)


# %-formatting: one call, no dict or list built. 9 significant digits keep a float32 exact;
# the timestamp gets microseconds (ArduPilot keeps time in us).
_LINE = ('\n{"timestamp":%.6f,"imu":{"gyro":[%.9g,%.9g,%.9g],"accel_body":[%.9g,%.9g,%.9g]},'
         '"position":[%.9g,%.9g,%.9g],"velocity":[%.9g,%.9g,%.9g],"quaternion":[%.9g,%.9g,%.9g,%.9g]')


def state_line(t_s: float, gyro_frd_rad_s, accel_frd_m_s2, pos_ned_m, vel_ned_m_s, q_ned_frd,
               rng_1_m: float | None = None) -> bytes:
    """One state line, newline before and after; rng_1_m: the rangefinder, None: none."""
    g, a, p, v, q = gyro_frd_rad_s, accel_frd_m_s2, pos_ned_m, vel_ned_m_s, q_ned_frd
    s = _LINE % (t_s, g[0], g[1], g[2], a[0], a[1], a[2], p[0], p[1], p[2], v[0], v[1], v[2],
                 q[0], q[1], q[2], q[3])
    if rng_1_m is not None:
        s += ',"rng_1":%.4f' % rng_1_m
    return (s + "}\n").encode()


def rangefinder_m(pos_ned_m, q_ned_frd, max_m: float = 40.0) -> float:
    """Distance along the body's down axis to flat ground at down = 0 (m); inf when the
    beam misses it (tilted past 60 deg) or it is beyond max_m: ArduPilot's own SITL
    rangefinder says "no reading" so, and its driver reads inf as nothing measured."""
    w, x, y, z = q_ned_frd
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)       # body z against NED down
    if cos_tilt < 0.5:
        return math.inf
    r = max(0.0, -pos_ned_m[2]) / cos_tilt
    return r if r <= max_m else math.inf

