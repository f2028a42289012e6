"""The README stays a front door and the docs stay whole: links resolve, every
subcommand is in the README's table, the test command is CI's, the examples run."""
import argparse
import contextlib
import io
import re
from pathlib import Path

from xquad_hil.cli import parser

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def _prose(page: Path) -> str:
    """The page without its fenced code blocks (code is not markdown)."""
    return FENCE.sub("", page.read_text())


def _anchors(page: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens,
    a repeated heading numbered -1, -2, ..."""
    seen: dict[str, int] = {}
    out = set()
    for title in re.findall(r"^#+\s+(.+?)\s*$", _prose(page), re.M):
        slug = re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def _links(page: Path):
    """(target path, anchor or '') of each relative link on the page."""
    for target in LINK.findall(_prose(page)):
        if re.match(r"[a-z]+:", target):      # http:, https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        yield (page.parent / path).resolve() if path else page, anchor


def _command_table() -> str:
    return README.read_text().split("## Commands", 1)[1].split("```sh\n", 1)[1].split("```", 1)[0]


def test_every_relative_link_resolves_to_a_file_and_its_heading():
    broken = []
    for page in PAGES:
        for target, anchor in _links(page):      # a folder is a file too (GitHub lists it)
            if not target.exists() or not target.is_relative_to(ROOT):
                broken.append(f"{page.name}: {target}")
            elif anchor and target.suffix == ".md" and anchor not in _anchors(target):
                broken.append(f"{page.name}: {target.name}#{anchor}")
    assert not broken


def test_every_docs_page_is_reachable_from_the_readme():
    reached, todo = set(), [README]
    while todo:
        page = todo.pop()
        if page not in reached:
            reached.add(page)
            todo += [t for t, _ in _links(page) if t.suffix == ".md" and t.is_file()]
    assert {p.name for p in PAGES} - {p.name for p in reached} == set()


def test_the_command_table_names_every_subcommand_once():
    sub = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    named = re.findall(r"^xquad-hil ([\w-]+)", _command_table(), re.M)
    missing, unknown = set(sub.choices) - set(named), set(named) - set(sub.choices)
    assert (missing, unknown, len(named)) == (set(), set(), len(set(named)))


def test_the_readme_is_at_most_150_lines():
    assert len(README.read_text().splitlines()) <= 150


def test_the_readme_test_command_is_the_one_ci_runs():
    ci = (ROOT / ".ci" / "run").read_text().split("# README test command:\n", 1)[1].splitlines()[0]
    tests = README.read_text().split("\nTests", 1)[1].split("```sh\n", 1)[1].split("\n", 1)[0]
    assert tests == f"python3 -m venv .venv && . .venv/bin/activate && {ci}"


def test_the_python_api_example_runs():
    code = (ROOT / "docs" / "api.md").read_text().split("```python\n", 1)[1].split("```", 1)[0]
    ns: dict = {}
    with contextlib.redirect_stdout(io.StringIO()) as out:
        exec(compile(code, "docs/api.md", "exec"), ns)
    # 1 s at the hover speed, still air: thrust balances gravity, it stays 10 m up (to rounding)
    state = ns["sim"].state
    assert abs(state.t_s - 1.0) < 1e-9 and abs(state.pos_ned_m[2] + 10.0) < 1e-6 and not state.landed
    assert "(" in out.getvalue()
