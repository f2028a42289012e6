"""Every command with bad input: exit 2, exactly one line on stderr naming the
problem, nothing on stdout (it carries results only), no traceback. Run in-process
(fast); a few through a real process."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from xquad_hil.cli import main
from xquad_hil.config import ConfigError, load_toml
from xquad_hil.errors import UserError, UserTimeout
from xquad_hil.link.ports import LinkError, parse_url
from xquad_hil.hil.profiles import LayoutMismatch
from xquad_hil.bench.tables import BenchError

NOT_READABLE = "/proc/sys/vm/compact_memory"      # write-only even for root


@pytest.fixture
def files(tmp_path):
    d = tmp_path
    (d / "garbage.toml").write_bytes(b"\xff\xfe\x00 not toml [[[")
    (d / "bad.toml").write_text("name = 'x'\nunknown_key = 1\n")
    (d / "garbage.csv").write_bytes(os.urandom(300))
    (d / "short.csv").write_text("speed_rpm,thrust_g\n1000,10\n")
    (d / "text.tlog").write_text("this is not a tlog\n" * 20)
    (d / "exists.rrd").write_text("a flight's own recording")
    (d / "ok.tlog").write_bytes(b"")
    (d / "dir").mkdir()
    (d / "key.bin").write_bytes(b"\xff\x00" * 40)
    if os.geteuid() != 0:
        p = d / "locked.tlog"
        p.write_text("x")
        p.chmod(0)
        locked = str(p)
    else:
        locked = NOT_READABLE
    return d, locked


def cases(d: Path, locked: str) -> list[tuple[list[str], str]]:
    """(argv, a word the one line must contain)."""
    return [
        (["fly", "--seed", "-1"], "--seed"),
        (["fly", "--seed", "x"], "--seed"),
        (["fly", "--scenario", "nope"], "nope"),
        (["fly", "--scenario", str(d / "garbage.toml")], "garbage.toml"),
        (["fly", "--scenario", str(d / "bad.toml")], "bad.toml"),
        (["fly", "--scenario", str(d / "dir")], "dir"),
        (["fly", "--scenario", locked], locked),
        (["fly", "--airframe", str(d / "garbage.toml")], "garbage.toml"),
        (["fly", "--log-dir", "/proc/nope"], "--log-dir"),
        (["fly", "--link", "carrier-pigeon"], "--link"),
        (["fly", "--joystick", "a,b"], "--joystick"),
        (["hil", "--profile", "px4", "--rate", "0"], "--rate"),
        (["hil", "--profile", "px4", "--rate", "-5"], "--rate"),
        (["hil", "--profile", "px4", "--rate", "nan"], "--rate"),
        (["hil", "--profile", "px4", "--speed", "0"], "--speed"),
        (["hil", "--profile", "px4", "--duration", "-1"], "--duration"),
        (["hil", "--profile", "px4", "--seed", "1e3"], "--seed"),
        (["hil", "--profile", "nope"], "nope"),
        (["hil", "--profile", str(d / "garbage.toml")], "garbage.toml"),
        (["hil", "--profile", "px4", "--link", "bogus://x"], "bogus"),
        (["hil", "--profile", "px4", "--link", "udpin://127.0.0.1:notaport"], "notaport"),
        (["hil", "--profile", "px4", "--link", "serial:///dev/nonexistent:57600",
          "--log-dir", str(d / "logs")], "/dev/nonexistent"),
        (["hil", "--profile", "px4", "--signing-key", str(d / "dir")], "dir"),
        (["hil", "--profile", "px4", "--signing-key", str(d / "key.bin")], "key.bin"),
        (["hil", "--profile", "px4", "--signing-key", str(d / "missing")], "missing"),
        (["hil", "--profile", "px4", "--link", "udpin://127.0.0.1:0", "--log-dir", "/proc/nope"], "/proc/nope"),
        (["hil"], "--profile"),
        (["ports", "/dev/nonexistent"], "/dev/nonexistent"),
        (["ports", "--baud", "0"], "--baud"),
        (["ports", "--probe-s", "-1"], "--probe-s"),
        (["kk2", "--link", "nope"], "nope"),
        (["kk2", "--link", "udpout://127.0.0.1:1", "--profile", str(d / "bad.toml")], "bad.toml"),
        (["kk2", "--link", "udpout://127.0.0.1:1", "--feedback", "maybe"], "--feedback"),
        (["view", str(d / "missing.rrd")], "missing.rrd"),
        (["view", "x.rrd", "--port", "70000"], "--port"),
        (["replay", str(d / "missing.tlog")], "missing.tlog"),
        (["replay", str(d / "dir")], "dir"),
        (["replay", locked], locked),
        (["replay", str(d / "text.tlog")], "text.tlog"),
        (["replay", str(d / "ok.tlog")], "ok.tlog"),
        (["replay", str(d / "text.tlog"), "--out", str(d / "exists.rrd")], "exists.rrd"),
        (["replay", str(d / "text.tlog"), "--out", str(d / "no" / "such" / "x.rrd")], "x.rrd"),
        (["replay", str(d / "text.tlog"), "--airframe", str(d / "garbage.toml")], "garbage.toml"),
        (["perf", "--round-trips", "0"], "--round-trips"),
        (["perf", "--loop-seconds", "inf"], "--loop-seconds"),
        (["perf", "--log-steps", "-3"], "--log-steps"),
        (["perf", "--memory-minutes", "0"], "--memory-minutes"),
        (["bench", "thrust", str(d / "missing.csv")], "missing.csv"),
        (["bench", "thrust", str(d / "garbage.csv")], "garbage.csv"),
        (["bench", "thrust", str(d / "short.csv")], "short.csv"),
        (["bench", "thrust", str(d / "dir")], "dir"),
        (["bench", "motor-step", locked], locked),
        (["bench", "inertia", str(d / "garbage.toml")], "garbage.toml"),
        (["bench", "pendulum", str(d / "bad.toml")], "bad.toml"),
        (["bench", "airframe", "--name", "x", "--out", str(d / "no" / "dir" / "x.toml")], "x.toml"),
        (["bench", "airframe", "--name", "x", "--out", str(d / "dir")], "dir"),
        (["bench", "airframe", "--name", "x", "--out", str(d / "x.toml"), "--arm-length-m", "0"],
         "--arm-length-m"),
        (["bench", "airframe", "--name", "x", "--out", str(d / "x.toml"), "--thrust", str(d / "garbage.csv")],
         "garbage.csv"),
        (["px4-params", "nope"], "nope"),
        (["px4-params", "paper-x", "--out", str(d / "no" / "x.params")], "x.params"),
        (["figures", str(d / "missing.rrd"), "--out", str(d / "figs")], "missing.rrd"),
        (["sweep"], "SPEC"),
        (["sweep", str(d / "bad.toml")], "bad.toml"),
        (["sweep", str(d / "missing.toml")], "missing.toml"),
        (["nonsense"], "nonsense"),
    ]


def test_every_command_with_bad_input_one_line_exit_2(files, capsys):
    d, locked = files
    failures = []
    for argv, word in cases(d, locked):
        try:
            code = main(argv)
        except SystemExit as e:          # argparse
            code = e.code
        out, err = capsys.readouterr()
        lines = err.strip("\n").split("\n")
        if code != 2 or len(lines) != 1 or word not in lines[0] or "Traceback" in err or out:
            failures.append((argv, code, out, err))
    assert not failures, "\n".join(f"{a}: exit {c}: {o!r} {e!r}" for a, c, o, e in failures)
    assert not (d / "no").exists()                 # no output directory was created on the way
    assert not (d / "logs").exists()               # a link that cannot open leaves no empty logs
    assert (d / "exists.rrd").read_text() == "a flight's own recording"


def test_through_a_real_process(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    for argv in (["replay", str(tmp_path / "nope.tlog")], ["fly", "--log-dir", "/proc/nope"]):
        p = subprocess.run([sys.executable, "-m", "xquad_hil", *argv], capture_output=True, text=True,
                           env=env, timeout=60)
        assert p.returncode == 2 and len(p.stderr.splitlines()) == 1 and p.stdout == "", p.stderr
        assert "Traceback" not in p.stderr


def test_user_errors_share_one_type_and_bugs_keep_their_traceback(monkeypatch, capsys):
    for cls in (ConfigError, LinkError, LayoutMismatch, BenchError, UserTimeout):
        assert issubclass(cls, UserError)
    assert UserTimeout("x").exit_code == 3
    with pytest.raises(LinkError):
        parse_url("nope")
    import xquad_hil.cli as cli

    def bug(args):
        raise ValueError("a real bug")
    monkeypatch.setitem(cli.COMMANDS, "view", bug)
    with pytest.raises(ValueError, match="a real bug"):     # not swallowed into "error: ..."
        main(["view", "x.rrd"])

    def timeout(args):
        raise UserTimeout("nothing answered")
    monkeypatch.setitem(cli.COMMANDS, "view", timeout)
    assert main(["view", "x.rrd"]) == 3
    assert capsys.readouterr().err == "xquad-hil: error: nothing answered\n"


def test_not_utf8_toml_is_a_config_error(tmp_path):
    p = tmp_path / "x.toml"
    p.write_bytes(b"\xc3\x28 = 1")
    with pytest.raises(ConfigError, match="x.toml"):
        load_toml(p)
