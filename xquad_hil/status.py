"""What a person sees while a run goes on: one live line on a terminal (redrawn in
place, at most 79 columns), nothing of it when the output is piped or with --quiet.
Permanent lines, on a terminal and piped alike (not with --quiet): what `hil` or `kk2`
listens on or connects to and what it waits for, then each handshake stage reached with
what it most likely means. The summary after a stop (standard output: a result) names the
stage it stopped in.
"""
from __future__ import annotations

import sys

WIDTH = 79


class Progress:
    """A live line on a terminal; `enabled=None` means: only if the stream is a terminal."""

    def __init__(self, stream=None, enabled: bool | None = None, quiet: bool = False):
        self.stream = stream or sys.stderr
        tty = getattr(self.stream, "isatty", lambda: False)()
        self.enabled = (tty if enabled is None else enabled) and not quiet
        self.quiet = quiet
        self.drawn = 0

    def show(self, text: str) -> None:
        if not self.enabled:
            return
        text = text[:WIDTH]
        self.stream.write("\r" + text + " " * max(0, self.drawn - len(text)))
        self.stream.flush()
        self.drawn = len(text)

    def line(self, text: str) -> None:
        """A permanent line (a banner, a handshake stage, a hint): on a terminal above the
        live line; piped too (a script, a service or CI reads what the run waits for), but
        not with --quiet."""
        if self.quiet:
            return
        self.clear()
        self.stream.write(text + "\n")
        self.stream.flush()

    def clear(self) -> None:
        if self.drawn:
            self.stream.write("\r" + " " * self.drawn + "\r")
            self.stream.flush()
            self.drawn = 0


_HOW = {"udpin": "listening", "tcpin": "listening", "tcpout": "connecting", "udpout": "sending there"}


def link_where(port) -> str:
    """'on URL (what it does there)', a listener's port 0 shown as the port it was given."""
    u = port.url
    url = f"{u.scheme}://{u.host}:{port.local_port}" if u.scheme in ("udpin", "tcpin") else str(u)
    how = _HOW.get(u.scheme)
    return f"on {url}" + (f" ({how})" if how else "")


def controller_name(profile) -> str:
    """Who is at the other end, as a person would say it."""
    if profile.name.startswith("px4"):
        return "PX4"
    return "the KK-2" if profile.name == "kk2" else "the controller"


def hil_banner(profile, port, lockstep: bool) -> str:
    """The first line of `hil`: what it listens on or connects to, and what it waits for."""
    who = controller_name(profile)
    what = f"a heartbeat from {who}" if profile.wait_for_heartbeat else f"{who}'s first HIL_ACTUATOR_CONTROLS"
    return (f"xquad-hil hil: {profile.name}, {'lockstep' if lockstep else 'real time'}: waiting for {what} "
            f"{link_where(port)}; Ctrl-C to stop")


class Rates:
    """Per-second rates of counters between two status calls."""

    def __init__(self):
        self.last = None

    def __call__(self, now: float, *counts) -> list[float]:
        last, self.last = self.last, (now, counts)
        if last is None or now <= last[0]:
            return [0.0] * len(counts)
        return [(c - p) / (now - last[0]) for c, p in zip(counts, last[1])]


def hil_line(node, sched, now: float, rates: Rates) -> tuple[str, str]:
    """(live line <= 79 columns, stage) of a HIL run."""
    c, port = node.c, sched.link.port
    sensor_hz, bps = rates(now, c.sensor_msgs, port.tx_bytes + port.rx_bytes)
    pe = sched.timing.period_err_s[-250:]
    err = f" p99 {sorted(pe)[int(0.99 * (len(pe) - 1))] * 1e6:.0f}us" if pe else ""
    cap = port.capacity_bytes_s
    stage = node.stage
    if cap != float("inf"):
        load = f" link {bps / cap * 100:.0f}%"
        if bps > 0.9 * cap:
            stage = "link saturated"
    else:
        load = f" {bps / 1000:.0f} kB/s"
    wall = now - sched.t_wall0 if sched.t_wall0 else 0.0
    rtf = f" {node.t_s / wall:.1f}x" if wall > 0.5 else ""
    line = f"[{node.t_s:7.1f} s{rtf}] {stage}: {sensor_hz:.0f} Hz{err}{load}"
    return line[:WIDTH], stage


class HilStatus:
    """The scheduler's once-a-second status call for `hil` (and `fly`)."""

    def __init__(self, progress: Progress, hints: bool = True):
        self.p = progress
        self.rates = Rates()
        self.stage = None
        self.hints = hints

    def __call__(self, node, sched, now: float) -> None:
        line, stage = hil_line(node, sched, now, self.rates)
        if stage != self.stage and stage != "link saturated":       # saturation is no handshake stage
            self.stage = stage
            if self.hints:
                self.p.line(f"xquad-hil: {stage} at {node.t_s:.2f} s -- {node.diagnosis(sched.link.stats())}")
        self.p.show(line)


KK2_STAGES = ("waiting for a bridge", "a bridge talks, disarmed", "armed")


class Kk2Status:
    """`xquad-hil kk2`: the start line, a line per stage reached, the live line (armed or
    not, sensor rate, link) and the summary on a stop."""

    def __init__(self, progress: Progress):
        self.p = progress
        self.rates = Rates()
        self.stage = KK2_STAGES[0]
        self.kk2 = self.link = None

    def started(self, link) -> None:
        self.link = link
        self.p.line(f"xquad-hil kk2: the emulated KK-2 {link_where(link.port)}: waiting for a bridge's "
                    f"HIL_SENSOR; Ctrl-C to stop")

    def _stage(self) -> str:
        if self.kk2 is None or not self.link.rx_msgs:
            return KK2_STAGES[0]
        return KK2_STAGES[2] if self.kk2.board.armed else KK2_STAGES[1]

    def __call__(self, kk2, link, now: float) -> None:
        self.kk2, self.link = kk2, link
        stage = self._stage()
        if stage != self.stage:
            self.stage = stage
            self.p.line(f"xquad-hil kk2: {stage}")
        hz, = self.rates(now, kk2.loops)
        state = "armed" if kk2.board.armed else "disarmed"
        self.p.show(f"[kk2] {state}: {hz:.0f} sensor msgs/s, {link.rx_msgs} in, {link.tx_msgs} out"
                    f"{', bad ' + str(link.bad_frames) if link.bad_frames else ''}")

    def summary(self) -> str:
        """The run in one line, naming the stage it is in (after Ctrl-C or SIGTERM)."""
        link, loops = self.link, self.kk2.loops if self.kk2 is not None else 0
        counts = f": {loops} sensor messages answered, {link.rx_msgs} in, {link.tx_msgs} out" if link else ""
        return f"xquad-hil kk2: stopped in stage {self._stage()}{counts}"
