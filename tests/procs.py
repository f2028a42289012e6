"""Processes in tests: the recorder's, found and waited for in tests that kill its bridge,
and the ones a test leaves running, ended after it (conftest.py).

The recorder runs in a session of its own and outlives a kill -9 of the bridge: it
writes all it got, then exits. A test reads the recording only once it has exited."""
import os
import signal
import time


def children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(c) for c in f.read().split()]
    except FileNotFoundError:
        return []


def cmdline(pid: int) -> bytes:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read()
    except FileNotFoundError:
        return b""


def recorder_of(pid: int) -> int | None:
    """The recorder process a bridge started, if it runs yet."""
    return next((c for c in children(pid) if b"record.process" in cmdline(c)), None)


def wait_recorder_exit(rec: int, timeout_s: float = 20.0) -> None:
    """Until the recorder has written everything and exited (it is not our child: poll /proc)."""
    t0 = time.monotonic()
    while b"record.process" in cmdline(rec):
        assert time.monotonic() - t0 < timeout_s, "the recorder did not finish"
        time.sleep(0.05)


def running(pid: int) -> bool:
    """Alive and not a zombie waiting to be reaped."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, IndexError):
        return False


KEPT = (b"multiprocessing.resource_tracker", b"multiprocessing.forkserver")   # the interpreter's own helpers


def end_leftovers(before: set[int]) -> list[str]:
    """Kill (SIGKILL, its whole session if it leads one) every child of this process started
    since `before` that still runs, but multiprocessing's helpers (they serve the process for
    its lifetime); returns their command lines."""
    ended = []
    for pid in children(os.getpid()):
        cmd = cmdline(pid)
        if pid in before or not running(pid) or any(k in cmd for k in KEPT):
            continue
        ended.append(cmd.replace(b"\0", b" ").decode(errors="replace").strip())
        try:
            if os.getpgid(pid) == pid:
                os.killpg(pid, signal.SIGKILL)
            else:
                os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return ended
