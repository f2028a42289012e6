"""The package's import graph, read from the source with ast (imports inside functions
included): no circles, nothing below the entry point imports `xquad_hil.cli`, every
import of our own names a module that exists, and between packages (a folder under
xquad_hil/, or a top-level module) every import goes down the layers that
docs/architecture.md declares, so no two packages import each other."""
import ast
import re
from functools import lru_cache
from pathlib import Path

import xquad_hil

ROOT = Path(xquad_hil.__file__).parent
ARCHITECTURE = ROOT.parent / "docs" / "architecture.md"
ENTRY_POINTS = {"xquad_hil.__main__"}          # `python -m xquad_hil` runs the CLI


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = list(p.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = p
    return out


def _imported(name: str, path: Path, modules: dict) -> dict[str, int]:
    """Our modules that `name` imports: {module: line}. `from .x import y` counts as
    importing x.y when that is a module, else x."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = {}
    for n in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(n, ast.Import):
            targets = [a.name for a in n.names if a.name.split(".")[0] == "xquad_hil"]
        elif isinstance(n, ast.ImportFrom):
            if n.level:
                base = package.split(".")[:len(package.split(".")) - n.level + 1]
                mod = ".".join(base + ([n.module] if n.module else []))
            else:
                mod = n.module or ""
            if mod.split(".")[0] != "xquad_hil":
                continue
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod for a in n.names]
        else:
            continue
        for t in targets:
            out.setdefault(t, n.lineno)
    return out


@lru_cache(maxsize=1)
def _graph():
    """(modules, {module: {imported module: line}}), read once for all the tests here."""
    modules = _modules()
    return modules, {m: _imported(m, p, modules) for m, p in modules.items()}


def _cycles(graph: dict[str, set]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), or a module that
    imports itself."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph[v]:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_circle():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"e"}}
    assert _cycles(g) == [["a", "b", "c"], ["e"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circles_in_the_package():
    modules, g = _graph()
    assert len(modules) > 50 and "xquad_hil.perf.targets" in modules
    cycles = _cycles({m: set(t) & set(modules) - {m} for m, t in g.items()})
    assert cycles == [], "import circles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_nothing_below_the_entry_point_imports_the_cli():
    _, g = _graph()
    up = sorted(f"{m} (line {t['xquad_hil.cli']})" for m, t in g.items()
                if "xquad_hil.cli" in t and m not in ENTRY_POINTS)
    assert up == [], "imports xquad_hil.cli from a lower layer: " + ", ".join(up)


def test_every_import_of_our_own_names_a_module_that_exists():
    modules, g = _graph()
    bad = sorted(f"{m} line {line}: {t}" for m, ts in g.items() for t, line in ts.items() if t not in modules)
    assert bad == [], bad


def package(module: str) -> str:
    """The package a module belongs to: `xquad_hil.sim.dynamics` -> sim, `xquad_hil.fly` -> fly,
    `xquad_hil` (its __init__) -> xquad_hil."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def declared_layers(text: str) -> dict[str, int]:
    """{package: layer} from the table between the `<!-- layers -->` markers of
    docs/architecture.md: lines `N  pkg pkg ...  description` (packages are the words before
    two spaces and a capital or the end)."""
    block = text.split("<!-- layers -->")[1]
    out = {}
    for line in block.splitlines():
        m = re.match(r"\s*(\d+)\s+(.*)$", line)
        if not m:
            continue
        names = re.split(r"\s{2,}", m.group(2).strip())
        for name in names[0].split() if names else []:
            assert name not in out, f"{name} declared in two layers"
            out[name] = int(m.group(1))
    return out


def _package_edges() -> dict[tuple[str, str], str]:
    """{(importer package, imported package): "module line N -> module"}, our own only."""
    modules, g = _graph()
    out = {}
    for m, ts in g.items():
        for t, line in ts.items():
            a, b = package(m), package(t)
            if a != b and t in modules:
                out.setdefault((a, b), f"{m} line {line} imports {t}")
    return out


def test_the_layer_table_reads_packages_and_their_layer():
    text = "x\n<!-- layers -->\n```\n 2  fly  One flight\n 1  sim link  Physics; transports\n```\n<!-- layers -->"
    assert declared_layers(text) == {"fly": 2, "sim": 1, "link": 1}


def test_every_package_has_a_declared_layer():
    modules, _ = _graph()
    layers = declared_layers(ARCHITECTURE.read_text())
    packages = {package(m) for m in modules}
    assert packages - set(layers) == set(), "packages docs/architecture.md does not place"
    assert set(layers) - packages == set(), "docs/architecture.md places packages that do not exist"


def test_no_two_packages_import_each_other():
    edges = _package_edges()
    both = sorted(f"{edges[a, b]}; {edges[b, a]}" for a, b in edges if (b, a) in edges and a < b)
    assert both == [], "packages importing each other: " + " | ".join(both)


def not_down(edges: dict, layers: dict) -> list[str]:
    """The package imports that do not go to a lower layer (up, or within one layer)."""
    return sorted(f"{why} (layer {layers[a]} -> {layers[b]})" for (a, b), why in edges.items()
                  if layers[a] <= layers[b])


def test_every_import_goes_down_the_declared_layers():
    up = not_down(_package_edges(), declared_layers(ARCHITECTURE.read_text()))
    assert up == [], "imports that do not go down a layer: " + "; ".join(up)


def test_an_import_up_or_across_a_layer_is_found():
    layers = {"fly": 2, "sim": 1, "link": 1}
    edges = {("fly", "sim"): "fly imports sim", ("sim", "fly"): "sim imports fly", ("sim", "link"): "sim imports link"}
    assert not_down(edges, layers) == ["sim imports fly (layer 1 -> 2)", "sim imports link (layer 1 -> 1)"]
