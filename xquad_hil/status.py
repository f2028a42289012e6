"""What a person sees while a run goes on: one live line on a terminal (redrawn in
place, at most 79 columns), nothing of it when the output is piped or with --quiet.
Hints (what a stuck handshake stage most likely means) are printed as their own
lines when the stage changes.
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
        """A permanent line (a banner, a hint): on a terminal only, like the live line."""
        if not self.enabled:
            return
        self.clear()
        self.stream.write(text + "\n")
        self.stream.flush()

    def clear(self) -> None:
        if self.drawn:
            self.stream.write("\r" + " " * self.drawn + "\r")
            self.stream.flush()
            self.drawn = 0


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
        if stage != self.stage:
            self.stage = stage
            if self.hints and stage not in ("armed", "link saturated"):
                self.p.line(f"xquad-hil: {stage} -- {node.diagnosis(sched.link.stats())}")
        self.p.show(line)


class Kk2Status:
    """The live line of `xquad-hil kk2`: armed or not, sensor rate, link."""

    def __init__(self, progress: Progress):
        self.p = progress
        self.rates = Rates()

    def __call__(self, kk2, link, now: float) -> None:
        hz, = self.rates(now, kk2.loops)
        state = "armed" if kk2.board.armed else "disarmed"
        self.p.show(f"[kk2] {state}: {hz:.0f} sensor msgs/s, {link.rx_msgs} in, {link.tx_msgs} out"
                    f"{', bad ' + str(link.bad_frames) if link.bad_frames else ''}")
