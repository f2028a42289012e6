"""PX4 parameters that fit an airframe, and setting them over MAVLink.

Derived from the airframe file (SI units, FRD body), for PX4's multicopter
position controller and control allocator:

- MPC_THR_HOVER: collective thrust at hover, normalised to full thrust,
  m g / sum_i(K_T,i w_i(1)^2), where w_i(1) is rotor i's steady speed at full
  throttle (throttle curve, capped at max_speed_rad_s).
- THR_MDL_FAC: PX4 models normalised thrust against motor command u as
  t(u) = (1 - f) u + f u^2. Our rotors give t(u) = (w(u) / w(1))^2 from the
  throttle curve; f is its least-squares fit on u in [0, 1] (exactly 1 for a
  curve through zero that is linear in speed).
- CA_ROTOR_COUNT, CA_ROTORn_PX/PY/PZ (m, FRD), CA_ROTORn_KM (K_D / K_T, m,
  positive for a counter-clockwise rotor as PX4 defines it), CA_ROTORn_CT
  (full-command thrust, N), n = the PX4 output index from the firmware profile.
- SIM_BAT_ENABLE 0 (SITL, an airframe with a [battery]): PX4 starts no battery simulator;
  the pack's BATTERY_STATUS comes from the bridge over PX4's API port instead.
- Mass-related limits: the largest tilt (MPC_TILTMAX_AIR) and upward
  acceleration (MPC_ACC_UP_MAX) the thrust can hold with 20 % collective
  thrust left for attitude control, never above PX4's defaults.

Setting them: PARAM_SET, each confirmed by PX4's PARAM_VALUE echo (PX4
encodes integers bytewise in the float field). In SITL this goes over PX4's
API link (udp 14540, PX4 sends from 14580), since the simulator link carries
only HIL traffic; in HITL over the board's own link, interleaved with HIL.
"""
from __future__ import annotations

import math
import os
import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from ..errors import UserError
from ..sim.airframe import Airframe
from ..sim.environment import G0_M_S2

REAL32, INT32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32
THRUST_HEADROOM = 1.2          # collective thrust kept above what the limit needs
PX4_DEFAULTS = {"MPC_TILTMAX_AIR": 45.0, "MPC_ACC_UP_MAX": 4.0}
SITL_API_URL = "udpin://127.0.0.1:14540"


@dataclass(frozen=True)
class Param:
    name: str
    value: float
    type: int           # MAV_PARAM_TYPE_REAL32 or _INT32
    why: str = ""


def thrust_model_factor(af: Airframe, n: int = 101) -> float:
    """Least-squares f of t(u) = (1-f) u + f u^2 to (w(u)/w(1))^2, u in [0, 1]."""
    w1 = [min(af.throttle_to_speed(1.0), r.max_speed_rad_s) for r in af.rotors]
    num = den = 0.0
    for k in range(n):
        u = k / (n - 1)
        t = sum(r.k_thrust * min(af.throttle_to_speed(u), r.max_speed_rad_s) ** 2 for r in af.rotors) \
            / sum(r.k_thrust * w * w for r, w in zip(af.rotors, w1))
        b = u * u - u              # t - u = f (u^2 - u)
        num += b * (t - u)
        den += b * b
    return min(1.0, max(0.0, num / den))


def full_thrust_n(af: Airframe) -> list[float]:
    """Each rotor's thrust at full command (N), airframe order."""
    return [r.k_thrust * min(af.throttle_to_speed(1.0), r.max_speed_rad_s) ** 2 for r in af.rotors]


