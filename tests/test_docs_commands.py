"""Every `xquad-hil ...` command line the docs write is one the tool takes: each is parsed by
the tool's own parser (a synopsis, `[--opt V]` and `a|b`, once per alternative and with its
optional parts), and the cheap ones are run in a temporary folder. The scenario page's minimal
file flies and meets its own expectations."""
import contextlib
import io
import re
import shlex

import pytest

from docs_blocks import DOCS, ROOT, blocks
from xquad_hil.cli import main, parser

PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
# what a synopsis's placeholders stand for, to parse it (a value of the option's type)
SAMPLES = {"N": "2", "S": "5", "P": "9000", "G": "9001", "URL": "udpout://127.0.0.1:14600",
           "SPEC": "pid", "COMMAND": "fly", "METRIC": "rms_att_err_deg"}
SHELL = re.compile(r"\s+(?:&|&&|\|\s|2>&1|>|;).*$")     # a shell's pipe, redirection, background job


def _documented() -> list[tuple[str, str]]:
    """(page, command line) of every `xquad-hil` command in a shell block or an inline span of
    three words or more (`xquad-hil view` alone names a command); output lines excluded."""
    out = []
    for page in PAGES:
        text = page.read_text()
        lines = [ln.strip() for lang, body in FENCE.findall(text) if lang in ("sh", "bash", "")
                 for ln in body.splitlines()]
        lines = [m.group(1) for ln in lines if (m := re.search(r"(?:^|&&\s*)(xquad-hil\s.*)$", ln))]
        lines += [c for c in re.findall(r"`(xquad-hil [^`]+)`", FENCE.sub("", text)) if len(c.split()) >= 3]
        for c in lines:
            c = SHELL.sub("", re.sub(r"\s+#.*$", "", " ".join(c.split())))
            if not c.split()[1].endswith(":"):        # `xquad-hil hil: ...` is what it prints
                out.append((page.name, c))
    return out


def _variants(line: str) -> list[list[str]]:
    """argv lists standing for a synopsis: its `[...]` parts kept, each `a|b|c` once per
    alternative (a token with fewer alternatives repeats its last), placeholders as samples."""
    words = shlex.split(line.replace("[", " ").replace("]", " "))[1:]
    alts = [w.split("|") if "|" in w and "://" not in w else [w] for w in words]
    n = max(len(a) for a in alts)
    return [[SAMPLES.get(a[min(i, len(a) - 1)], a[min(i, len(a) - 1)]) for a in alts] for i in range(n)]


def _parse(argv: list[str], tool=parser()) -> str | None:
    """None if the tool's parser takes argv (or prints its help), else its error line."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            tool.parse_args(argv)
    except SystemExit as e:
        return None if e.code == 0 else err.getvalue().strip().splitlines()[-1]
    return None


def test_the_docs_write_commands():
    found = _documented()
    assert len(found) > 60 and {p for p, _ in found} >= {"README.md", "commands.md", "controllers.md"}


def test_every_documented_command_line_parses():
    bad = [f"{page}: {line}: {why}" for page, line in _documented() for argv in _variants(line)
           if (why := _parse(argv)) is not None]
    assert not bad, "\n".join(bad)


def test_every_inline_command_name_is_a_command():
    import argparse
    sub = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    named = {m for page in PAGES for m in re.findall(r"`xquad-hil ([\w-]+)`", page.read_text())}
    assert named and named <= {*sub.choices, "--help"}


@pytest.mark.parametrize("argv, out_file", [
    (["px4-params", "paper-x", "--out", "paper-x.params"], "paper-x.params"),
    (["ardupilot-params", "paper-x", "--out", "paper-x.parm"], "paper-x.parm"),
])
def test_the_cheap_documented_commands_run(tmp_path, monkeypatch, capsys, argv, out_file):
    assert any(line.split()[1] == argv[0] for _, line in _documented())
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 0 and (tmp_path / out_file).stat().st_size > 100


def test_the_scenario_page_s_minimal_file_flies_as_documented(tmp_path, monkeypatch, capsys):
    toml = blocks("scenarios.md", "toml")[0]
    line = next(c for p, c in _documented() if p == "scenarios.md" and "mini.toml" in c)
    (tmp_path / "mini.toml").write_text(toml)
    monkeypatch.chdir(tmp_path)
    assert main(shlex.split(line)[1:] + ["--no-rerun", "--quiet"]) == 0      # its [expect] met
    out = capsys.readouterr().out
    assert "met max_altitude_m" in out and "scenario mini (kk2" in out


def test_the_readme_names_the_figures_that_figures_writes():
    from xquad_hil.record import figures as F
    numbers = [int(f.stem[3:5]) for f in (*F.FIGURES, F.PATH_FIGURE)]
    assert numbers == [*range(8, 16), 16] and F.PATH_FIGURE.title.startswith("Figs 16, 18")
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert "paper's Figs 8-15 and 16/18 (the 3D path)" in readme and "Fig 17's three angles are Fig 10's of a" in readme
