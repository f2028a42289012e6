"""The recorder in its own process, so Rerun's work never stalls the loop.

Building and sending a block costs milliseconds (longer than a step at 1 kHz), and
Rerun's bindings hold the GIL while they work, so neither slicing it into steps nor a
thread keeps a paced loop on time. The loop's side (`RecorderProcess`) turns each step
into its schema row and writes the rows, with new events and other sources' series,
through a pipe every BATCH_S of wall time, never blocking (what the pipe cannot take
yet waits for the next write). The child (`python -m xquad_hil.record.process`) feeds
a `Recorder` and cuts its blocks by the rows' wall time. Starting it also takes Rerun's
0.5 s import off the start-up path: the link listens and answers meanwhile, and the
scheduler waits for the recording to be open (`wait_ready`) only before the first step.
`fly` as fast as it goes records in the loop's process (see `process_factory`).

Lifetime: the child runs in its own session (Ctrl-C on the terminal, or a signal to the
bridge's process group, does not reach it), ignores SIGINT and SIGTERM, and ends when its
pipe closes, after writing everything it got: a kill -9 of the bridge loses at most the
last batch (BATCH_S). A recording error (a full disk) is the child's one line on its
stdout; the loop raises it.
"""
from __future__ import annotations

import os
import pickle
import struct
import subprocess
import sys
from pathlib import Path

from ..errors import UserError
from .schema import run_meta, schema_row

# Wall time between writes to the child: what a kill -9 of the bridge may lose (the bar is
# 0.5 s). Each write wakes the child: at 250 Hz beside the perf peer its process took 38 us
# a step in 50 ms batches, 26 in 0.25 s ones (medians of 3 interleaved runs).
BATCH_S = 0.25
# The child's Rerun blocks when it records to a file only: Rerun's cost is per block (a few ms
# of CPU for two dozen entities), so longer blocks cost less (at 250 Hz about 65 us a step at
# 0.35 s, 35 at 1 s). The child outlives the bridge and writes all it got however the bridge
# ends, so this bounds only what a kill of the recorder itself, or of the machine, loses. A
# live viewer keeps the Recorder's shorter default.
FILE_BLOCK_S = 1.0
_LEN = struct.Struct("<I")


class RecorderProcess:
    """An observer with a Recorder's face (`step`, `series`, `close`, `path`)."""

    def __init__(self, path: Path, airframe, *, meta: dict, spawn: bool = False):
        self.path = Path(path)
        here = str(Path(__file__).resolve().parents[2])      # this package, installed or not
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (here, os.environ.get("PYTHONPATH")))))
        # -P: not the working directory's copy of the package. Its own session: Ctrl-C on the
        # terminal and a kill of the bridge's process group do not reach it; it ends when the
        # pipe closes, after writing what it got.
        self.proc = subprocess.Popen([sys.executable, "-P", "-m", "xquad_hil.record.process"], env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None,
                                     start_new_session=True)
        self._fd = self.proc.stdin.fileno()
        try:
            import fcntl
            fcntl.fcntl(self._fd, 1031, 1 << 20)     # F_SETPIPE_SZ: 1 MB, a full-speed run's 0.3 s
        except (ImportError, OSError):
            pass
        self.proc.stdin.write(self._frame({"path": str(self.path), "airframe": airframe,
                                           "meta": meta, "spawn": spawn}))
        self.proc.stdin.flush()
        os.set_blocking(self._fd, False)
        self._pending = bytearray()
        self.ready = False
        self.rows: list[tuple] = []
        self.events: list = []
        self.extra: list = []
        self.events_sent = 0
        self.next_write = None
        self.closed = False

    @staticmethod
    def _frame(obj) -> bytes:
        b = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
        return _LEN.pack(len(b)) + b

    @property
    def pid(self) -> int:
        return self.proc.pid

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        """Block until the child has its recording open (Rerun imported). The scheduler calls
        this before the first step: rows then never pile up in the bridge while the child
        starts, so a kill -9 of the bridge, even early, loses at most the last batch."""
        if self.ready:
            return
        import select
        if not select.select([self.proc.stdout], [], [], timeout_s)[0]:
            self._end(kill=True)
            raise UserError(f"{self.path}: the recorder did not start in {timeout_s:g} s")
        line = self.proc.stdout.readline().decode(errors="replace").strip()
        if line != "ready":
            self._end()
            raise UserError(line or f"{self.path}: the recorder process ended (exit {self.proc.returncode})")
        self.ready = True

    def step(self, sample) -> None:
        self.rows.append(schema_row(sample))
        ev = sample.events
        if len(ev) > self.events_sent:
            self.events += ev[self.events_sent:]
            self.events_sent = len(ev)
        w = sample.wall_unix_s
        if self.next_write is None:
            self.next_write = w + BATCH_S
        elif w >= self.next_write:
            self.next_write = w + BATCH_S
            self._take()
            self._write()
        elif self._pending:
            self._write()                      # a backlog (a run faster than one pipe-full a batch)

    def series(self, entity: str, t_s: float, values) -> None:
        """Rows from another source (a controller's own estimate), sent with the next batch."""
        self.extra.append((entity, t_s, values))

    def _take(self) -> None:
        """What was gathered since the last batch, framed, onto the bytes waiting to be written."""
        if self.rows or self.events or self.extra:
            self._pending += self._frame(("rows", self.rows, self.events, self.extra))
            self.rows, self.events, self.extra = [], [], []

    def _write(self) -> None:
        """As much as the pipe takes now; a child that stopped says why."""
        try:
            while self._pending:
                n = os.write(self._fd, self._pending)
                del self._pending[:n]
        except BlockingIOError:
            pass
        except BrokenPipeError:
            self._pending.clear()
        if self.proc.poll() is not None:
            why = self._end()
            raise UserError(why or f"{self.path}: the recorder process ended "
                            f"(exit {self.proc.returncode}); the recording up to here is kept")

    def _end(self, kill: bool = False, wait_s: float = 0.0) -> str:
        """Close both pipes and reap the child (killed if asked, or if it outlives wait_s);
        returns its error line, if it left one (after "ready", at most that)."""
        self.closed = True
        if kill:
            self.proc.kill()
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(wait_s if wait_s > 0 else None)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        out = [ln.strip() for ln in self.proc.stdout.read().decode(errors="replace").splitlines()]
        self.proc.stdout.close()
        out = [ln for ln in out if ln and ln != "ready"]
        return out[-1] if out else ""

    def close(self, timeout_s: float = 60.0) -> None:
        """Send the rest, wait until the child has written and closed the file (a child stuck
        longer than timeout_s is killed; the recording up to its last block stays)."""
        if self.closed:
            return
        import select
        import time
        self._take()
        deadline = time.monotonic() + timeout_s
        while self._pending and time.monotonic() < deadline:
            if select.select([], [self._fd], [], max(0.0, deadline - time.monotonic()))[1]:
                try:
                    del self._pending[:os.write(self._fd, self._pending)]
                except BlockingIOError:
                    continue
                except BrokenPipeError:
                    break
        stuck = bool(self._pending)
        why = self._end(kill=stuck, wait_s=max(0.1, deadline - time.monotonic()))
        if stuck or self.proc.returncode != 0:
            raise UserError(why or f"{self.path}: the recorder process ended "
                            f"(exit {self.proc.returncode}); the recording up to here is kept")


