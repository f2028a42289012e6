"""The scheduler: the one loop of a process, and the only user of the wall clock.

It drives a router (links <-> nodes). With a HIL node it steps the simulation,
in lockstep (each sensor step waits for the controller's answer) or in real
time, paced by `speed` (None = as fast as it goes). Without one it serves:
reads, dispatches and runs node timers until stopped (the KK-2's own process).
Between events it blocks in the OS (select), spinning only briefly before a
deadline or while an answer is due any moment.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ConnectTimeout


@dataclass
class Timing:
    """Real-time pacing figures (seconds); empty in lockstep."""
    period_err_s: list = field(default_factory=list)
    overruns: int = 0
    max_overrun_s: float = 0.0
    last_err_s: float = 0.0


class Scheduler:
    def __init__(self, router, clock, node=None, link=None, *, lockstep: bool = True,
                 speed: float | None = 1.0, status=None, observers=(), spin_s: float = 0.01,
                 boot_wait_s: float = 0.02, connect_timeout_s: float | None = None, flushers=()):
        self.router, self.clock, self.node, self.link = router, clock, node, link
        self.lockstep, self.speed = lockstep, speed
        self.status = status                 # callable(node, scheduler) once a second
        self.observers = list(observers)     # .step(StepSample) after each step
        self.flushers = list(flushers)       # .flush() once a second (tlogs)
        self.spin_s, self.boot_wait_s = spin_s, boot_wait_s
        self.connect_timeout_s = connect_timeout_s
        self.timing = Timing()
        self.stop = False
        self.t_wall0 = None
        self.t_start = None
        self.next_status = 0.0
        self.next_flush = 0.0
        self._port_gen = 0
        self._port_lost = False
        self._disengaged_at = 0
        self._pending_obs = False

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
        """Dispatch and run timers until `stop` or `until()`; block between events."""
        clock, router = self.clock, self.router
        self.t_start = clock.monotonic()
        last_rx = self.t_start
        while not self.stop and not until():
            now = clock.monotonic()
            self._service(now)
            if router.pump_all():
                last_rx = now
                continue
            if now - last_rx > self.spin_s:
                router.wait(max(0.0, min(0.05, self.next_status - now)))

    # -- the HIL loop ----------------------------------------------------------------
    def wait_handshake(self) -> bool:
        """Heartbeats out, read until the controller's first heartbeat (if the profile waits)."""
        clock, node = self.clock, self.node
        t0 = self.t_start = clock.monotonic()
        while not node.started and not self.stop:
            now = clock.monotonic()
            self._service(now)
            self.router.pump_all()
            if self.connect_timeout_s is not None and now - t0 > self.connect_timeout_s:
                raise ConnectTimeout(f"no controller after {self.connect_timeout_s:g} s: "
                                     f"{node.stage} -- {node.diagnosis(self.link.stats())}")
            if not node.started:
                self.router.wait(0.02)
        return node.started

    def run(self, duration_s: float | None = None) -> None:
        """Step until `duration_s` of simulated time after the controller's first answer."""
        node = self.node
        node.start(int(self.clock.unix_s() * 1e6))
        if not self.wait_handshake():
            return
        # time_usec (and the tlog's clock) count from the first sensor step: in real time
        # at 1x, simulated time then keeps to the wall clock
        node.start(int(self.clock.unix_s() * 1e6))
        try:
            self._loop(duration_s)
        finally:
            self._observe()

    def _loop(self, duration_s: float | None) -> None:
        node, clock, router, link = self.node, self.clock, self.router, self.link
        self.t_wall0 = clock.monotonic()
        step_wall = node.dt_s / self.speed if self.speed else 0.0
        next_tick = self.t_wall0
        tm = self.timing
        errs = tm.period_err_s
        while not self.stop:
            t_answer = node.health.first_actuator_t
            if duration_s is not None and t_answer is not None and node.t_s - t_answer >= duration_s - 1e-9:
                return
            now = clock.monotonic()
            self._service(now)
            if self.connect_timeout_s is not None and t_answer is None and \
                    now - self.t_wall0 > self.connect_timeout_s:
                raise ConnectTimeout(f"no actuator message after {self.connect_timeout_s:g} s: "
                                     f"{node.stage} -- {node.diagnosis(link.stats())}")
            if not self.lockstep and step_wall:
                now = self._sleep_until(next_tick)
                err = now - next_tick
                tm.last_err_s = err
                if len(errs) < 2_000_000:
                    errs.append(err)
                if err > step_wall:
                    tm.overruns += 1
                    tm.max_overrun_s = max(tm.max_overrun_s, err)
                    if err > 10 * step_wall:          # fell far behind: do not try to catch up
                        next_tick = now
                next_tick += step_wall
            router.pump_all()
            before = node.answered
            for m in node.sensor_messages():
                link.send(m)
            self._observe()            # log the last step while the controller computes
            if self.lockstep:
                # Before the first answer (controller booting) wait only briefly per step,
                # so the step the first answer lands on does not depend on wall timing.
                self._wait_answer(before, None if self.engaged else self.boot_wait_s)
            else:
                router.pump_all()
            node.step()
            self._pending_obs = True
            if self.lockstep and step_wall:
                self._sleep_until(self.t_wall0 + node.t_s / self.speed)

    @property
    def engaged(self) -> bool:
        """Lockstep proper: the controller answers every step (until a timeout)."""
        return self.node.answered > self._disengaged_at

    def _wait_answer(self, before: int, grace_s: float | None) -> None:
        """Wait for an accepted actuator message after `before`; grace_s: short quiet wait (boot)."""
        node, router, clock = self.node, self.router, self.clock
        timeout = node.profile.lockstep_timeout_s
        t0 = clock.monotonic()
        deadline = t0 + (grace_s if grace_s is not None else timeout)
        spin_until = t0 + self.spin_s
        while node.answered == before:
            if router.pump_all():
                continue
            now = clock.monotonic()
            if now > deadline:
                if grace_s is not None:
                    return
                node.c.lockstep_timeouts += 1
                self._disengaged_at = node.answered
                node.enter_failsafe(f"no answer in lockstep for {timeout:.1f} s")
                node.event("lockstep", f"lockstep: no HIL_ACTUATOR_CONTROLS for HIL_SENSOR "
                           f"time_usec={node.time_usec} within {timeout:.1f} s "
                           f"(controller stopped, or not answering each sensor step?)")
                return
            if now > spin_until:
                router.wait(min(0.002, deadline - now))

    def _sleep_until(self, t: float) -> float:
        """Block to just before the deadline, then spin the last stretch."""
        clock = self.clock
        now = clock.monotonic()
        if t - now > 0.0015:
            clock.sleep(t - now - 0.001)
        while True:
            now = clock.monotonic()
            if now >= t:
                return now
