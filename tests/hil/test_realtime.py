"""Real time against a board's timing: a stalled step is not followed by a burst.

A board in HITL stamps each HIL_SENSOR when it arrives. After a stall the bridge
steps the physics through the missed steps unsent (counted) and sends only the
newest sample, paced as before; here over a pty, the link a USB board is on."""
import gc
import os
import re
import time
import tty

import pytest

from fake_px4 import fly

STALL_S = 0.040          # the 30-44 ms stalls seen against a free-running PX4
DT_US = 4000             # the px4 profile's 250 Hz


class StallOnce:
    """An observer that blocks the loop once, as the OS or a collector might."""

    def __init__(self, at_step: int):
        self.at, self.n = at_step, 0

    def step(self, sample) -> None:
        self.n += 1
        if self.n == self.at:
            time.sleep(STALL_S)


def _fly_board(logdir, seconds: float, observers=()):
    """The px4 (HITL) profile in real time against a board-like controller over a pty."""
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    try:
        return fly(f"fd://{master}", f"serial://{os.ttyname(slave)}:921600", logdir, profile="px4",
                   duration=seconds, lockstep=False, speed=1.0, observers=observers)
    finally:
        os.close(slave)


def test_stall_skips_steps_instead_of_bursting(logdir):
    sess, fc = _fly_board(logdir, 2.0, observers=[StallOnce(at_step=250)])
    c, tm = sess.node.c, sess.scheduler.timing
    stall_steps = STALL_S / (DT_US * 1e-6)
    assert c.skipped_steps >= int(stall_steps) - 1            # the stall's steps were skipped ...
    assert tm.longest_stall_s >= STALL_S * 0.9
    t = [m.time_usec for m in fc.sensors]
    jumps = [(b - a) // DT_US - 1 for a, b in zip(t, t[1:])]
    assert all((b - a) % DT_US == 0 for a, b in zip(t, t[1:]))   # on the simulation's grid
    assert sum(jumps) == c.skipped_steps                       # ... never sent, each one counted
    k = max(range(len(jumps)), key=jumps.__getitem__)
    assert jumps[k] >= int(stall_steps) - 1
    # no burst: the ten samples after the hole arrive at the step rate, not back to back
    after = fc.recv_wall[k + 1:k + 11]
    assert len(after) == 10 and after[-1] - after[0] > 5 * DT_US * 1e-6
    assert tm.closest_sends_s >= 0.5 * DT_US * 1e-6       # the bridge's own measure of the same
    # simulated time kept to the wall clock through the stall
    wall = fc.recv_wall[-1] - fc.recv_wall[0]
    assert (t[-1] - t[0]) * 1e-6 == pytest.approx(wall, abs=0.02)
    # the stall's account puts the time where it went: in the step before, logging
    stalls = [txt for _, kind, txt in sess.node.events if kind == "stall"]
    assert stalls and stalls == sess.scheduler.probe.accounts
    late, log = (float(re.search(p, stalls[0]).group(1)) for p in (r"tick ([\d.]+) ms late", r"log ([\d.]+)"))
    assert late >= STALL_S * 1e3 * 0.9 and log >= STALL_S * 1e3 * 0.95


class Collect:
    """An observer that makes a full garbage collection scan many objects, once."""

    def __init__(self, at_step: int):
        self.at, self.n, self.junk = at_step, 0, None

    def step(self, sample) -> None:
        self.n += 1
        if self.n == self.at:
            self.junk = [[i] for i in range(400_000)]      # alive: the collector must scan them
            gc.collect()


def test_a_stall_in_the_garbage_collector_is_named(logdir):
    sess, _ = _fly_board(logdir, 1.5, observers=[Collect(at_step=150)])
    stalls = [txt for _, kind, txt in sess.node.events if kind == "stall"]
    if not stalls:
        pytest.skip("this machine collects 400,000 objects in under 10 ms")
    def figures(text):
        return tuple(float(re.search(p, text).group(1))
                     for p in (r"garbage collector ([\d.]+) ms", r"tick ([\d.]+) ms late"))
    gc_ms, late = max(map(figures, stalls))       # the collection's (a busy machine may add others)
    assert gc_ms >= 0.5 * late


def test_real_time_says_its_priority_once_and_gives_it_back(logdir):
    nice0 = os.getpriority(os.PRIO_PROCESS, 0)
    sess, _ = _fly_board(logdir, 0.5)
    said = [text for _, kind, text in sess.node.events if kind == "priority"]
    assert len(said) == 1 and said[0].startswith(("scheduling priority: SCHED_FIFO ", "scheduling priority: nice "))
    assert os.getpriority(os.PRIO_PROCESS, 0) == nice0 and os.sched_getscheduler(0) == os.SCHED_OTHER


@pytest.mark.parametrize("fifo", [0, 37])
def test_the_priority_asked_for_is_the_one_taken(fifo):
    from xquad_hil.clock import Clock
    nice0 = Clock.priority()
    try:
        said = Clock.raise_priority(fifo=fifo)
        if fifo and os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO:
            assert said.startswith(f"scheduling priority: SCHED_FIFO {fifo} ")
            assert os.sched_getparam(0).sched_priority == fifo
        else:                                  # 0, or no permission: niceness only
            assert said.startswith("scheduling priority: nice ") and os.sched_getscheduler(0) == os.SCHED_OTHER
    finally:
        Clock.restore_priority(nice0)
    assert os.sched_getscheduler(0) == os.SCHED_OTHER and Clock.priority() == nice0


@pytest.mark.parametrize("late_ms, last_send_ms, skip", [
    (0.0, -4.0, 0),         # on time, the last send a period ago
    (1.9, -4.0, 0),         # under half a period late: sent
    (2.1, -4.0, 1),         # over: the next tick, 1.9 ms ahead
    (12.2, -30.0, 3),       # a stall: to the nearest tick (0.2 ms behind)
    (12.2, 12.1, 4),        # ... which would follow a send that only just ended: one more
    (0.0, -0.1, 1),         # on time, but the last send (its tick 4 ms ago) ended 3.9 ms late
])
def test_which_ticks_a_late_step_skips(late_ms, last_send_ms, skip):
    from xquad_hil.hil.scheduler import _ticks_to_skip
    period = DT_US * 1e-6
    tick = 100.0
    n = _ticks_to_skip(tick, tick + late_ms * 1e-3, tick + last_send_ms * 1e-3, period)
    assert n == skip
    send = max(tick + late_ms * 1e-3, tick + n * period)
    assert send - (tick + n * period) < 0.5 * period                 # within half a period of its tick
    assert send - (tick + last_send_ms * 1e-3) >= 0.5 * period - 1e-12   # and of the send before
