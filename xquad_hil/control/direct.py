"""The direct placement: the simulator calls the controller in this process, no
MAVLink in between. What the controller sees goes through the codec's wire
functions (hil/codec.py: float32, degE7, cm/s, 1 us pulses), and arrives when it
would over a link: HIL_SENSOR and the reference (and the truth, for a truth-fed
controller) of this step; a GPS fix, receiver frame or parameter change sent
with this step's sensors in time for the next loop. So a flight flown here and
the same flight behind `--link mem` or `udp` are the same flight.
"""
from __future__ import annotations

import time

from ..hil import codec
from ..hil.health import Counters
from ..hil.node import StepSample
from . import wire
from .api import Inputs
from .slot import ControllerFault

EPS_S = 1e-9
BLOCK_STEPS = 256                      # steps handed to block observers at once; the status line's check


class DirectLoop:
    """sim <-> controller slot, lockstep, one step per loop. `run(duration_s)`. Paced
    (`speed`), an answer that took longer than the step's wall time is dropped, as a board's
    late loop misses its output: the rotors keep the last commands for that step."""

    def __init__(self, sim, slot, profile, *, rate_hz: float | None = None, pilot=None,
                 observers=(), clock=None, speed: float | None = None, status=None,
                 telemetry=None):
        from ..sim.environment import GeoFrame
        self.sim, self.slot, self.profile, self.pilot = sim, slot, profile, pilot
        self.dt_us = profile.sensor_dt_us(rate_hz)
        self.dt_s = self.dt_us * 1e-6
        self.observers = list(observers)
        self.clock, self.speed, self.status = clock, speed, status
        self.telemetry = telemetry           # callable(t_s, {name: value}) or None
        self.geo = GeoFrame(sim.geo.home)
        self.k = 0
        self.c = Counters()
        self.events: list = []
        self.armed = False
        self.cmd = [0.0] * len(sim.airframe.rotors)
        self.fault: ControllerFault | None = None
        self.controller_debug = None
        self._steppers = [o.step for o in self.observers if not hasattr(o, "step_block")]
        self._blocks = [o.step_block for o in self.observers if hasattr(o, "step_block")]
        self.sticks = None                   # the pilot's last sticks (the recording's)
        self._speed = sim.airframe.throttle_to_speed
        curve = sim.airframe.throttle_curve
        self._linear = (curve[0][1], curve[1][1] - curve[0][1], curve[1][1]) if len(curve) == 2 else None
        self.wall_s = 0.0
        self.cpu_s = 0.0                     # this process's CPU time over the loop
        self.dropped = 0                     # paced: answers later than the step's wall period
        p = profile                          # BATTERY_STATUS's period (0: none) and next time
        self._batt_period = 1.0 / p.battery_rate_hz if p.battery_rate_hz and sim.battery is not None else 0.0
        self._next_batt_t = 0.0

    @property
    def t_s(self) -> float:
        return self.k * self.dt_s

    def event(self, kind: str, text: str) -> None:
        self.events.append((self.t_s, kind, text))

    # The hot loop: everything a step needs bound to locals, samples built with
    # tuple.__new__ (their NamedTuple constructors are Python calls); what comes at 50 Hz
    # or 10 Hz, or every BLOCK_STEPS steps, is a method behind its test. Observers with
    # `step_block` get BLOCK_STEPS steps at once (each step's Truth and sticks): their
    # work in a loop of its own, not between the physics and the controller.
    def run(self, duration_s: float) -> None:
        sim, slot, pilot, p = self.sim, self.slot, self.pilot, self.profile
        dt_s, dt_us = self.dt_s, self.dt_us
        imu_wire, imu_from_wire = codec.imu_wire, wire.imu_from_wire
        call, step, new = slot.call, sim.step, tuple.__new__
        truth_fed = slot.truth_fed
        ref_at = getattr(pilot, "reference", None) if p.feed_reference else None
        sticks_on = pilot is not None and p.sticks != "none"
        sticks_period = 1.0 / p.sticks_rate_hz if sticks_on else 0.0
        next_sticks_t = 0.0
        gps = frame = frame_t = batt = None
        pending_params: list = []
        c, sim_events = self.c, sim.events
        observers, blocks = self._steppers, self._blocks    # per step; BLOCK_STEPS at a time
        truths, sticks = self._block = ([], [])   # the steps not yet handed to `blocks`
        add_truth, add_sticks = truths.append, sticks.append
        mono = self.clock.monotonic if self.clock is not None else None
        t_wall0 = self._next_status = mono() if mono else 0.0
        cpu0 = time.process_time()
        pending_obs = False
        n_ev = 0
        paced = bool(self.speed) and mono is not None
        wall_period = dt_s / self.speed if self.speed else 0.0
        self._stopped = [0.0] * len(self.cmd)
        end_s = duration_s - EPS_S
        k = self.k
        try:
            while k * dt_s < end_s:
                t = k * dt_s                     # the bridge's time; the controller's from integer us
                t_ctrl = (k * dt_us) * 1e-6
                ref = None
                if ref_at is not None:
                    r = ref_at(t)
                    ref = wire.reference_from_wire(codec.reference_wire(r)) if r is not None else None
                inp_truth = wire.state_from_wire(codec.state_wire(sim.truth)) if truth_fed else None
                inp_gps, inp_frame, inp_frame_t, inp_batt = gps, frame, frame_t, batt
                if pending_params:               # PARAM_SET sent with the last sensors
                    pending_params = self._set_params(pending_params)
                gps, batt = self._outgoing(t, batt)     # with this step's sensors, for the next loop
                if sticks_on and t + EPS_S >= next_sticks_t:
                    next_sticks_t += sticks_period
                    frame, frame_t = self._read_sticks(t, t_ctrl, frame, frame_t, pending_params)
                if pending_obs:                  # the last step's sample, with this step's sticks
                    if observers:
                        self._sample(observers)
                    if blocks:
                        add_truth(sim.truth)
                        add_sticks(self.sticks)
                if not k % BLOCK_STEPS:
                    self._every_block(blocks, truths, mono)
                if paced:
                    wait = t_wall0 + (k + 1) * dt_s / self.speed - mono()
                    if wait > 0:
                        self.clock.sleep(wait)
                if sim.injection is not None and sim.injection.dropped:   # a link fault lost these
                    c.fault_drops += 1                   # sensors: no loop, the rotors keep their commands
                elif self.fault is None:
                    try:
                        cmd = call(new(Inputs, (t_ctrl, imu_from_wire(t_ctrl, imu_wire(sim.imu)), inp_gps,
                                                inp_frame, inp_frame_t, ref, inp_truth, inp_batt)))
                        if wall_period and slot.last_s > wall_period:
                            self.dropped += 1        # in real time a late answer misses its step
                        else:
                            self._take(cmd)
                    except ControllerFault as e:
                        self._failsafe(e)
                step(dt_s, self.cmd)
                k = self.k = k + 1
                c.sensor_msgs = c.exchanges = k
                if len(sim_events) > n_ev:
                    n_ev = self._sim_events(n_ev)
                pending_obs = True
        finally:
            if pending_obs:
                self._observe()
            self.cpu_s = time.process_time() - cpu0
            if mono is not None:
                self.wall_s = mono() - t_wall0

    def _take(self, cmd) -> None:
        """A loop's answer, as the HIL node takes HIL_ACTUATOR_CONTROLS: its news, and its
        rotors through the wire's rounding to speed commands (stopped when disarmed)."""
        self.c.actuator_msgs += 1
        armed = cmd.armed
        if cmd.messages or cmd.telemetry is not None or armed != self.armed:
            self._news(cmd)
        lin = self._linear
        if not armed:
            self.cmd = self._stopped
        elif lin is not None:                    # the airframe's curve is a line
            w0, span, w1 = lin
            self.cmd = [0.0 if not u > 0.0 else w0 + span * u if u < 1.0 else w1
                        for u in codec.controls_wire(cmd.rotors)]
        else:                                    # as Airframe.throttle_to_speed, bit for bit
            speed = self._speed
            self.cmd = [speed(u) if u > 0.0 else 0.0 for u in codec.controls_wire(cmd.rotors)]

    def _outgoing(self, t: float, batt):
        """What goes out with this step's sensors, for the controller's next loop: a GPS fix as
        HIL_GPS carries it (None: none released now), and the pack as BATTERY_STATUS carries it
        at the profile's rate (else `batt`, the last one; None: no pack)."""
        g = self.sim.gps
        gps = None
        if g is not None:
            self.c.gps_msgs += 1
            gps = wire.gps_from_wire(codec.gps_wire(g), self.geo)
        if self._batt_period and t + EPS_S >= self._next_batt_t:
            self._next_batt_t += self._batt_period
            batt = wire.battery_from_wire(codec.battery_wire(self.sim.battery))
        return gps, batt

    def _failsafe(self, e: ControllerFault) -> None:
        """As the controller's node says its fault over a link: the text whole, then disarmed."""
        self.fault = e
        self._say(f"controller fault: {e}")
        self._arm(False)
        self.cmd = self._stopped

    def _set_params(self, pending: list) -> list:
        """The PARAM_SETs sent with the last sensors, each through the slot; none left."""
        for name, value in pending:
            if not self.slot.set_param(name, value):
                self._say(f"PARAM_SET {name}: rejected")
        return []

    def _read_sticks(self, t: float, t_ctrl: float, frame, frame_t, pending_params: list):
        """The pilot at its rate: (the receiver frame and its time, the last ones when it has
        no sticks); its PARAM_SETs join `pending_params`."""
        pilot = self.pilot
        s = self.sticks = pilot.sticks(t, self.sim.truth)
        if s is not None:
            frame, frame_t = wire.stick_frame(pilot.pulses(s)), t_ctrl
        for m in pilot.messages(t):
            pending_params.append((m.param_id, m.param_value))
        return frame, frame_t

    def _sample(self, observers) -> None:
        """The last step's StepSample to each step observer."""
        sim, clock = self.sim, self.clock
        sample = tuple.__new__(StepSample, (sim.truth, sim.imu, tuple(self.cmd), self.sticks,
                                            self.controller_debug, self.c, 0.0, 0,
                                            clock.unix_s() if clock is not None else 0.0, self.events))
        for o in observers:
            o(sample)

    def _every_block(self, blocks, truths, mono) -> None:
        """Every BLOCK_STEPS steps: the block observers get their steps; the status line."""
        if blocks and truths:
            self._hand_block(blocks)
        if mono is not None and self.status is not None and mono() >= self._next_status:
            self._next_status = mono() + 1.0
            self.status(self)

    def _sim_events(self, n_ev: int) -> int:
        """The simulator's new events (lift-off, touch-down, crash) into the flight's."""
        evs = self.sim.events
        for e in evs[n_ev:]:
            self.events.append((e.t_s, e.kind, e.text))
        return len(evs)

    def _say(self, text: str) -> None:
        self.event("controller", codec.text_wire(text))

    def _arm(self, armed: bool) -> None:
        self.armed = armed
        self.event("arm" if armed else "disarm",
                   f"controller {'armed' if armed else 'disarmed'} at t={self.t_s:.2f} s")

    def _news(self, cmd) -> None:
        """What a loop says besides its rotors: text, telemetry, arming."""
        for m in cmd.messages:
            self._say(m)
        if cmd.telemetry is not None:            # as a link carries it: the board's array, or by name
            arr = getattr(self.slot.c, "debug_array", None)
            if arr is not None:
                if self._steppers:               # only a StepSample carries it (the recorder's)
                    self.controller_debug = arr(cmd.telemetry)
            elif self.telemetry is not None:
                self.telemetry(self.t_s, cmd.telemetry)
        if cmd.armed != self.armed:
            self._arm(cmd.armed)

    def _observe(self) -> None:
        """The last step's sample, and every step not yet handed to the block observers."""
        sim = self.sim
        self._block[0].append(sim.truth)
        self._block[1].append(self.sticks)
        self._hand_block(self._blocks)
        wall = self.clock.unix_s() if self.clock is not None else 0.0
        s = StepSample(sim.truth, sim.imu, tuple(self.cmd), self.sticks, self.controller_debug, self.c,
                       0.0, 0, wall, self.events)
        for step in self._steppers:
            step(s)

    def _hand_block(self, blocks) -> None:
        truths, sticks = self._block
        try:
            for b in blocks:
                b(truths, sticks)
        finally:                                 # handed once, even if an observer raised
            truths.clear()
            sticks.clear()