def process_factory(scenario: str = "", spawn: bool = False, extra: dict | None = None,
                    paced_only: bool = False):
    """Like recording.recorder_factory(...), but the recorder runs in its own process.
    paced_only (`fly`): a run as fast as it goes records in this process instead; it keeps
    no deadline, and a short flight would wait longer for a second Rerun import (0.6 s) than
    it flies. `hil` always uses the process: its controller's time is the scarce one."""
    def make(path: Path, sess):
        if paced_only and sess.scheduler.speed is None:
            from .recording import recorder_factory
            return recorder_factory(scenario, spawn, extra)(path, sess)
        return RecorderProcess(path, sess.sim.airframe, meta=run_meta(sess, scenario, extra), spawn=spawn)
    return make


# -- the child ----------------------------------------------------------------------------
def _read(f):
    """The next message, or None at the end (a bridge killed mid-write leaves half a frame)."""
    h = f.read(_LEN.size)
    if len(h) < _LEN.size:
        return None
    n = _LEN.unpack(h)[0]
    b = f.read(n)
    return pickle.loads(b) if len(b) == n else None


def child() -> int:
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # the bridge decides when recording ends
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        os.nice(10)       # background work: a paced loop waking on a shared core goes first
    except OSError:
        pass
    # The status line goes to the bridge on a descriptor of our own; fd 1 becomes stderr, so a
    # viewer Rerun spawns (it inherits fd 1) never holds the bridge's pipe open or writes to it.
    status = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    f = sys.stdin.buffer
    init = _read(f)
    if init is None:
        return 0
    from .recording import Recorder

    def say(text: str) -> None:
        try:
            print(text, file=status, flush=True)
        except OSError:                         # the bridge is gone: write the file all the same
            pass

    rec, code = None, 0
    try:
        rec = Recorder(Path(init["path"]), init["airframe"], meta=init["meta"], spawn=init["spawn"],
                       **({} if init["spawn"] else {"max_wall_s": FILE_BLOCK_S}))
        say("ready")
        while (msg := _read(f)) is not None:
            _, rows, events, extra = msg
            for t, kind, text in events:
                rec.event(t, kind, text)
            for ent, t, values in extra:
                rec.series(ent, t, values)
            rec.add_rows(rows)
    except UserError as e:
        say(str(e))
        code = 2
    finally:
        if rec is not None:                     # whatever happened: what was sent is written
            try:
                rec.close()
            except UserError as e:
                say(str(e))
                code = 2
    return code


if __name__ == "__main__":
    raise SystemExit(child())
