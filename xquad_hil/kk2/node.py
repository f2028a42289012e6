"""The emulated KK-2's MAVLink face: HIL_SENSOR and HIL_RC_INPUTS_RAW in,
HIL_ACTUATOR_CONTROLS and HEARTBEAT out (once per sensor message, in that
order, so lockstep runs are deterministic), the parameter protocol and
STATUSTEXT. `run(url)` is `xquad-hil kk2 --link URL`.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from ..config import ConfigError, Table
from ..link import Link, open_port
from .control import Kk2, MixerRow, Settings

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
ZEROS_16 = [0.0] * 16
MIXER_COLS = ("THR", "AIL", "ELE", "RUD", "OFS")
MIXER_ATTR = {"THR": "throttle", "AIL": "aileron", "ELE": "elevator", "RUD": "rudder", "OFS": "offset"}
LINKED = {"ROLL_P": "PITCH_P", "ROLL_P_LIM": "PITCH_P_LIM", "ROLL_I": "PITCH_I", "ROLL_I_LIM": "PITCH_I_LIM"}


def settings_from_profile(controller: dict | None, source: str) -> tuple[Settings, list[MixerRow] | None]:
    """The [controller] table of kk2.toml -> Settings and mixer rows, through the strict reader."""
    s = Settings()
    t = Table(controller or {}, source, "controller.")
    for name in Settings.names():
        if t.has(name):
            v = t.raw(name)
            setattr(s, name, float(v) if isinstance(v, bool) else t.num(name))
    mixer = None
    if t.has("mixer"):
        mixer = []
        for row in t.subs("mixer"):
            mixer.append(MixerRow(row.num("throttle"), row.num("aileron"), row.num("elevator"),
                                  row.num("rudder"), row.num("offset", 0.0),
                                  row.str("type", "esc", choices=("esc", "servo")) == "esc",
                                  row.str("rate", "high", choices=("high", "low")) == "high"))
            row.done()
    t.done()
    return s, mixer


class Kk2Node:
    """The board's MAVLink face, as a router node. No sockets, no clock.

    HEARTBEAT goes out once a second of board time while sensors arrive (so a
    lockstep run is deterministic), and from the wall-clock timer when they do not.
    """

    def __init__(self, board: Kk2, system_id: int = 1):
        self.board = board
        self.sysid = system_id
        self.last_hb_t = None            # board time of the last heartbeat (s)
        self._hb_since_tick = True
        self.next_hb_wall_s = 0.0
        self.t0_us = None
        self.loops = 0

    def _t(self, time_usec: int) -> float:
        """Board time (s) from the first message: integer us first, so dt is exact."""
        if self.t0_us is None:
            self.t0_us = time_usec
        return (time_usec - self.t0_us) * 1e-6

    def params(self) -> list[tuple[str, float]]:
        out = [(n, float(getattr(self.board.s, n))) for n in Settings.names()]
        for i, row in enumerate(self.board.mixer):
            out += [(f"M{i + 1}_{c}", float(getattr(row, MIXER_ATTR[c]))) for c in MIXER_COLS]
        return out

    def set_param(self, name: str, value: float) -> bool:
        if not math.isfinite(value):
            return False
        b = self.board
        if name in Settings.names():
            setattr(b.s, name, float(value))
            if b.s.LINK_RP and name in LINKED:
                setattr(b.s, LINKED[name], float(value))
            return True
        if name[:1] == "M" and "_" in name:
            idx, col = name[1:].split("_", 1)
            if idx.isdigit() and 1 <= int(idx) <= len(b.mixer) and col in MIXER_ATTR:
                setattr(b.mixer[int(idx) - 1], MIXER_ATTR[col], float(value))
                return True
        return False

    def _param_value(self, name: str):
        plist = self.params()
        names = [n for n, _ in plist]
        i = names.index(name)
        return mavlink.MAVLink_param_value_message(name.encode(), plist[i][1],
                                                   mavlink.MAV_PARAM_TYPE_REAL32, len(plist), i)

    def handle(self, msg, link=None) -> list:
        t = msg.get_type()
        b = self.board
        if t == "HIL_SENSOR":
            ts = self._t(msg.time_usec)
            outs = b.loop(ts, (msg.xgyro, msg.ygyro, msg.zgyro), (msg.xacc, msg.yacc, msg.zacc))
            replies = [mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, m.encode()[:50])
                       for m in b.messages] if b.messages else []
            b.messages.clear()
            if self.last_hb_t is None or ts - self.last_hb_t >= 1.0:
                self.last_hb_t = ts
                self._hb_since_tick = True
                replies.append(self.heartbeat())
            self.loops += 1
            if self.loops % 16 == 0:         # 25 Hz: set-points, P and I terms, angle estimate
                dbg = [*b.rate_sp, *b.p_term, *b.i_term, *b.angles_deg()]
                replies.append(mavlink.MAVLink_debug_float_array_message(
                    msg.time_usec, b"KK2", 0, dbg + [0.0] * (58 - len(dbg))))
            controls = list(outs) + ZEROS_16[len(outs):] if len(outs) < 16 else list(outs[:16])
            replies.append(mavlink.MAVLink_hil_actuator_controls_message(
                msg.time_usec, controls, (ARMED if b.armed else 0) | mavlink.MAV_MODE_FLAG_HIL_ENABLED, 1))
            return replies
        if t == "HIL_RC_INPUTS_RAW":
            b.receive(self._t(msg.time_usec), [msg.chan1_raw, msg.chan2_raw, msg.chan3_raw,
                                             msg.chan4_raw, msg.chan5_raw])
            return []
        if t == "PARAM_REQUEST_LIST":
            plist = self.params()
            return [mavlink.MAVLink_param_value_message(n.encode(), v, mavlink.MAV_PARAM_TYPE_REAL32,
                                                        len(plist), i) for i, (n, v) in enumerate(plist)]
        if t == "PARAM_REQUEST_READ":
            names = [n for n, _ in self.params()]
            name = msg.param_id if msg.param_index < 0 else \
                names[msg.param_index] if msg.param_index < len(names) else None
            return [self._param_value(name)] if name in names else []
        if t == "PARAM_SET":
            if self.set_param(msg.param_id, msg.param_value):
                return [self._param_value(msg.param_id)]
            return [mavlink.MAVLink_statustext_message(
                mavlink.MAV_SEVERITY_WARNING, f"PARAM_SET {msg.param_id}: rejected".encode()[:50])]
        return []

    def tick(self, now_s: float) -> list:
        """Wall-clock timer: a heartbeat when a second passed without one from board time."""
        if self._hb_since_tick:
            self._hb_since_tick = False
            self.next_hb_wall_s = now_s + 1.0
            return []
        if now_s < self.next_hb_wall_s:
            return []
        self.next_hb_wall_s = now_s + 1.0
        return [self.heartbeat()]

    def heartbeat(self):
        """Quadrotor, generic autopilot, the armed flag; status active (armed), standby, or
        critical after a receiver signal loss (the board refuses to arm until restarted)."""
        b = self.board
        state = mavlink.MAV_STATE_CRITICAL if b.rx_error else \
            mavlink.MAV_STATE_ACTIVE if b.armed else mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
            (ARMED if b.armed else 0) | mavlink.MAV_MODE_FLAG_HIL_ENABLED, 0, state, 3)


def make_board(profile: str = "kk2", feedback: bool | None = None,
               self_level: bool | None = None) -> Kk2:
    """A KK-2 with the profile's settings and mixer, and the two switches `fly` sets."""
    from ..hil.profiles import load_profile
    p = load_profile(profile)
    settings, mixer = settings_from_profile(p.controller, p.source)
    if feedback is not None:
        settings.FEEDBACK = float(feedback)
    if self_level is not None:
        settings.SL_ON = float(self_level)
    return Kk2(settings, mixer)


