"""No function in the package is longer than 80 lines or takes more than 10 parameters
(self and cls not counted), read from the source with ast. The one exception (issue 32):
the physics' inner stage functions in sim/dynamics.py, which take the stage's state
component by component, and the factory that closes them over the constants."""
import ast
from pathlib import Path

import xquad_hil

ROOT = Path(xquad_hil.__file__).parent
MAX_LINES, MAX_PARAMS = 80, 10
STAGE_FUNCTIONS = {"sim/dynamics.py": {"_make_deriv", "d", "specific_force_frd", "air"}}


def too_big(source: str, where: str, exempt=frozenset()) -> list[str]:
    """`where:line name: N lines` / `N parameters` for each function over a limit (those
    named in `exempt` aside)."""
    out = []
    for n in ast.walk(ast.parse(source, where)):
        if not isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) or n.name in exempt:
            continue
        a = n.args
        names = [x.arg for x in (*a.posonlyargs, *a.args, *a.kwonlyargs, *(v for v in (a.vararg, a.kwarg) if v))]
        params = [x for x in names if x not in ("self", "cls")]
        lines = n.end_lineno - n.lineno + 1
        if lines > MAX_LINES:
            out.append(f"{where}:{n.lineno} {n.name}: {lines} lines")
        if len(params) > MAX_PARAMS:
            out.append(f"{where}:{n.lineno} {n.name}: {len(params)} parameters")
    return out


def test_the_check_finds_a_long_function_and_a_wide_one():
    long = "def f():\n" + "    x = 1\n" * 80
    wide = "class C:\n    def g(self, a, b, c, d, e, f, g, h, i, j, *k):\n        pass\n"
    fine = "def h(self, a, b, c, d, e, f, g, h, i, j):\n" + "    x = 1\n" * 79
    assert too_big(long, "m.py") == ["m.py:1 f: 81 lines"]
    assert too_big(wide, "m.py") == ["m.py:2 g: 11 parameters"]
    assert too_big(wide, "m.py", exempt={"g"}) == [] and too_big(fine, "m.py") == []


def test_no_function_is_longer_than_80_lines_or_takes_more_than_10_parameters():
    found = []
    for p in sorted(ROOT.rglob("*.py")):
        rel = p.relative_to(ROOT).as_posix()
        found += too_big(p.read_text(), rel, STAGE_FUNCTIONS.get(rel, frozenset()))
    assert found == [], "functions over the limits: " + "; ".join(found)
