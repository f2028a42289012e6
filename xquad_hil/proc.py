"""Child processes the commands start (the KK-2 of `fly`, the Rerun viewer, perf's peers)."""
from __future__ import annotations

import subprocess


def stop_process(proc: subprocess.Popen, timeout_s: float = 5.0) -> None:
    """Terminate a child if it still runs; kill it if it has not gone within timeout_s."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
