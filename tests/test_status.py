"""What a person sees: a live line of at most 79 columns on a terminal, nothing when piped."""
import os
import pty
import subprocess
import sys
import time


def _run_on_pty(args, seconds=None):
    m, s = pty.openpty()
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", *args], stdout=s, stderr=s,
                         stdin=subprocess.DEVNULL)
    os.close(s)
    out = b""
    t_end = time.monotonic() + (seconds or 60)
    os.set_blocking(m, False)
    while True:
        if time.monotonic() > t_end and p.poll() is None:
            p.terminate()                     # SIGTERM: the summary so far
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
                            seconds=2.5)
    live = [seg for seg in out.split("\r") if seg.startswith("[")]
    assert len(live) >= 2 and all(len(seg.rstrip()) <= 79 for seg in live)
    assert any("1.0x" in seg for seg in live)                       # real-time factor
    assert code == 143 and "The flight so far" in out and "logs:" in out   # SIGTERM: summary, logs


def test_fly_is_quiet_when_piped(tmp_path):
    p = subprocess.run([sys.executable, "-m", "xquad_hil", "fly", "--link", "mem", "--no-rerun", "--log-dir",
                        str(tmp_path), "--scenario", "yaw-step"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    assert "\r" not in p.stderr and "\r" not in p.stdout