def derive(af: Airframe, pairs: list[tuple[int, int]], g_m_s2: float = G0_M_S2) -> list[Param]:
    """The parameters for airframe af; pairs = [(PX4 output index, airframe rotor slot)]."""
    t_full = full_thrust_n(af)
    weight = af.mass_kg * g_m_s2
    hover = weight / sum(t_full)
    if hover >= 1.0:
        raise UserError(f"airframe {af.name}: {sum(t_full):.2f} N of full thrust cannot lift "
                         f"{weight:.2f} N of weight")
    out = [Param("MPC_THR_HOVER", round(hover, 4), REAL32,
                 f"m g {weight:.3f} N / full thrust {sum(t_full):.3f} N"),
           Param("THR_MDL_FAC", round(thrust_model_factor(af), 4), REAL32,
                 "fit of (w(u)/w(1))^2 to (1-f) u + f u^2"),
           Param("CA_AIRFRAME", 0, INT32, "multirotor"),
           Param("CA_ROTOR_COUNT", len(pairs), INT32, "")]
    for o, slot in sorted(pairs):
        r = af.rotors[slot]
        x, y, z = r.position_frd_m
        km = -r.spin_dir * r.k_torque / r.k_thrust       # PX4: + for counter-clockwise
        out += [Param(f"CA_ROTOR{o}_PX", round(x, 4), REAL32, f"rotor {r.index}, FRD m"),
                Param(f"CA_ROTOR{o}_PY", round(y, 4), REAL32, ""),
                Param(f"CA_ROTOR{o}_PZ", round(z, 4), REAL32, ""),
                Param(f"CA_ROTOR{o}_KM", round(km, 5), REAL32,
                      "K_D / K_T, + counter-clockwise" if o == 0 else ""),
                Param(f"CA_ROTOR{o}_CT", round(t_full[slot], 3), REAL32, "full-command thrust, N")]
    # Tilt whose vertical thrust still carries the weight with headroom left for attitude.
    c = min(1.0, THRUST_HEADROOM * hover)
    tilt = math.degrees(math.acos(c))
    out.append(Param("MPC_TILTMAX_AIR", round(min(PX4_DEFAULTS["MPC_TILTMAX_AIR"], tilt), 1), REAL32,
                     f"acos({THRUST_HEADROOM} x hover) = {tilt:.1f} deg, PX4 default at most"))
    acc = g_m_s2 * (1.0 / (THRUST_HEADROOM * hover) - 1.0)
    out.append(Param("MPC_ACC_UP_MAX", round(max(0.5, min(PX4_DEFAULTS["MPC_ACC_UP_MAX"], acc)), 2),
                     REAL32, f"g (1 / ({THRUST_HEADROOM} x hover) - 1) = {acc:.1f} m/s^2, "
                     "PX4 default at most"))
    return out


def for_airframe(airframe: str | Airframe, profile: str = "px4-sitl") -> list[Param]:
    from ..sim.airframe import load_airframe
    from .profiles import load_profile, map_outputs
    af = airframe if isinstance(airframe, Airframe) else load_airframe(airframe)
    prof = load_profile(profile)
    out = derive(af, map_outputs(prof, af))
    if af.battery is not None and prof.battery_link is not None:
        out.append(Param("SIM_BAT_ENABLE", 0, INT32, "the pack is xquad-hil's (BATTERY_STATUS on "
                         f"{prof.battery_link}); PX4 reads it at start: restart PX4 once"))
    return out


# -- QGroundControl .params ----------------------------------------------------------
def format_qgc(params: list[Param], airframe_name: str, system_id: int = 1, component_id: int = 1) -> str:
    lines = [f"# PX4 parameters for xquad-hil airframe {airframe_name}",
             "# derived by `xquad-hil px4-params` (see docs/px4.md)",
             "#", "# Vehicle-Id\tComponent-Id\tName\tValue\tType"]
    for p in params:
        v = str(int(p.value)) if p.type == INT32 else f"{p.value:.6g}"
        lines.append(f"{system_id}\t{component_id}\t{p.name}\t{v}\t{p.type}")
    return "\n".join(lines) + "\n"


