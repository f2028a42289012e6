"""The peer harness without a peer: a flight that gets no data says what it missed (no
ZeroDivisionError), and the peers' lock lets one flight through at a time."""
import subprocess
import sys
import time

import pytest

import px4_flight as pf
from peers import one_peer_at_a_time


def test_no_data_is_said_not_divided_by():
    with pytest.raises(RuntimeError, match=r"^no LOCAL_POSITION_NED from PX4 in the 5 s after landing "
                                           r"\(2 in all, the last [\d.]+ s ago\)$"):
        pf.got([], "LOCAL_POSITION_NED from PX4 in the 5 s after landing", [(time.time() - 7, 0), (time.time() - 6, 0)])
    with pytest.raises(RuntimeError, match=r"^no ATTITUDE \(0 in all\)$"):
        pf.got([], "ATTITUDE", [])
    assert pf.got([(1.0,)], "x") == [(1.0,)]


def test_one_peer_flight_at_a_time_across_processes(tmp_path, monkeypatch):
    """A second process wanting the lock waits until the first lets it go (a lock of this
    test's own: the machine's may be held by a real flight)."""
    import os
    import peers
    lock = tmp_path / "peers.lock"
    monkeypatch.setattr(peers, "LOCK", lock)
    code = ("import sys, time; sys.path.insert(0, sys.argv[1]); from peers import one_peer_at_a_time\n"
            "with one_peer_at_a_time():\n    print(time.monotonic(), flush=True)\n")
    with one_peer_at_a_time():
        p = subprocess.Popen([sys.executable, "-c", code, str(pf.REPO / "tests")], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=dict(os.environ, XQUAD_PEER_LOCK=str(lock)))
        waiting = p.stderr.readline()                 # it says it waits, and does
        time.sleep(0.1)
        released = time.monotonic()
        assert p.poll() is None and waiting == f"peers: waiting for {lock} (another peer flight)\n"
    out, err = p.communicate(timeout=20)
    assert p.returncode == 0 and float(out) >= released and err.startswith("peers: waited ")
