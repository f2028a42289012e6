"""`xquad-hil view`: a recording in the native Rerun viewer, or served to a browser.

The web viewer needs two listeners: an HTTP server for the viewer's page
(`--port`) and a gRPC proxy that streams the recording (`--grpc-port`). The
page alone opens on Rerun's welcome screen; the recording loads only when the
page is given the proxy's address, `?url=rerun+http://127.0.0.1:GRPC/proxy`,
so that is the URL printed (and opened with `--open`). Both bind 127.0.0.1.
"""
from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path

from ..errors import UserError
from ..proc import stop_process

HOST = "127.0.0.1"
DEFAULT_WEB_PORT = 9090
DEFAULT_GRPC_PORT = 9876


class ViewError(UserError):
    """A user error for `view`: one line naming the file or option."""


def rerun_cmd() -> list[str]:
    """The viewer binary itself (not the `rerun` wrapper script, which would outlive a kill)."""
    try:
        import rerun_cli
        exe = Path(rerun_cli.__file__).with_name("rerun")
        if exe.exists():
            return [str(exe)]
    except ImportError:
        pass
    exe = shutil.which("rerun")
    if exe is None:
        raise ViewError("no Rerun viewer found: pip install rerun-sdk")
    return [exe]


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((HOST, port))
        except OSError:
            return False
        return True


def pick_port(requested: int | None, default: int, option: str, avoid: tuple[int, ...] = ()) -> int:
    """The requested port (an error if taken), else the default, else any free port."""
    if requested is not None:
        if not 0 < requested < 65536:
            raise ViewError(f"{option} {requested}: not a TCP port (1-65535)")
        if not _port_free(requested):
            raise ViewError(f"{option} {requested}: port already in use on {HOST}; choose another "
                            f"or leave {option} out to take a free one")
        return requested
    if default not in avoid and _port_free(default):
        return default
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind((HOST, 0))
            port = s.getsockname()[1]
        if port not in avoid:
            return port


def web_url(web_port: int, grpc_port: int) -> str:
    """The address that opens the recording (not the welcome page) in a browser."""
    proxy = f"rerun+http://{HOST}:{grpc_port}/proxy"
    return f"http://{HOST}:{web_port}/?url={urllib.parse.quote(proxy, safe='')}"


def has_display() -> bool:
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _check_file(path: Path) -> None:
    if not path.exists():
        raise ViewError(f"{path}: file not found")
    if path.suffix != ".rrd":
        raise ViewError(f"{path}: not a Rerun recording (.rrd); for a tlog run `xquad-hil replay {path}` first")


def _wait_listening(proc: subprocess.Popen, port: int, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            return False
        try:
            with socket.create_connection((HOST, port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False



def start_web(path: Path, port: int | None = None, grpc_port: int | None = None,
              timeout_s: float = 20.0) -> tuple[subprocess.Popen, str]:
    """Start the web viewer serving `path`; returns (process, URL) once both ports listen."""
    path = Path(path)
    _check_file(path)
    web = pick_port(port, DEFAULT_WEB_PORT, "--port")
    grpc = pick_port(grpc_port, DEFAULT_GRPC_PORT, "--grpc-port", avoid=(web,))
    if web == grpc:
        raise ViewError(f"--port and --grpc-port are both {web}: they must differ")
    env = dict(os.environ, RUST_LOG=os.environ.get("RUST_LOG", "warn"))
    cmd = rerun_cmd() + ["--serve-web", "--bind", HOST, "--port", str(grpc),
                         "--web-viewer-port", str(web), str(path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, env=env)
    try:
        up = _wait_listening(proc, web, timeout_s) and _wait_listening(proc, grpc, timeout_s)
    except BaseException:          # Ctrl-C or SIGTERM while it starts: it does not outlive us
        stop_process(proc)
        raise
    if not up:
        code = proc.poll()
        stop_process(proc)
        raise ViewError(f"{path}: the Rerun web viewer did not start on {HOST}:{web} / {grpc}"
                        + (f" (exit {code})" if code is not None else " (timed out)"))
    return proc, web_url(web, grpc)


def view(path: Path, *, web: bool = False, open_browser: bool = False, port: int | None = None,
         grpc_port: int | None = None, out=print, err=print) -> int:
    """Run the viewer until it exits or Ctrl-C (re-raised); the viewer process never outlives
    this. `out` gets the result (the URL), `err` what is said beside it."""
    path = Path(path)
    if not web:
        _check_file(path)
        if not has_display():
            raise ViewError(f"{path}: no display for the native viewer (DISPLAY unset): use "
                            f"`xquad-hil view {path} --web` and open the URL it prints")
        proc, url = subprocess.Popen(rerun_cmd() + [str(path)]), None
    else:
        proc, url = start_web(path, port, grpc_port)
    try:                           # from here on a stop, however early, takes the viewer with it
        if url is not None:
            err("xquad-hil: Ctrl-C to stop")
            out(f"web viewer for {path.name}: {url}")
            if open_browser:
                import webbrowser
                if not webbrowser.open(url):
                    err("xquad-hil: warning: no browser to open; copy the URL above")
        return proc.wait()
    except KeyboardInterrupt:
        err("xquad-hil: viewer stopped")
        raise
    finally:                       # Ctrl-C or SIGTERM: do not leave the viewer behind
        stop_process(proc)
