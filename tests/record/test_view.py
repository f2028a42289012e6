"""`view`: the web URL loads the recording (checked in headless Chromium), ports, no display."""
import math
import os
import shutil
import socket
import tempfile
import time
import urllib.parse

import numpy as np
import pytest

from xquad_hil.proc import stop_process
from xquad_hil import load_airframe
from xquad_hil.cli import main
from xquad_hil.record import view as v
from xquad_hil.record.recording import write_series

CHROMIUM = "/usr/bin/chromium"


def _recording(path):
    """A short hover-and-climb recording with the live layout (vehicle pose, plots)."""
    t = np.arange(0.0, 3.0, 0.02)
    alt = 0.5 + 0.2 * t
    pose = [[0.1 * a, 0.0, -h, 0.0, 0.0, math.sin(0.1 * a), math.cos(0.1 * a)] for a, h in zip(t, alt)]
    write_series(path, load_airframe("paper-x"), {
        "world/vehicle": (list(t), pose), "plots/altitude_m": (list(t), [[h] for h in alt]),
        "plots/pos_ned_m": (list(t), [[p[0], p[1], p[2]] for p in pose])}, meta={"test": "view"})
    return path


def test_web_url_names_the_grpc_proxy():
    url = v.web_url(9090, 9876)
    assert url.startswith("http://127.0.0.1:9090/?url=")
    assert urllib.parse.unquote(url.split("?url=")[1]) == "rerun+http://127.0.0.1:9876/proxy"


def test_taken_default_port_gives_a_free_one_and_a_taken_chosen_port_is_an_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        taken = s.getsockname()[1]
        p = v.pick_port(None, taken, "--port")
        assert p != taken and v._port_free(p)
        with pytest.raises(v.ViewError, match=rf"--grpc-port {taken}: port already in use"):
            v.pick_port(taken, 9876, "--grpc-port")


def test_native_view_without_display_says_use_web(tmp_path, monkeypatch, capsys):
    rrd = _recording(tmp_path / "r.rrd")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(v.sys, "platform", "linux")
    assert main(["view", str(rrd)]) == 2
    err = capsys.readouterr().err
    assert "no display" in err and "--web" in err and str(rrd) in err and "Traceback" not in err
    assert main(["view", str(tmp_path / "missing.rrd"), "--web"]) == 2
    assert "missing.rrd: file not found" in capsys.readouterr().err
    assert main(["view", str(rrd), "--open"]) == 2
    assert "go with --web" in capsys.readouterr().err


def test_two_web_viewers_at_once(tmp_path):
    rrd = _recording(tmp_path / "r.rrd")
    p1, url1 = v.start_web(rrd)
    try:
        p2, url2 = v.start_web(rrd)
        try:
            assert url1 != url2
            assert p1.poll() is None and p2.poll() is None
        finally:
            stop_process(p2)
    finally:
        stop_process(p1)


def _colour_stats(png: str) -> tuple[float, float]:
    """(share of saturated red pixels, share of pixels unlike the page background)."""
    import matplotlib.image as mi
    a = (mi.imread(png)[..., :3] * 255).astype(int)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    red = float(((r > 170) & (g < 100) & (b < 100)).mean())
    flat = a.reshape(-1, 3)
    vals, counts = np.unique(flat, axis=0, return_counts=True)
    busy = float((np.abs(flat - vals[counts.argmax()]).sum(1) > 40).mean())
    return red, busy


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="needs Debian's chromium at /usr/bin/chromium")
def test_printed_url_shows_the_recording_in_a_real_browser(tmp_path):
    """Rerun's welcome page is a white page of text (no red, ~3 % non-background);
    the recording draws the CW rotors' red discs in the chase view, plots and the ground."""
    sync_api = pytest.importorskip("playwright.sync_api")
    pytest.importorskip("matplotlib")
    rrd = _recording(tmp_path / "r.rrd")
    proc, url = v.start_web(rrd)
    shot = str(tmp_path / "viewer.png")
    profile = tempfile.mkdtemp(dir=tmp_path)
    try:
        with sync_api.sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, headless=True, viewport={"width": 1280, "height": 800},
                args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                      "--disable-background-networking", "--disable-component-update", "--disable-sync"])
            try:
                page = ctx.new_page()
                page.goto(url)
                end = time.monotonic() + 120          # software rendering of the wasm viewer is slow
                red = busy = 0.0
                while time.monotonic() < end:
                    time.sleep(2.0)
                    page.screenshot(path=shot)
                    red, busy = _colour_stats(shot)
                    if red > 3e-4 and busy > 0.08:
                        break
            finally:
                ctx.close()
    finally:
        stop_process(proc)
    keep = os.environ.get("XQUAD_VIEW_SCREENSHOT")   # to look at it: a path outside the tests' tmp
    if keep:
        shutil.copy(shot, keep)
    assert red > 3e-4, f"no rotor drawn (red share {red:.5f}): welcome page? see {shot}"
    assert busy > 0.08, f"page nearly blank ({busy:.3f} non-background): welcome page? see {shot}"


def test_view_web_prints_only_the_url_on_stdout_and_stops_on_sigterm(tmp_path):
    import select
    import signal
    import subprocess
    import sys
    rrd = _recording(tmp_path / "r.rrd")
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "view", str(rrd), "--web"], stdin=subprocess.DEVNULL,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert select.select([p.stdout], [], [], 30)[0], "no URL within 30 s"
        url = p.stdout.readline()
    finally:
        p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=20)
    assert url.startswith("web viewer for r.rrd: http://127.0.0.1:") and out == ""      # the result alone
    said = [x for x in err.splitlines() if x in ("xquad-hil: Ctrl-C to stop", "xquad-hil: viewer stopped")]
    assert p.returncode == 143 and said == ["xquad-hil: Ctrl-C to stop", "xquad-hil: viewer stopped"]     # (and Rerun's own)
    assert not _serving(rrd), "the Rerun viewer outlived xquad-hil view"


def _serving(path) -> list[int]:
    """Processes whose command line names `path` (a viewer left behind)."""
    out = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                if str(path).encode() in f.read():
                    out.append(int(pid))
        except OSError:
            pass
    return out
