"""Finding and waiting for the recorder's process in tests that kill its bridge.

The recorder runs in a session of its own and outlives a kill -9 of the bridge: it
writes all it got, then exits. A test reads the recording only once it has exited."""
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
