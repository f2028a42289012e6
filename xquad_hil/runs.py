"""Run names and their log files: unique, never overwritten.

A run is named by local time to the millisecond and a tag
(`20261213-235044.123-yaw-step`); its files are created exclusively
(O_EXCL), so a second run that picks the same name in the same
millisecond takes the next one (`...-yaw-step-2`) instead of sharing files.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

from .errors import UserError


def _stamp(now: float) -> str:
    return time.strftime("%Y%m%d-%H%M%S", time.localtime(now)) + f".{int(now * 1000) % 1000:03d}"


def ensure_dir(path: Path, option: str = "--log-dir") -> Path:
    """Create a log directory (the commands that write logs create it by design)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{option} {path}: cannot create the directory: {e.strerror}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise UserError(f"{option} {path}: directory is not writable")
    return path


def reserve_run(log_dir: Path, tag: str, suffixes: tuple[str, ...] = (".tlog", ".rrd"),
                now: float | None = None, option: str = "--log-dir") -> tuple[str, dict[str, Path]]:
    """Pick a fresh run name in log_dir and create its (empty) files exclusively.

    Returns (name, {suffix: path}). The files exist when this returns; the
    writers open them again and fill them.
    """
    d = ensure_dir(log_dir, option)
    base = f"{_stamp(time.time() if now is None else now)}-{tag}"
    for k in range(1, 10_000):
        name = base if k == 1 else f"{base}-{k}"
        made: list[Path] = []
        try:
            for s in suffixes:
                p = d / f"{name}{s}"
                os.close(os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
                made.append(p)
        except FileExistsError:
            for p in made:              # this name is taken: give back what we took, try the next
                p.unlink(missing_ok=True)
            continue
        except OSError as e:
            for p in made:
                p.unlink(missing_ok=True)
            raise UserError(f"{option} {d}: cannot create {name}{s}: {e.strerror}") from None
        return name, {s: d / f"{name}{s}" for s in suffixes}
    raise UserError(f"{option} {d}: no free run name for {base}")


def fresh_output(path: Path, force: bool = False, option: str = "--out") -> Path:
    """An output file that must not overwrite an existing one unless forced; its directory
    must exist (commands that write one named file do not create directories)."""
    path = Path(path)
    parent = path.parent
    if not parent.is_dir():
        raise UserError(f"{option} {path}: directory {parent} does not exist")
    if path.is_dir():
        raise UserError(f"{option} {path}: is a directory")
    if path.exists() and not force:
        raise UserError(f"{option} {path}: exists (use --force to overwrite)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UserError(f"{option} {path}: directory {parent} is not writable")
    return path


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write to a temporary file beside `path`, then rename it over `path`."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
