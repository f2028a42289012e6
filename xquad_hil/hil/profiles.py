"""Firmware profiles: how a controller numbers and scales its outputs, what it
expects to receive and at which rates. The only place a controller's motor
numbering lives.

Outputs are matched to airframe rotors by position (azimuth), then the spin
direction the controller's mixer assumes is checked against the airframe.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

from ..sim.airframe import SPIN, Airframe
from ..config import Table, data_path, load_toml
from ..errors import UserError

POSITIONS = {"front-right": 45.0, "rear-right": 135.0, "rear-left": -135.0, "front-left": -45.0,
             "front": 0.0, "right": 90.0, "rear": 180.0, "left": -90.0}
STICKS = ("none", "hil_rc_inputs_raw", "manual_control")
ARMED_FROM = ("mode_flag_128", "nonzero_controls")
GCS = ("relay", "telemetry")
FEEDS = ("reference", "truth")
WIRES = ("mavlink", "ardupilot-json")   # MAVLink HIL messages, or ArduPilot's JSON SITL packets


@dataclass(frozen=True)
class Output:
    index: int           # controller output / controls[] index
    position: str
    azimuth_deg: float   # deg clockwise from the nose
    spin_dir: int        # +1 clockwise seen from above


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    source: str
    wire: str                       # mavlink (HIL messages) or ardupilot-json (servo packets, state lines)
    default_link: str
    lockstep: bool
    ground_truth: bool              # send HIL_STATE_QUATERNION (SITL only)
    sensor_rate_hz: float
    gps_rate_hz: float
    gps_delay_s: float              # GPS fix age on delivery: the delay the controller's
                                    # estimator assumes (PX4: EKF2_GPS_DELAY), so it fuses in step
    state_rate_hz: float            # HIL_STATE_QUATERNION rate when ground_truth
    heartbeat_rate_hz: float
    system_time_rate_hz: float
    armed_from: str                 # mode_flag_128: HIL_ACTUATOR_CONTROLS mode & 128 (and heartbeats
                                    # without it disarm); nonzero_controls: any motor output above min
    sticks: str                     # message carrying pilot sticks
    sticks_rate_hz: float
    wait_for_heartbeat: bool        # sensors only after the controller's first heartbeat
    heartbeat_timeout_s: float      # 0: never time out on missing heartbeats (PX4 SITL)
    actuator_timeout_s: float       # silence longer than this: motors to zero (failsafe)
    lockstep_timeout_s: float
    gcs: str                        # relay: pass the controller's own traffic to a ground station
                                    # (PX4); telemetry: the bridge shows the vehicle (GcsFace)
    output_min: float
    output_max: float
    outputs: tuple[Output, ...]
    controller: dict | None = None  # raw [controller] table (the emulated KK-2 reads it strictly)
    feed_reference: bool = False    # optional `feed`: SET_POSITION_TARGET_LOCAL_NED each step, before
    feed_truth: bool = False        # HIL_SENSOR (the scenario's reference); ODOMETRY (the true state)
    battery_rate_hz: float = 0.0    # optional rates.battery_hz: BATTERY_STATUS of an airframe's [battery]
    battery_link: str | None = None  # optional: a second link for it (PX4 SITL's UDP port); None: this link

    def sensor_dt_us(self, rate_hz: float | None = None) -> int:
        return int(round(1e6 / (rate_hz or self.sensor_rate_hz)))


def load_profile(name_or_path: str | os.PathLike) -> Profile:
    path = data_path("firmware_profiles", name_or_path)
    t = Table(load_toml(path), path)
    rates = t.sub("rates")
    outs = t.sub("outputs")
    p = dict(
        name=t.str("name"), description=t.str("description", ""), source=str(path),
        wire=t.str("wire", choices=WIRES),
        default_link=t.str("default_link"), lockstep=t.bool("lockstep"),
        ground_truth=t.bool("ground_truth"),
        sensor_rate_hz=rates.num("sensor_hz", positive=True, max=2000.0),
        gps_rate_hz=rates.num("gps_hz", positive=True, max=50.0),
        gps_delay_s=t.num("gps_delay_s", min=0.0, max=1.0),
        state_rate_hz=rates.num("state_hz", min=0.0),
        heartbeat_rate_hz=rates.num("heartbeat_hz", positive=True),
        system_time_rate_hz=rates.num("system_time_hz", min=0.0),
        sticks_rate_hz=rates.num("sticks_hz", min=0.0),
        battery_rate_hz=rates.num("battery_hz", 0.0, min=0.0, max=100.0),
        battery_link=t.str("battery_link", None),
        sticks=t.str("sticks", choices=STICKS),
        armed_from=t.str("armed_from", choices=ARMED_FROM),
        wait_for_heartbeat=t.bool("wait_for_heartbeat"),
        heartbeat_timeout_s=t.num("heartbeat_timeout_s", min=0.0),
        actuator_timeout_s=t.num("actuator_timeout_s", positive=True),
        lockstep_timeout_s=t.num("lockstep_timeout_s", positive=True),
        gcs=t.str("gcs", choices=GCS),
        output_min=outs.num("min"), output_max=outs.num("max"),
    )
    rates.done()
    outputs = []
    for ot in outs.subs("output"):
        pos = ot.str("position", choices=tuple(POSITIONS))
        outputs.append(Output(ot.int("index", min=0, max=31), pos, POSITIONS[pos],
                              SPIN[ot.str("spin", choices=tuple(SPIN))]))
        ot.done()
    outs.done()
    if p["output_max"] <= p["output_min"]:
        raise outs.fail("max", "must be above outputs.min")
    idx = [o.index for o in outputs]
    if len(set(idx)) != len(idx):
        raise outs.fail("output", f"duplicate output index in {idx}")
    if p["ground_truth"] and p["state_rate_hz"] <= 0:
        raise rates.fail("state_hz", "must be > 0 when ground_truth = true")
    feed = t.raw("feed", [])
    if not isinstance(feed, list) or not all(f in FEEDS for f in feed):
        raise t.fail("feed", f"expected a list of {', '.join(FEEDS)}, got {feed!r}")
    p.update(feed_reference="reference" in feed, feed_truth="truth" in feed)
    controller = t.raw("controller") if t.has("controller") else None
    if controller is not None and not isinstance(controller, dict):
        raise t.fail("controller", "expected a table")
    t.done()
    return Profile(outputs=tuple(outputs), controller=controller, **p)


class LayoutMismatch(UserError):
    """The airframe does not match the layout the controller's mixer assumes."""


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def map_outputs(profile: Profile, af: Airframe, force: bool = False) -> list[tuple[int, int]]:
    """[(controller output index, airframe rotor slot)] by matching positions.

    Raises LayoutMismatch with a message a person can act on when rotor count,
    positions or spin directions disagree, unless force=True (spin only).
    """
    if len(profile.outputs) != len(af.rotors):
        raise LayoutMismatch(f"the {profile.name} profile drives {len(profile.outputs)} motors, "
                             f"airframe {af.name} has {len(af.rotors)} rotors")
    pairs, used, problems = [], set(), []
    for o in profile.outputs:
        slot = min(range(len(af.rotors)), key=lambda k: _angle_diff(af.rotors[k].azimuth_deg, o.azimuth_deg))
        r = af.rotors[slot]
        if slot in used or _angle_diff(r.azimuth_deg, o.azimuth_deg) > 30.0:
            raise LayoutMismatch(f"the {profile.name} profile expects a {o.position} motor on output "
                                 f"{o.index}; airframe {af.name} has no rotor there")
        used.add(slot)
        pairs.append((o.index, slot))
        if r.spin_dir != o.spin_dir:
            problems.append(f"rotor {r.index} ({o.position}) spins "
                            f"{'clockwise' if r.spin_dir > 0 else 'counter-clockwise'}, the "
                            f"{profile.name} profile expects "
                            f"{'clockwise' if o.spin_dir > 0 else 'counter-clockwise'}")
    if problems and not force:
        raise LayoutMismatch("; ".join(problems) + ": propellers reversed, yaw would be inverted "
                             "(fix the airframe's spins, or pass --force-layout to fly it anyway)")
    return pairs
