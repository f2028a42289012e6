"""The scheduler: the one loop of a process, and the only user of the wall clock.

It drives a router (links <-> nodes). With a HIL node it steps the simulation,
in lockstep (each sensor step waits for the controller's answer) or in real
time, paced by `speed` (None = as fast as it goes). Without one it serves:
reads, dispatches and runs node timers until stopped (the KK-2's own process).

Between events it blocks in the OS (select on the links, with a timeout to the
next deadline); it never spins while waiting for a message. Before a deadline
it blocks until a short calibrated margin before it and spins only that margin:
the margin follows the 99th percentile of how late the OS woke us recently, less the
50 us a step may start late, so the spin costs tens of microseconds, not a core.
"""
from __future__ import annotations

import gc
import math
from dataclasses import dataclass, field

from ..clock import RT_FIFO
from ..errors import ConnectTimeout
from .stalls import STALL_S, StallProbe, StepMarks

IDLE_WAIT_S = 0.1           # longest block while idle (timers are 1 Hz; stop flags are polled)
HOT_SPIN_S = 0.001          # at full speed, poll this long for the next message before blocking
HOT_GAP_S = 0.002           # a peer whose messages come this close together is at full speed


@dataclass
class Timing:
    """Real-time pacing figures (seconds); the period errors stay empty in lockstep."""
    period_err_s: list = field(default_factory=list)
    overruns: int = 0              # steps that started more than a period late
    longest_stall_s: float = 0.0   # the latest any step started
    last_err_s: float = 0.0
    wait_s: float = 0.0            # wall time spent waiting for the controller's answers (lockstep)
    spin_margin_s: float = 0.0     # the calibrated spin before a deadline, as it is now
    closest_sends_s: float = float("inf")   # real time: the shortest wall time between two sensor sends


class SpinMargin:
    """How long before a deadline to stop blocking and spin (s).

    `late(s)` records how late a timed wait woke up; every `window` samples the margin
    becomes their `q` quantile less `budget_s`, limited to [lo, hi]: so about one step in
    a hundred starts more than `budget_s` late (a quarter of the 200 us p99 goal), and
    the spin stays as short as that allows, not as long as perfect timing would need."""

    def __init__(self, lo_s: float, hi_s: float, window: int = 512, q: float = 0.99,
                 budget_s: float = 50e-6):
        self.lo, self.hi, self.window, self.q, self.budget = lo_s, max(lo_s, hi_s), window, q, budget_s
        self.margin_s = self.hi          # conservative until measured
        self._late: list[float] = []

    def late(self, s: float) -> None:
        lat = self._late
        lat.append(s)
        if len(lat) >= self.window:
            lat.sort()
            m = lat[int(self.q * (len(lat) - 1))] - self.budget
            self.margin_s = self.lo if m < self.lo else self.hi if m > self.hi else m
            lat.clear()


def _ticks_to_skip(tick_s: float, now_s: float, last_send_s: float, period_s: float) -> int:
    """How many ticks to step through unsent from `tick_s` (woken at `now_s`; the last send
    ended at `last_send_s`): to the nearest tick, and past any within half a period of the
    last send."""
    missed = int((now_s - tick_s) / period_s + 0.5)
    floor_s = last_send_s + 0.5 * period_s
    if max(now_s, tick_s + missed * period_s) < floor_s:
        missed = math.ceil((floor_s - tick_s) / period_s)
    return missed


@dataclass(frozen=True)
class Pacing:
    """How a scheduler keeps time: lockstep or real time, and its waits."""
    lockstep: bool = True
    speed: float | None = 1.0                # simulated s per wall s; None: as fast as it goes
    connect_timeout_s: float | None = None   # no controller within this: ConnectTimeout
    rt_priority: int = RT_FIFO               # real time: SCHED_FIFO priority to ask for (0: niceness only)
    spin_s: float | None = None              # the longest spin before a real-time deadline (None: a
                                             # fifth of the step period, at most 200 us; calibrated below)
    boot_wait_s: float = 0.02                # lockstep, before the controller's first answer


