"""docs/ci.md stays true: its CI jobs are valid YAML whose `xquad-hil` commands the command
line accepts."""
import re
import shlex
from pathlib import Path

import pytest

from xquad_hil.cli import fly_spec, parser

DOC = (Path(__file__).resolve().parents[2] / "docs" / "ci.md").read_text()


def _blocks(lang):
    return re.findall(rf"```{lang}\n(.*?)```", DOC, re.S)


def test_the_jobs_are_yaml_and_their_commands_parse():
    yaml = pytest.importorskip("yaml")
    gh, gl = (yaml.safe_load(b) for b in _blocks("yaml"))
    steps = gh["jobs"]["fly"]["steps"]
    runs = [s["run"] for s in steps if "run" in s] + gl["flights"]["script"]
    flights = [shlex.split(r) for r in runs if r.startswith("xquad-hil fly")]
    assert len(flights) == 4 and any(s.get("uses", "").startswith("actions/upload-artifact") for s in steps)
    for argv in flights:
        a = parser().parse_args(argv[1:])
        spec = fly_spec(a)
        assert a.junit and spec.link.kind == "mem" and spec.pacing.timeout_s
    assert gl["flights"]["artifacts"]["reports"]["junit"] == "reports/*.xml"
