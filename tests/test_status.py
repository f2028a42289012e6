"""What a person sees: a live line of at most 79 columns on a terminal, none when piped; `hil`
and `kk2` say where they wait, each stage reached and the stage they stopped in, piped too."""
import os
import pty
import re
import select
import signal
import subprocess
import sys
import time


def _live(out: str) -> list[str]:
    return [seg for seg in out.split("\r") if seg.startswith("[")]


def _run_on_pty(args, until, timeout_s=60.0):
    """Run on a terminal until `until(output so far)` holds (or timeout_s), then SIGTERM."""
    m, s = pty.openpty()
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", *args], stdout=s, stderr=s,
                         stdin=subprocess.DEVNULL)
    os.close(s)
    out = b""
    t_end = time.monotonic() + timeout_s
    os.set_blocking(m, False)
    stopped = False
    while True:
        if not stopped and (time.monotonic() > t_end or until(out.decode(errors="replace"))):
            p.terminate()                     # SIGTERM: the summary so far
            stopped, t_end = True, time.monotonic()
        try:
            d = os.read(m, 65536)
        except BlockingIOError:
            if p.poll() is not None and time.monotonic() > t_end:
                break
            time.sleep(0.02)
            continue
        except OSError:                       # EIO: the other end closed
            break
        if not d:
            break
        out += d
    p.wait(10)
    os.close(m)
    return p.returncode, out.decode(errors="replace")


def test_fly_shows_a_live_line_on_a_terminal_and_the_summary_after_ctrl_c(tmp_path):
    code, out = _run_on_pty(["fly", "--realtime", "--link", "mem", "--no-rerun", "--log-dir", str(tmp_path)],
                            until=lambda o: len(_live(o)) >= 3)
    live = _live(out)
    assert len(live) >= 2 and all(len(seg.rstrip()) <= 79 for seg in live)
    assert any("1.0x" in seg for seg in live)                       # real-time factor
    assert code == 143 and "the flight so far, not judged" in out and "logs:" in out   # SIGTERM: summary, logs


def test_fly_is_quiet_when_piped(tmp_path):
    p = subprocess.run([sys.executable, "-m", "xquad_hil", "fly", "--link", "mem", "--no-rerun", "--log-dir",
                        str(tmp_path), "--scenario", "yaw-step"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    assert "\r" not in p.stderr and "\r" not in p.stdout


class StderrLines:
    """A process's stderr (a pipe: no terminal) read line by line with raw reads of the
    descriptor, so no line waits unseen in a file object's buffer."""

    def __init__(self, p):
        self.fd, self.seen, self.tail = p.stderr.fileno(), [], b""

    def until(self, want: str, timeout_s: float = 20.0) -> None:
        """Read until a line contains `want`."""
        t_end = time.monotonic() + timeout_s
        while not any(want in x for x in self.seen):
            r, _, _ = select.select([self.fd], [], [], max(0.0, t_end - time.monotonic()))
            chunk = os.read(self.fd, 65536) if r else b""
            assert chunk, f"no {want!r} on stderr; got {self.seen}"
            *done, self.tail = (self.tail + chunk).split(b"\n")
            self.seen += [x.decode() for x in done]

    def all(self, rest: bytes) -> list[str]:
        """Every line, with what was left to read after the process ended."""
        return self.seen + (self.tail + rest).decode().splitlines()


def test_piped_hil_and_kk2_say_where_they_wait_each_stage_and_where_they_stopped(tmp_path):
    """Both ends piped, as a script, a service or CI starts them: the start line names the
    port really listened on (port 0 asked) and what is awaited, a line per stage reached
    (standard error), and after SIGTERM the summary naming the stage (standard output, the
    result); no live line."""
    cmd = [sys.executable, "-m", "xquad_hil"]
    hil = subprocess.Popen(cmd + ["hil", "--profile", "kk2", "--scenario", "hover", "--link", "udpin://127.0.0.1:0",
                                  "--no-rerun", "--log-dir", str(tmp_path)],
                           stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    kk = None
    try:
        h = StderrLines(hil)
        h.until("waiting for a heartbeat from the KK-2 on udpin://127.0.0.1:")
        port = int(re.search(r"udpin://127\.0\.0\.1:(\d+) \(listening\)", h.seen[0]).group(1))
        assert port > 0
        h.until("xquad-hil: waiting for heartbeat at 0.00 s -- no KK-2 yet")
        kk = subprocess.Popen(cmd + ["kk2", "--link", f"udpout://127.0.0.1:{port}"], stdin=subprocess.DEVNULL,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        k = StderrLines(kk)
        k.until(f"the emulated KK-2 on udpout://127.0.0.1:{port} (sending there): waiting for a bridge")
        h.until("xquad-hil: armed at")                                 # the scenario arms it
        k.until("xquad-hil kk2: armed")
    finally:
        for p in (hil, kk):
            if p is not None:
                p.send_signal(signal.SIGTERM)
    h_out, h_err = hil.communicate(timeout=20)
    k_out, k_err = (x.decode() for x in kk.communicate(timeout=20))
    h_out, h = h_out.decode(), h.all(h_err)
    assert hil.returncode == 143 and kk.returncode == 143
    assert "\r" not in "".join(h) + k_err + h_out + k_out and "Traceback" not in "".join(h) + k_err
    stages = [x.split(" at ")[0][len("xquad-hil: "):] for x in h if x.startswith("xquad-hil: ") and " at " in x]
    assert stages[0] == "waiting for heartbeat" and "armed" in stages
    assert h[-1] == "xquad-hil: stopped; logs closed"
    summary = h_out.splitlines()                                       # the result: standard output
    assert summary[0].startswith("simulated ") and summary[0].endswith(f"stopped in stage {stages[-1]}")
    assert summary[-1].startswith("  logs: ")
    assert k_out.startswith("xquad-hil kk2: stopped in stage armed: ") and len(k_out.splitlines()) == 1


def test_piped_hil_stopped_before_any_controller_names_the_stage(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "hil", "--profile", "px4-sitl", "--link",
                          "tcpin://127.0.0.1:0", "--no-rerun", "--log-dir", str(tmp_path)],
                         stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    StderrLines(p).until("waiting for a heartbeat from PX4 on tcpin://127.0.0.1:")
    p.send_signal(signal.SIGINT)                                       # Ctrl-C
    out, err = (x.decode() for x in p.communicate(timeout=20))
    assert p.returncode == 130 and err.splitlines()[-1] == "xquad-hil: stopped; logs closed"
    assert out.startswith("simulated 0.00 s: 0 steps, 0 actuator messages, stopped in stage waiting for heartbeat")


def test_hil_on_a_terminal_keeps_its_live_line(tmp_path):
    code, out = _run_on_pty(["hil", "--profile", "px4-sitl", "--link", "tcpin://127.0.0.1:0", "--no-rerun",
                             "--log-dir", str(tmp_path)], until=lambda o: len(_live(o)) >= 1)
    live = _live(out)
    assert live and all(len(seg.rstrip()) <= 79 for seg in live) and "waiting for heartbeat" in live[0]
    assert code == 143 and "waiting for a heartbeat from PX4 on tcpin://127.0.0.1:" in out
    assert "stopped in stage waiting for heartbeat" in out
