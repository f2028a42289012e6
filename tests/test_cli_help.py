"""`--help` a newcomer can follow: every option says what it does, and its default when
it has one; one word for one idea (URL for every link, the same --quiet everywhere)."""
import argparse
import subprocess
import sys

from xquad_hil import __version__
from xquad_hil.cli import QUIET_HELP, parser

LINKS = {"--link", "--gcs", "--flightgear", "--px4-estimate", "--px4-params-link", "--ardupilot-mavlink",
         "--scheduler"}


def _commands(p, prefix=""):
    """(command name, its parser) for every subcommand, bench's too."""
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sp in a.choices.items():
                yield f"{prefix}{name}", sp
                yield from _commands(sp, f"{prefix}{name} ")


def _options():
    for name, sp in _commands(parser()):
        for a in sp._actions:
            if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
                yield name, a


def test_every_option_of_every_command_has_help_and_says_its_default():
    names = [n for n, _ in _commands(parser())]
    assert {"fly", "hil", "kk2", "controller", "sweep", "perf", "bench airframe"} <= set(names)
    missing = [f"{n} {a.option_strings or a.dest}" for n, a in _options() if not a.help]
    assert missing == [], missing
    silent = [f"{n} {a.option_strings[0]}" for n, a in _options()
              if a.option_strings and a.default not in (None, False, argparse.SUPPRESS, [])
              and "default" not in a.help]
    assert silent == [], "options with a default their help does not say: " + ", ".join(silent)


def test_one_word_for_one_idea():
    links = {f"{n} {a.option_strings[0]}": a.metavar for n, a in _options()
             if set(a.option_strings) & LINKS and not (n == "fly" and a.option_strings == ["--link"])}   # a kind
    assert len(links) == 11 and set(links.values()) == {"URL"}, links
    quiet = {n: a.help for n, a in _options() if "--quiet" in a.option_strings}
    assert set(quiet) == {"fly", "hil", "kk2", "controller", "replay"} and set(quiet.values()) == {QUIET_HELP}


def test_version():
    out = subprocess.run([sys.executable, "-m", "xquad_hil", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == f"xquad-hil {__version__}"


def test_hil_quiet_drops_the_chatter_and_keeps_the_result(tmp_path, capsys):
    """--quiet means what it means for fly: no banner, stage lines or hints; the result (the
    summary, here of a run stopped by SIGTERM while it waits for its KK-2) still prints."""
    import os
    import signal
    import threading
    import time
    from xquad_hil.cli import EXIT_SIGTERM, main

    def stop_once_waiting():                 # the session is up once its tlog exists
        t_end = time.monotonic() + 30
        while not list(tmp_path.glob("*.tlog")) and time.monotonic() < t_end:
            time.sleep(0.02)
        time.sleep(0.1)
        os.kill(os.getpid(), signal.SIGTERM)
    before = signal.getsignal(signal.SIGTERM)
    threading.Thread(target=stop_once_waiting, daemon=True).start()
    try:
        rc = main(["hil", "--profile", "kk2", "--link", "udpin://127.0.0.1:0", "--no-rerun", "--quiet",
                   "--connect-timeout", "60", "--log-dir", str(tmp_path)])
    finally:
        signal.signal(signal.SIGTERM, before)      # main() set its own for the run
    out, err = capsys.readouterr()
    assert rc == EXIT_SIGTERM and err == "xquad-hil: stopped; logs closed\n", err
    assert out.startswith("simulated 0.00 s: 0 steps, 0 actuator messages, stopped in stage waiting for heartbeat")
