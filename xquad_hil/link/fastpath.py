"""Fast framing for the messages of every step: HIL_SENSOR and HIL_STATE_QUATERNION out,
HIL_ACTUATOR_CONTROLS in.

pymavlink packs through a header object, a CRC object and per-field struct calls, and
decodes any message through a generic loop that builds it field by field: about 15 us of
Python per lockstep step in a warm loop, several times that when the step runs cold after
a sleep. Here each of the three has one precomputed struct and one CRC call, and builds
exactly the bytes pymavlink builds (from the link's `MAVLink` object: its ids, its sequence
numbers) and the same message, a subclass of pymavlink's own (tests/link/test_fastpath.py
holds both side by side).

Unsigned MAVLink 2 only: a signing link packs through pymavlink (`pack` falls back), and
`Link` does not call `take_actuators` for it. A frame that is not a whole, well-formed
HIL_ACTUATOR_CONTROLS with a good CRC is left to pymavlink, which counts the bad ones.
"""
from __future__ import annotations

import struct

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import common as mavlink

MAGIC_V2 = 0xFD
HEADER_LEN = 10
_HEADER = struct.Struct("<BBBBBBBHB")          # magic, len, incompat, compat, seq, sys, comp, id (24 bit)
_CRC = struct.Struct("<H")


def frame(mav, msg_id: int, crc_extra: bytes, payload: bytes) -> bytes:
    """An unsigned MAVLink 2 frame from `mav`'s ids and sequence number, as pymavlink's
    `_pack` builds it: trailing zero bytes of the payload cut (one byte at least kept)."""
    p = payload.rstrip(b"\0") or payload[:1]
    body = _HEADER.pack(MAGIC_V2, len(p), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                        msg_id & 0xFFFF, msg_id >> 16) + p
    return body + _CRC.pack(mcrf4xx(body[1:] + crc_extra))


class _Light:
    """What pymavlink's message constructor sets on each instance that is the same for all
    of them, held by the class. `pack` frames it here, or through pymavlink when signing or
    for MAVLink 1; after a fast pack only `get_msgbuf()` tells the frame (its header,
    payload and CRC stay the constructor's)."""
    _payload = _crc = _link_id = _instances = None
    _signed = False
    _msgbuf = b""

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        cls._type, cls._fieldnames = cls.msgname, cls.fieldnames
        cls._instance_field, cls._instance_offset = cls.instance_field, cls.instance_offset
        cls._header = mavlink.MAVLink_header(cls.id)       # replaced, never changed, by pymavlink's _pack
        cls._id = cls.id             # the message id (an instance's `id` is HIL_SENSOR's sensor id field)


class HilSensor(_Light, mavlink.MAVLink_hil_sensor_message):
    """HIL_SENSOR, packed in one struct call (same constructor and fields as pymavlink's)."""
    _wire = mavlink.MAVLink_hil_sensor_message.unpacker.pack
    _extra = bytes((mavlink.MAVLink_hil_sensor_message.crc_extra,))

    def __init__(self, *values):
        """pymavlink's fields in its constructor's order (`fieldnames`): time_usec (us), xacc, yacc,
        zacc (m/s^2), xgyro.. (rad/s), xmag.. (gauss), abs_pressure, diff_pressure (hPa),
        pressure_alt (m), temperature (degC), fields_updated, and id (the sensor's, default 0)."""
        if len(values) == 15:
            values = (*values, 0)
        elif len(values) != 16:
            raise TypeError(f"HIL_SENSOR takes 15 or 16 fields, got {len(values)}")
        self.__dict__ = dict(zip(self.fieldnames, values))

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        if force_mavlink1 or mav.signing.sign_outgoing:
            return mavlink.MAVLink_hil_sensor_message.pack(self, mav, force_mavlink1)
        self._msgbuf = buf = frame(mav, self._id, self._extra, self._wire(
            self.time_usec, self.xacc, self.yacc, self.zacc, self.xgyro, self.ygyro, self.zgyro,
            self.xmag, self.ymag, self.zmag, self.abs_pressure, self.diff_pressure, self.pressure_alt,
            self.temperature, self.fields_updated, self.id))
        return buf