def write_qgc(path: Path, text: str) -> None:
    """Write atomically: a temporary file in the same directory, then rename."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    except OSError as e:
        raise UserError(f"{path}: cannot write: {e.strerror}") from None
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def read_qgc(path: Path) -> list[Param]:
    """Read a QGroundControl .params file (tab-separated: sys, comp, name, value, type)."""
    out = []
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise UserError(f"{path}: {e.strerror}") from None
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        f = line.split("\t") if "\t" in line else line.split()
        try:
            name, typ = f[2], int(f[4])
            value = float(f[3])
        except (IndexError, ValueError):
            raise UserError(f"{path}:{n}: expected 'sys comp NAME VALUE TYPE'") from None
        if typ not in (REAL32, INT32) or len(name) > 16:
            raise UserError(f"{path}:{n}: {name}: unsupported type {typ} or name longer than 16")
        out.append(Param(name, value, typ))
    return out


# -- the parameter protocol ----------------------------------------------------------
def _wire(p: Param) -> float:
    if p.type == INT32:                    # PX4: bytewise, the int's bytes in the float field
        return struct.unpack("<f", struct.pack("<i", int(p.value)))[0]
    return float(p.value)


def _matches(p: Param, msg) -> bool:
    if p.type == INT32:
        return struct.unpack("<i", struct.pack("<f", msg.param_value))[0] == int(p.value)
    return math.isclose(msg.param_value, p.value, rel_tol=1e-6, abs_tol=1e-7)


class ParamSetter:
    """PARAM_SET each parameter until PX4 echoes it (no I/O: messages in, messages out)."""

    def __init__(self, params: list[Param], target: tuple[int, int] = (1, 1),
                 retry_s: float = 0.5, tries: int = 6, name: str = "PX4"):
        self.params, self.target, self.retry_s, self.tries = list(params), target, retry_s, tries
        self.name = name
        self.pending = {p.name: p for p in self.params}
        self.sent: dict[str, tuple[float, int]] = {}       # name -> (last send time, tries)
        self.failed: list[str] = []
        self.rejected: list[str] = []

    @property
    def done(self) -> bool:
        return not self.pending

    def messages(self, now_s: float, window: int = 4) -> list:
        """PARAM_SETs due now: a few in flight at a time, resent after retry_s."""
        out = []
        for name, p in list(self.pending.items()):
            last, n = self.sent.get(name, (None, 0))
            if last is not None and now_s - last < self.retry_s:
                continue
            if n >= self.tries:
                self.failed.append(name)
                del self.pending[name]
                continue
            if len(out) >= window:
                break
            self.sent[name] = (now_s, n + 1)
            out.append(mavlink.MAVLink_param_set_message(*self.target, name.encode(), _wire(p), p.type))
        return out

    def take(self, msg) -> None:
        if msg.get_type() != "PARAM_VALUE":
            return
        name = msg.param_id
        p = self.pending.get(name)
        if p is None or name not in self.sent:
            return
        del self.pending[name]
        if not _matches(p, msg):
            self.rejected.append(f"{name}={msg.param_value:g}")

    def summary(self) -> str:
        n = len(self.params) - len(self.failed) - len(self.rejected) - len(self.pending)
        s = f"{self.name} parameters: {n} of {len(self.params)} set"
        if self.failed:
            s += f"; no answer for {', '.join(self.failed)} (does this {self.name} have them?)"
        if self.rejected:
            s += f"; {self.name} kept {', '.join(self.rejected)}"
        return s


class ParamNode:
    """A router node that sets the parameters once the autopilot's heartbeat is seen.

    On PX4's own link (HITL: the board's link; SITL: its API link). Messages in
    (`handle`), PARAM_SETs out from the scheduler's timer (`tick`).
    """

    def __init__(self, params: list[Param], report=print, name: str = "PX4"):
        self.setter = ParamSetter(params, name=name)
        self.report = report
        self.seen = False
        self.reported = False

    def handle(self, msg, link=None) -> list:
        if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1 and not self.seen:
            self.seen = True
            self.setter.target = (msg.get_srcSystem(), 1)
        self.setter.take(msg)
        return []

    def tick(self, now_s: float) -> list:
        if not self.seen or self.reported:
            return []
        if self.setter.done:
            self.reported = True
            self.report(self.setter.summary())
            return []
        return self.setter.messages(now_s)


def load_or_derive(arg: str, airframe: str, profile: str) -> list[Param]:
    """`--px4-params` with no value derives from the airframe; with a path, reads that file."""
    return for_airframe(airframe, profile) if arg == DERIVE else read_qgc(Path(arg))


DERIVE = "derive"


def start(arg: str, airframe: str, profile, session, link_url: str | None = None, report=print) -> None:
    """Set the parameters before flight, as a node of a session's router.

    SITL (a profile on a TCP simulator link): over PX4's API link, udp 14540 by
    default, since the simulator link carries only HIL messages. HITL: over the
    board's own link.
    """
    params = load_or_derive(arg, airframe, profile.name if profile.name.startswith("px4") else "px4-sitl")
    node = ParamNode(params, report)
    if link_url is None and profile.default_link.startswith("tcp"):
        link_url = SITL_API_URL
    if link_url is None:
        session.router.attach(session.link, node)
        return
    session.router.attach(session.extra_link(link_url), node)
