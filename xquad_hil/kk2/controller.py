"""The KK-2's control law as a controller of the slot (control/api.py): the board
(kk2/control.py) behind the typed face, its outputs put in airframe order through
the kk2 profile's output map. Board behaviour is the board's: arming gestures,
receiver loss, self-level, auto-disarm.
"""
from __future__ import annotations

import dataclasses
import math
from operator import itemgetter

from ..config import Table
from ..control.api import Command, Controller, Inputs
from .control import Kk2, MixerRow, Settings

MIXER_COLS = ("THR", "AIL", "ELE", "RUD", "OFS")
MIXER_ATTR = {"THR": "throttle", "AIL": "aileron", "ELE": "elevator", "RUD": "rudder", "OFS": "offset"}
LINKED = {"ROLL_P": "PITCH_P", "ROLL_P_LIM": "PITCH_P_LIM", "ROLL_I": "PITCH_I", "ROLL_I_LIM": "PITCH_I_LIM"}
TELEMETRY = ("rate_sp_roll_dps", "rate_sp_pitch_dps", "rate_sp_yaw_dps", "p_roll", "p_pitch", "p_yaw",
             "i_roll", "i_pitch", "i_yaw", "angle_roll_deg", "angle_pitch_deg")

# The board's settings as the slot's frozen parameter dataclass (the same names and defaults).
Kk2Params = dataclasses.make_dataclass(
    "Kk2Params", [(f.name, float, dataclasses.field(default=float(f.default)))
                  for f in dataclasses.fields(Settings)], frozen=True)


_new = tuple.__new__     # a Command from its fields, each loop


def _pulse(v: float, centre: int = 1500) -> int:
    return int(round(centre + 500.0 * v))


class Kk2Controller(Controller):
    """One KK-2 board as a controller. `board` is the Kk2 itself (its state for tests and
    the MAVLink face); `slots[k]` is the airframe rotor of the board's output k."""
    Params = Kk2Params
    observes = "sensors"
    telemetry_every = 16                 # 25 Hz at 400 Hz: set-points, P and I terms, angles

    def __init__(self, airframe, rate_hz: float, params=None, *, board: Kk2 | None = None):
        from ..hil.profiles import load_profile, map_outputs
        if board is None:                       # the profile's board, with these settings
            board = make_board("kk2")
            if params is not None:
                for k, v in dataclasses.asdict(params).items():
                    setattr(board.s, k, v)
        super().__init__(airframe, rate_hz, params if params is not None else
                         Kk2Params(**dataclasses.asdict(board.s)))
        self.board = board
        self.slots = [slot for _, slot in sorted(map_outputs(load_profile("kk2"), airframe, force=True))]
        by_rotor = sorted(range(len(self.slots)), key=self.slots.__getitem__)   # board output of each rotor
        self._in_airframe_order = itemgetter(*by_rotor) if len(by_rotor) > 1 else lambda outs: (outs[0],)
        self._rc_t = None
        self._loops = 0

    @property
    def status(self) -> str | None:
        return "critical" if self.board.rx_error else None

    def tune(self, params) -> None:
        for k, v in dataclasses.asdict(params).items():
            setattr(self.board.s, k, v)
        self.params = params

    # -- the board's own parameter surface (its menus and Mixer Editor) -------------
    def param_list(self) -> list[tuple[str, float]]:
        b = self.board
        out = [(n, float(getattr(b.s, n))) for n in Settings.names()]
        for i, row in enumerate(b.mixer):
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
            self.params = Kk2Params(**dataclasses.asdict(b.s))
            return True
        if name[:1] == "M" and "_" in name:
            idx, col = name[1:].split("_", 1)
            if idx.isdigit() and 1 <= int(idx) <= len(b.mixer) and col in MIXER_ATTR:
                setattr(b.mixer[int(idx) - 1], MIXER_ATTR[col], float(value))
                return True
        return False

    # -- the loop ----------------------------------------------------------------------
    def update(self, inp: Inputs) -> Command:
        b = self.board
        st = inp.sticks
        if st is not None and inp.sticks_t_s != self._rc_t:       # a new receiver frame
            self._rc_t = inp.sticks_t_s
            b.receive(inp.sticks_t_s, [_pulse(st.roll), _pulse(st.pitch), _pulse(st.throttle * 2.0, 1000),
                                       _pulse(st.yaw), 0 if st.aux is None else _pulse(st.aux)])
        imu = inp.imu
        bat = inp.battery
        outs = b.loop(inp.t_s, imu.gyro_frd_rad_s, imu.accel_frd_m_s2, bat.voltage_v if bat is not None else None)
        rotors = self._in_airframe_order(outs)
        msgs = ()
        if b.messages:
            msgs = tuple(b.messages)
            b.messages.clear()
        self._loops += 1
        tel = None
        if self._loops % self.telemetry_every == 0:
            tel = dict(zip(TELEMETRY, (*b.rate_sp, *b.p_term, *b.i_term, *b.angles_deg())))
        return _new(Command, (rotors, b.armed, tel, msgs))   # NamedTuple's Python-level __new__ skipped

    @staticmethod
    def debug_array(telemetry) -> list[float]:
        """The telemetry as the board's DEBUG_FLOAT_ARRAY "KK2" carries it (58 float32)."""
        from ..hil.codec import f32
        v = [telemetry[n] for n in TELEMETRY]
        return list(f32(v + [0.0] * (58 - len(v))))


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
