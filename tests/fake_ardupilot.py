"""A stand-in for ArduCopter SITL's JSON wire (the real one runs in tests/hil/test_ardupilot.py
when ARDUPILOT_ROOT is set): sends servo packets over a real UDP socket, as ArduPilot does,
and waits for each answer. Also ArduPilot's parser of the answer, in Python."""
from __future__ import annotations

import re
import socket
import threading
import time

from xquad_hil.hil import json_codec
from xquad_hil.session import SessionConfig, build_session

HOVER_PWM = 1575            # paper-x hovers at throttle 0.57: 1000 + 575 us


def pwm16(*motors: int) -> list[int]:
    return list(motors) + [1000] * (16 - len(motors))


class FakeArduPilot(threading.Thread):
    """Runs `script`: items ("frame", count, rate_hz, pwm) wait for an answer;
    ("raw", bytes) send and expect none; ("when", predicate, s): go on s after it holds. Answers (or None) land in `answers`, one a frame or raw item."""

    def __init__(self, port: int, script, wait_s: float = 2.0, on_done=None):
        super().__init__(daemon=True)
        self.port, self.script, self.wait_s, self.on_done = port, list(script), wait_s, on_done
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = self.sock.getsockname()
        self.answers: list = []
        self.error = None

    def run(self):
        try:
            for item in self.script:
                if item[0] == "frame":
                    _, count, rate, pwm = item
                    self.sock.sendto(json_codec.servo_packet(rate, count, pwm), ("127.0.0.1", self.port))
                    self.answers.append(self._recv(self.wait_s))
                elif item[0] == "when":
                    while not item[1]():
                        time.sleep(0.005)
                    time.sleep(item[2])
                else:
                    self.sock.sendto(item[1], ("127.0.0.1", self.port))
                    self.answers.append(self._recv(0.05))
        except Exception as e:          # reported by the test
            self.error = e
        finally:
            self.sock.close()
            if self.on_done:
                self.on_done()

    def _recv(self, timeout_s: float):
        self.sock.settimeout(timeout_s)
        try:
            return self.sock.recv(65536)
        except socket.timeout:
            return None


def session(logdir, profile="ardupilot-sitl", **kw):
    return build_session(SessionConfig(profile, link_url="udpin://127.0.0.1:0", log_dir=logdir,
                                       speed=None, tag="t", connect_timeout_s=10.0, **kw))


def fly(sess, *fakes) -> None:
    """Run the session until every fake has finished its script."""
    left = [len(fakes)]
    lock = threading.Lock()

    def done():
        with lock:
            left[0] -= 1
            if not left[0]:
                sess.scheduler.stop = True
    for f in fakes:
        f.on_done = done
        f.start()
    try:
        sess.scheduler.run()
    finally:
        sess.close()
    for f in fakes:
        f.join(5)
        assert f.error is None, f.error


# -- SIM_JSON.cpp's parse_sensors, in Python ------------------------------------------------
KEYS = (("", "timestamp", 1, True), ("imu", "gyro", 3, True), ("imu", "accel_body", 3, True),
        ("", "position", 3, True), ("", "attitude", 3, False), ("", "quaternion", 4, False),
        ("", "velocity", 3, True), ("", "rng_1", 1, False))
_NUM = r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?inf|nan)"


def ardupilot_parse(line: bytes) -> dict:
    """What ArduPilot reads from one state line: strstr for the section, then for the key from
    one character past the section's start; the value starts right after `key":` (atof, or
    sscanf "[%f, %f, %f]": a literal '[' first, so a space after the colon fails)."""
    assert line.startswith(b"\n") and line.endswith(b"\n") and line.count(b"\n") == 2
    js = line.decode().strip("\n")
    out = {}
    for section, key, n, required in KEYS:
        p = js.find(section)
        q = js.find(key, p + len(section) + 1) if p >= 0 else -1
        if q < 0:
            assert not required, f"ArduPilot: Failed to find {section}/{key}"
            continue
        v = js[q + len(key) + 2:]
        if n == 1:
            out[key] = float(re.match(_NUM, v).group(1))
            continue
        m = re.match(r"\[" + r"\s*,".join([_NUM] * n) + r"\s*\]", v)
        assert m, f"ArduPilot: Failed to parse vector for {section}/{key}: {v[:40]!r}"
        out[key] = tuple(float(x) for x in m.groups())
    assert "quaternion" in out or "attitude" in out, "ArduPilot: Did not receive attitude or quaternion"
    return out