class HilStateQuaternion(_Light, mavlink.MAVLink_hil_state_quaternion_message):
    """HIL_STATE_QUATERNION, packed in one struct call (same constructor and fields)."""
    _wire = mavlink.MAVLink_hil_state_quaternion_message.unpacker.pack
    _extra = bytes((mavlink.MAVLink_hil_state_quaternion_message.crc_extra,))

    def __init__(self, *values):
        """pymavlink's fields in its constructor's order (`fieldnames`): time_usec (us),
        attitude_quaternion [w, x, y, z], rollspeed.. (rad/s), lat, lon (degE7), alt (mm), vx, vy,
        vz (cm/s), ind_airspeed, true_airspeed (cm/s), xacc, yacc, zacc (mG)."""
        if len(values) != 16:
            raise TypeError(f"HIL_STATE_QUATERNION takes 16 fields, got {len(values)}")
        self.__dict__ = dict(zip(self.fieldnames, values))

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        if force_mavlink1 or mav.signing.sign_outgoing:
            return mavlink.MAVLink_hil_state_quaternion_message.pack(self, mav, force_mavlink1)
        q = self.attitude_quaternion
        self._msgbuf = buf = frame(mav, self._id, self._extra, self._wire(
            self.time_usec, q[0], q[1], q[2], q[3], self.rollspeed, self.pitchspeed, self.yawspeed,
            self.lat, self.lon, self.alt, self.vx, self.vy, self.vz, self.ind_airspeed, self.true_airspeed,
            self.xacc, self.yacc, self.zacc))
        return buf


# -- HIL_ACTUATOR_CONTROLS in ---------------------------------------------------------------
_ACT = mavlink.MAVLink_hil_actuator_controls_message
ACTUATOR_ID = _ACT.id
_ACT_SIZE = _ACT.unpacker.size                  # 81: time_usec, flags, controls[16], mode
_ACT_UNPACK = _ACT.unpacker.unpack
_ACT_EXTRA = bytes((_ACT.crc_extra,))
_ACT_ID_BYTES = bytes((ACTUATOR_ID & 0xFF, (ACTUATOR_ID >> 8) & 0xFF, ACTUATOR_ID >> 16))
_ZEROS = bytes(_ACT_SIZE)
_new = object.__new__


class ActuatorControls(_ACT):
    """A HIL_ACTUATOR_CONTROLS decoded from its frame without pymavlink's generic decoder:
    the same fields, msgbuf, header, payload and CRC as pymavlink's message (read from the
    frame when asked)."""
    _type, _fieldnames = _ACT.msgname, _ACT.fieldnames
    _instance_field, _instance_offset = _ACT.instance_field, _ACT.instance_offset
    _signed, _link_id, _instances = False, None, None

    @property
    def _header(self):
        b = self._msgbuf
        return mavlink.MAVLink_header(ACTUATOR_ID, b[2], b[3], b[1], b[4], b[5], b[6])

    @property
    def _payload(self):
        return self._msgbuf[6:-2]         # pymavlink's own slice, kept as it is

    @property
    def _crc(self) -> int:
        b = self._msgbuf
        return b[-2] | b[-1] << 8

    def get_msgId(self) -> int:
        return ACTUATOR_ID

    def get_srcSystem(self) -> int:
        return self._msgbuf[5]

    def get_srcComponent(self) -> int:
        return self._msgbuf[6]

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        """Sent on (not the usual way): packed by pymavlink as a message of its own."""
        return _ACT(self.time_usec, self.controls, self.mode, self.flags).pack(mav, force_mavlink1)


def take_actuators(data: bytes, out: list) -> int:
    """Decode the whole, unsigned HIL_ACTUATOR_CONTROLS frames with a good CRC at the start
    of `data` onto `out`; returns where the first other byte starts (len(data): all taken)."""
    i, n = 0, len(data)
    while n - i >= HEADER_LEN + 2 and data[i] == MAGIC_V2 and data[i + 2] == 0 \
            and data[i + 7:i + 10] == _ACT_ID_BYTES:
        plen = data[i + 1]
        end = i + HEADER_LEN + plen + 2
        if end > n or plen > _ACT_SIZE or plen == 0:
            break
        if mcrf4xx(data[i + 1:end - 2] + _ACT_EXTRA) != data[end - 2] | data[end - 1] << 8:
            break                                  # pymavlink reads it and counts it bad
        t = _ACT_UNPACK(data[i + HEADER_LEN:end - 2] + _ZEROS[plen:] if plen < _ACT_SIZE
                        else data[i + HEADER_LEN:end - 2])
        m = _new(ActuatorControls)
        m.__dict__ = {"time_usec": t[0], "controls": list(t[2:18]), "mode": t[18], "flags": t[1],
                      "_msgbuf": data[i:end]}
        out.append(m)
        i = end
    return i