def run(url: str, profile: str = "kk2", feedback: bool | None = None, self_level: bool | None = None,
        stop=lambda: False, connect_timeout_s: float | None = None, clock=None,
        exit_after_silence_s: float | None = None,
        params: dict | None = None, status=None, ready=None) -> None:
    """`xquad-hil kk2 --link URL`: serve one KK-2 on a link until stopped; `ready(link)` once
    the link is open, `status(node, link, now)` once a second."""
    from ..clock import Clock
    from ..errors import ConnectTimeout
    from ..hil.scheduler import Scheduler
    from ..link import Router
    clock = clock or Clock()
    node = Kk2Node(make_board(profile, feedback, self_level))
    for k, v in (params or {}).items():
        if not node.set_param(k, v):
            raise ConfigError(f"--param {k}: no such KK-2 parameter")
    link = Link(open_port(url), system_id=1, component_id=1)
    if ready is not None:
        ready(link)
    router = Router()
    router.attach(link, node)
    sched = Scheduler(router, clock, status=(lambda _n, sc, now: status(node, link, now)) if status else None)
    t0 = clock.monotonic()

    heard_msgs, heard_t = 0, t0            # messages seen, and when that count last moved

    def until() -> bool:
        nonlocal heard_msgs, heard_t
        if stop():
            return True
        now = clock.monotonic()
        if connect_timeout_s is not None and not link.rx_msgs and now - t0 > connect_timeout_s:
            raise ConnectTimeout(f"{url}: no bridge talked to the KK-2 within {connect_timeout_s:g} s")
        if link.rx_msgs != heard_msgs:
            heard_msgs, heard_t = link.rx_msgs, now
        # the bridge that talked to us is gone (killed): do not outlive it
        return exit_after_silence_s is not None and heard_msgs > 0 and now - heard_t > exit_after_silence_s
    try:
        link.send(node.heartbeat())        # say hello first (a udpout peer learns our address)
        sched.serve(until)
    finally:
        link.close()