class Scheduler:
    def __init__(self, router, clock, node=None, link=None, *, pacing: Pacing = Pacing(), status=None,
                 observers=(), flushers=()):
        self.router, self.clock, self.node, self.link = router, clock, node, link
        lockstep, speed, spin_s = pacing.lockstep, pacing.speed, pacing.spin_s
        self.lockstep, self.speed = lockstep, speed
        self.rt_priority = pacing.rt_priority
        self.status = status                 # callable(node, scheduler) once a second
        self.observers = list(observers)     # .step(StepSample) after each step
        self.flushers = list(flushers)       # .flush() once a second (tlogs)
        step_wall = node.dt_s / speed if node is not None and speed else 0.0
        hi = spin_s if spin_s is not None else min(200e-6, 0.2 * step_wall) if step_wall else 200e-6
        self.spin = SpinMargin(min(20e-6, hi), hi)
        self.boot_wait_s = pacing.boot_wait_s
        self.connect_timeout_s = pacing.connect_timeout_s
        self.timing = Timing()
        self.stop = False
        self.t_wall0 = None
        self.next_status = 0.0
        self.next_flush = 0.0
        self._port_gen = 0
        self._port_lost = False
        self._disengaged_at = 0
        self._pending_obs = False
        self.probe: StallProbe | None = None     # real time: the account of each stall
        self._marks, self._prev_marks = StepMarks(), StepMarks()

    # -- housekeeping once per loop -------------------------------------------------
    def _service(self, now: float) -> None:
        node, link = self.node, self.link
        if node is not None and link is not None:
            port = link.port
            lost = getattr(port, "lost", False)
            if lost != self._port_lost:
                self._port_lost = lost
                node.event("link", f"{port.url}: device lost, retrying (the simulation keeps its state)"
                           if lost else f"{port.url}: device back")
            gen = getattr(port, "accepts", 0) + getattr(port, "reopens", 0)
            if gen != self._port_gen:
                self._port_gen = gen
                node.reconnected(now)
        self.router.tick(now)
        if now >= self.next_flush:
            self.next_flush = now + 0.25          # a killed process loses at most this much log
            for f in self.flushers:
                f.flush()
        if now >= self.next_status:
            self.next_status = now + 1.0
            if self.status is not None:
                self.status(node, self, now)

    def _observe(self) -> None:
        if self._pending_obs:
            self._pending_obs = False
            t = self.timing
            s = self.node.sample(t.last_err_s, t.overruns, self.clock.unix_s())
            for o in self.observers:
                o.step(s)

    # -- serving (no simulation in this process) ---------------------------------
    def serve(self, until=lambda: False) -> None:
        """Dispatch and run timers until `stop` or `until()`; block in the OS between messages."""
        gc.freeze()          # as in run(): a full collection scans only what serving makes
        try:
            self._serve(until)
        finally:
            gc.unfreeze()

    def _serve(self, until) -> None:
        clock, router = self.clock, self.router
        last_rx = gap = -1.0
        while not self.stop and not until():
            now = clock.monotonic()
            self._service(now)
            if router.pump_all():
                gap, last_rx = now - last_rx, now
                continue
            # A peer stepping as fast as it goes sends again within a fraction of a ms: wait
            # for that briefly in user space (a wake-up from select costs more than the wait);
            # otherwise block in the OS.
            if 0.0 <= gap < HOT_GAP_S and now - last_rx < HOT_SPIN_S:
                continue
            router.wait(max(0.0, min(IDLE_WAIT_S, self.next_status - now)))

    # -- the HIL loop ----------------------------------------------------------------
    def wait_handshake(self) -> bool:
        """Heartbeats out, read until the controller's first heartbeat (if the profile waits)."""
        clock, node = self.clock, self.node
        t0 = clock.monotonic()
        while not node.started and not self.stop:
            now = clock.monotonic()
            self._service(now)
            if self.router.pump_all():
                continue
            if self.connect_timeout_s is not None and now - t0 > self.connect_timeout_s:
                raise ConnectTimeout(f"no controller after {self.connect_timeout_s:g} s: "
                                     f"{node.stage} -- {node.diagnosis(self.link.stats())}")
            if not node.started:
                nxt = min(self.next_status, node.next_heartbeat_s)
                self.router.wait(max(0.0, min(IDLE_WAIT_S, nxt - now)))
        return node.started

    def run(self, duration_s: float | None = None) -> None:
        """Step until `duration_s` of simulated time after the controller's first answer."""
        node = self.node
        node.start(int(self.clock.unix_s() * 1e6))
        if self.speed:
            self.clock.precise_wakeups()
        if not self.wait_handshake():
            return
        for o in self.observers:               # a recorder in its own process: open before step 0
            ready = getattr(o, "wait_ready", None)
            if ready is not None:
                ready()
        # time_usec (and the tlog's clock) count from the first sensor step: in real time
        # at 1x, simulated time then keeps to the wall clock
        node.start(int(self.clock.unix_s() * 1e6))
        realtime = bool(self.speed) and not self.lockstep
        nice0 = self.clock.priority() if realtime else None
        if realtime:
            node.event("priority", self.clock.raise_priority(fifo=self.rt_priority))
        # Everything built so far lives as long as the run: out of the collector's sight, a
        # full collection scans only what the loop makes (a few ms of pause, not 10-40).
        gc.freeze()
        self.probe = StallProbe(self.clock) if realtime else None
        try:
            if self.probe is not None:
                with self.probe:
                    self._loop(duration_s)
            else:
                self._loop(duration_s)
        finally:
            gc.unfreeze()
            if nice0 is not None:
                self.clock.restore_priority(nice0)
            self._link_errors()
            self._observe()

    def _link_errors(self) -> None:
        """At the end of a run, the frames the controller's link rejected (a noisy serial line
        or a wrong baud rate), as an event of the summary and the recording."""
        link = self.link
        bad = getattr(link, "bad_frames", 0)
        if bad:
            self.node.event("link", f"{bad} bad frames (failed CRC or framing; one damaged frame may "
                            f"count twice as the parser finds its way back), {link.rx_msgs} good "
                            f"messages received")

    def _loop(self, duration_s: float | None) -> None:
        node, clock, link = self.node, self.clock, self.link
        self.t_wall0 = clock.monotonic()
        step_wall = node.dt_s / self.speed if self.speed else 0.0
        next_tick = self.t_wall0
        health = node.health
        lockstep = self.lockstep
        timeout = self.connect_timeout_s
        while not self.stop:
            t_answer = health.first_actuator_t
            if t_answer is None:
                if timeout is not None and clock.monotonic() - self.t_wall0 > timeout:
                    raise ConnectTimeout(f"no actuator message after {timeout:g} s: "
                                         f"{node.stage} -- {node.diagnosis(link.stats())}")
            elif duration_s is not None and node.t_s - t_answer >= duration_s - 1e-9:
                return
            if lockstep:
                self._lockstep_step(step_wall)
            else:
                left = None if duration_s is None or t_answer is None else \
                    int((t_answer + duration_s - node.t_s) / node.dt_s + 1e-6)
                next_tick = self._realtime_step(next_tick, step_wall, left)

    def _lockstep_step(self, step_wall: float) -> None:
        """One step in lockstep. The controller waits for this step's sensors (once it
        answers at all): they go out first; housekeeping and logging follow while it
        computes, and the wait for its answer reads every link."""
        node, clock = self.node, self.clock
        before = node.c.actuator_msgs
        self.link.send_all(node.sensor_messages())
        self._service(clock.monotonic())
        self._observe()
        if step_wall:
            # Paced: sleep to the next step's deadline first; the answer arrives meanwhile,
            # so one wake-up per step. The clock here is time_usec, not the wall: no spin,
            # a late wake-up changes nothing.
            self._sleep_until(self.t_wall0 + (node.k + 1) * step_wall, spin=False)
        # Before the first answer (controller booting) wait only briefly per step, so the
        # step the first answer lands on does not depend on wall timing.
        self._wait_answer(before, None if self.engaged else self.boot_wait_s)
        node.step()
        self._pending_obs = True

    def _realtime_step(self, next_tick: float, step_wall: float, left: int | None = None) -> float:
        """One step in real time (step_wall 0: as fast as it goes); returns the next tick.

        A board stamps each sample when it arrives, so a sample sent late reads as motion:
        the missed steps are never sent back to back. A tick that starts half a period or
        more late, or within half a period of the last send's end (a send the OS held up),
        is not sent at all: the physics steps through it and any others missed (counted)
        to the tick `_ticks_to_skip` names, waits for it if it is still ahead, and sends
        that. So every sample goes out within half a period of its tick and at least half
        a period after the one before. `left`: the steps the run has left (a catch-up
        never steps past its end)."""
        node, router, tm, mono = self.node, self.router, self.timing, self.clock.monotonic
        m, probe = self._marks, self.probe
        m.start = mono()
        self._service(m.start)
        m.serviced = mono()
        if step_wall:
            now = m.woke = self._sleep_until(next_tick)
            err = now - next_tick
            tm.last_err_s = err
            if len(tm.period_err_s) < 2_000_000:
                tm.period_err_s.append(err)
            if err > tm.longest_stall_s:
                tm.longest_stall_s = err
            if err > step_wall:
                tm.overruns += 1
            if probe is not None:
                m.gc_s = probe.gc_s
                probe.tick(now)
                if err >= STALL_S:
                    text = probe.account(err, self._prev_marks, m, next_tick)
                    if text is not None:
                        node.event("stall", text)
            missed = _ticks_to_skip(next_tick, now, self._prev_marks.sent, step_wall)
            if left is not None and missed >= left:
                missed = max(0, left - 1)
            if missed:
                router.pump_all()
                node.skip(missed)
                next_tick += missed * step_wall
                self._sleep_until(next_tick)
            next_tick += step_wall
        else:
            router.pump_all()
        # From the tick to the send only the sensors are built: what arrived meanwhile is
        # read after the send, before the physics step that uses it.
        self.link.send_all(node.sensor_messages())
        m.sent = mono()
        gap = m.sent - self._prev_marks.sent
        if step_wall and gap < tm.closest_sends_s:
            tm.closest_sends_s = gap        # a burst would show here
        self._observe()            # log the last step while the controller computes
        m.logged = mono()
        router.pump_all()
        node.step()
        self._pending_obs = True
        m.stepped = mono()
        self._marks, self._prev_marks = self._prev_marks, m
        return next_tick

    @property
    def engaged(self) -> bool:
        """Lockstep proper: the controller answers every step (until a timeout)."""
        return self.node.answered > self._disengaged_at

    def _wait_answer(self, before: int, grace_s: float | None) -> None:
        """Wait for an accepted actuator message after `before`; grace_s: short quiet wait (boot).
        Blocks in the OS while nothing has arrived; at --speed max it first polls for at most
        HOT_SPIN_S, since the answer usually comes sooner than a wake-up from select."""
        node, router, clock = self.node, self.router, self.clock
        c = node.c
        t0 = clock.monotonic()
        tm = self.timing
        try:
            hot = self.speed is None          # as fast as it goes: the answer is due any moment
            while c.actuator_msgs == before:
                if router.pump_all():
                    continue
                now = clock.monotonic()
                if hot and now - t0 < HOT_SPIN_S:
                    continue
                timeout = node.profile.lockstep_timeout_s
                deadline = t0 + (grace_s if grace_s is not None else timeout)
                if now > deadline:
                    if grace_s is not None:
                        return
                    c.lockstep_timeouts += 1
                    self._disengaged_at = node.answered
                    node.enter_failsafe(f"no answer in lockstep for {timeout:.1f} s")
                    node.event("lockstep", node.unanswered(timeout))
                    return
                router.wait(deadline - now)
        finally:
            tm.wait_s += clock.monotonic() - t0

    def _sleep_until(self, t: float, spin: bool = True) -> float:
        """Sleep in the OS until the calibrated margin before `t`, then spin the margin
        (spin=False: sleep to `t` itself; the OS may wake us a few us early). Returns the
        time it returned at.

        The sleep does not watch the links: on a VM each wake-up costs 25-40 us of CPU, and
        an answer arriving mid-period would wake us once more per step. Whatever arrives
        waits in the socket buffer until the step reads it."""
        clock, sm = self.clock, self.spin
        mono = clock.monotonic
        margin = sm.margin_s if spin else 0.0
        now = mono()
        target = t - margin
        if target - now > 20e-6:
            clock.sleep(target - now)
            now = mono()
            if spin and now >= target:     # what the margin is calibrated on (unused without a spin)
                sm.late(now - target)
        if spin:
            self.timing.spin_margin_s = margin
            while now < t:
                now = mono()
        return now
