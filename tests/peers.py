"""Flights with a peer (PX4 SITL, jMAVSim, ArduPilot SITL) one at a time.

Their ports are fixed (PX4's tcp 4560 and udp 14550, ArduPilot's instance ports) and their
flights are real time on a small machine: two at once, or one beside another run's, collide
or starve each other. So:

- `PEERS`, a module's `pytestmark`: its tests run on one xdist worker (`--dist loadgroup`,
  the README's test command), one after another;
- `one_peer_at_a_time()`, around anything that starts a peer: a lock on a file every
  process of this machine shares (any pytest worker, any run, `python tests/px4_flight.py`
  by hand), so flights wait for each other whatever the test command. The kernel frees it
  when its holder dies;
- `loaded(s)`: a wait for a peer's start or answer, sized for a loaded 2-core machine.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import tempfile
import time
from pathlib import Path

import pytest

PEERS = pytest.mark.xdist_group("peers")
LOCK = Path(os.environ.get("XQUAD_PEER_LOCK", Path(tempfile.gettempdir()) / "xquad-hil-peers.lock"))
# A peer's waits were sized on an idle machine; beside the suite's other worker and other
# users' work on both cores its start and its answers come later (docs/px4.md).
LOADED = 3.0


def loaded(idle_s: float) -> float:
    """A wait (s) measured on an idle machine, for a loaded one."""
    return idle_s * LOADED


@contextlib.contextmanager
def one_peer_at_a_time():
    """Hold the machine's peer lock while the block runs (waiting for it first, said on stderr)."""
    LOCK.parent.mkdir(parents=True, exist_ok=True)
    with open(LOCK, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            t0 = time.monotonic()
            print(f"peers: waiting for {LOCK} (another peer flight)", file=sys.stderr)
            fcntl.flock(f, fcntl.LOCK_EX)
            print(f"peers: waited {time.monotonic() - t0:.0f} s", file=sys.stderr)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
