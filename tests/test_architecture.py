"""The package's structure (all of ``src/monsterpp``): layers, import cycles, where argparse may live.

Every import of every module is read from the source (module-level and inside functions, absolute and
relative), mapped onto the package's parts, and held against the layers of ``docs/development.md``:
a part may import parts of its own layer or below, never above, and no two parts import each other
(directly or around a longer circle). ``__main__`` modules are entry points and sit above everything.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Dict, List, Set, Tuple

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "monsterpp"

#: Top to bottom. A part is a subpackage of ``monsterpp`` (``__init__``: the package's facade; ``version``: the
#: one module beside it).
LAYERS: List[Tuple[str, ...]] = [
    ("cli",),                                    # the command line
    ("app", "ros2", "__init__"),                 # applications; the facade (monsterpp.load_model, ...)
    ("jobs", "train", "methods"),                # jobs over streams, training recipes, evaluation methods
    ("stream", "eval", "testing"),               # source -> predictor -> sinks; benchmarks; test weights
    ("inference", "mvs"),                        # the predictor and its steps; the multi-view harness
    ("runtimes", "export"),                      # execution back-ends and their graphs
    ("models",),                                 # compositions, factory, checkpoints, memory model
    ("weights", "mono", "volume", "refine", "layers", "data", "rig"),  # weights by name, parts, training data
    ("io",),                                     # files and messages in and out
    ("core", "version"),                         # errors, types, registry, precision, device, config
]
LAYER_OF: Dict[str, int] = {part: i for i, parts in enumerate(LAYERS) for part in parts}


def _module_name(path: Path, root: Path = SRC) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_module(name: str, root: Path = SRC) -> bool:
    rel = Path(*name.split(".")[1:])
    return (root / rel).with_suffix(".py").is_file() or (root / rel / "__init__.py").is_file()


def _imports(path: Path, root: Path = SRC) -> Set[str]:
    """Every ``monsterpp...`` module name the file imports (resolved for relative imports)."""
    name = _module_name(path, root)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out: Set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "monsterpp")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "monsterpp":
                continue
            # "from .x import y" may name a module y; then the import is of y, not of x's own code.
            submodules = {f"{mod}.{a.name}" for a in node.names if _is_module(f"{mod}.{a.name}", root)}
            if len(submodules) < len(node.names):
                out.add(mod)
            out.update(submodules)
    return out


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _edges(root: Path = SRC) -> Set[Tuple[str, str]]:
    """``(importing module, imported module)`` for every import from one part into another, over every
    non-entry module under ``root`` (a ``monsterpp`` package folder)."""
    edges: Set[Tuple[str, str]] = set()
    for path in root.rglob("*.py"):
        if path.name == "__main__.py":
            continue
        src = _module_name(path, root)
        for dst in _imports(path, root):
            part = _part(dst)
            exists = part == "__init__" or (root / part).exists() or (root / f"{part}.py").exists()
            if exists and part != _part(src):
                edges.add((src, dst))
    return edges


def _graph(edges: Set[Tuple[str, str]]) -> Dict[str, Set[str]]:
    """``{part: parts it imports}``."""
    graph: Dict[str, Set[str]] = {}
    for src, dst in edges:
        graph.setdefault(_part(src), set()).add(_part(dst))
    return graph


def _upward_imports(edges: Set[Tuple[str, str]]) -> List[str]:
    """One line per import of a part above the importer's layer, naming both modules."""
    def where(module: str) -> str:
        return f"{module} ({_part(module)}, layer {LAYER_OF[_part(module)]})"

    return sorted(f"{where(src)} imports {where(dst)}" for src, dst in edges
                  if LAYER_OF[_part(dst)] < LAYER_OF[_part(src)])


def _cycles(edges: Set[Tuple[str, str]]) -> List[str]:
    """One line per circle of parts importing each other (``a -> b -> a``), with one import of each step."""
    graph = _graph(edges)
    cycles: Set[str] = set()

    def step(a: str, b: str) -> str:
        src, dst = min(e for e in edges if _part(e[0]) == a and _part(e[1]) == b)
        return f"{src} imports {dst}"

    def visit(node: str, path: List[str]) -> None:
        for nxt in sorted(graph.get(node, ())):
            if nxt in path:
                cycle = path[path.index(nxt):] + [nxt]
                if min(cycle[:-1]) == cycle[0]:  # each circle once, from its smallest part
                    steps = "; ".join(step(a, b) for a, b in zip(cycle, cycle[1:]))
                    cycles.add(f"{' -> '.join(cycle)} ({steps})")
            elif len(path) < 12:
                visit(nxt, path + [nxt])

    for start in sorted(graph):
        visit(start, [start])
    return sorted(cycles)


def test_every_part_has_a_layer():
    parts = {p.stem for p in SRC.glob("*.py") if p.stem not in ("__init__", "__main__")}
    parts |= {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert parts - set(LAYER_OF) == set(), "parts without a layer (add them to LAYERS and the docs)"
    assert set(LAYER_OF) - parts - {"__init__"} == set(), "layers name parts that do not exist"


def test_no_import_runs_up_a_layer():
    assert _upward_imports(_edges()) == []


def test_no_import_cycle_between_parts():
    assert _cycles(_edges()) == []


def _longest_chain(graph: Dict[str, Set[str]]) -> List[str]:
    """The longest path of imports between parts (the graph has no circle)."""
    best: Dict[str, List[str]] = {}

    def chain(part: str) -> List[str]:
        if part not in best:
            below = [chain(nxt) for nxt in sorted(graph.get(part, ()))]
            best[part] = [part] + max(below, key=len, default=[])
        return best[part]

    return max((chain(p) for p in sorted(graph)), key=len, default=[])


def test_the_longest_import_chain_between_parts_is_at_most_the_layers():
    chain = _longest_chain(_graph(_edges()))
    assert len(chain) <= len(LAYERS) <= 10, " -> ".join(chain)


def test_only_the_public_api_the_entry_point_and_the_version_stand_at_the_top():
    loose = sorted(p.name for p in SRC.iterdir() if p.is_file() and p.name not in
                   ("__init__.py", "__main__.py", "version.py", "py.typed"))
    packages = [p for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists()]
    assert loose == [] and len(packages) <= 25


def test_each_package_says_what_it_holds_in_one_line_and_what_it_imports():
    """The first line of every package's docstring says what it holds; its ``Imports:`` line names exactly the
    parts it imports (``every layer below`` for the command line, ``nothing of the package``)."""
    graph = _graph(_edges())
    wrong = []
    for pkg in sorted(p for p in SRC.iterdir() if (p / "__init__.py").is_file()):
        doc = ast.get_docstring(ast.parse((pkg / "__init__.py").read_text())) or ""
        first = doc.split("\n")[0]
        said = [line for line in doc.split("\n\n")[1:2] if line.startswith("Imports: ")]
        if not first.endswith(".") or not said:
            wrong.append(f"{pkg.name}: no one-line summary and Imports: line")
            continue
        names = said[0][len("Imports: "):].rstrip(".").replace("\n", " ")
        actual = graph.get(pkg.name, set())
        if names == "every layer below":
            expected_ok = LAYER_OF[pkg.name] == 0
        else:
            expected_ok = (set() if names == "nothing of the package" else set(names.split(", "))) == actual
        if not expected_ok:
            wrong.append(f"{pkg.name}: says {names!r}, imports {', '.join(sorted(actual)) or 'nothing'}")
    assert wrong == []


def test_checker_sees_a_violation(tmp_path):
    """A small ``monsterpp`` tree with one upward import (relative, inside a function) and one circle
    between two parts of a layer (a relative and an absolute import): the checker reports exactly those,
    naming the modules, and nothing for the legal imports or the entry point beside them."""
    root = tmp_path / "monsterpp"
    files = {
        "__init__.py": "",
        "__main__.py": "from .models import factory\n",  # an entry point may import anything
        "core/__init__.py": "",
        "core/errors.py": "class InputError(ValueError):\n    pass\n",
        "io/__init__.py": "",
        "io/formats.py": "def build():\n    from ..models import factory\n    return factory\n",
        "models/__init__.py": "",
        "models/factory.py": "from . import parts\nfrom ..mono import priors\n",
        "models/parts.py": "",
        "mono/__init__.py": "from ..volume import planes\n",
        "mono/priors.py": "from ..core.errors import InputError\n",
        "volume/__init__.py": "",
        "volume/planes.py": "import monsterpp.mono.priors\n",
    }
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)

    edges = _edges(root)
    assert _upward_imports(edges) == [
        f"monsterpp.io.formats (io, layer {LAYER_OF['io']}) imports "
        f"monsterpp.models.factory (models, layer {LAYER_OF['models']})"]
    assert _cycles(edges) == [
        "mono -> volume -> mono (monsterpp.mono imports monsterpp.volume.planes; "
        "monsterpp.volume.planes imports monsterpp.mono.priors)"]


@pytest.mark.parametrize("needle, allowed", [("argparse", "cli"), ("inspect.signature", None)])
def test_argparse_lives_in_the_command_line_only_and_nothing_probes_signatures(needle, allowed):
    found = []
    for path in SRC.rglob("*.py"):
        part = _part(_module_name(path))
        if part == allowed:
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if needle == "argparse" and isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                if any(n.split(".")[0] == "argparse" for n in names):
                    found.append(str(path.relative_to(SRC)))
            elif needle == "inspect.signature" and isinstance(node, ast.Attribute) and node.attr == "signature" \
                    and isinstance(node.value, ast.Name) and node.value.id == "inspect":
                found.append(str(path.relative_to(SRC)))
    assert found == []


def test_the_development_page_draws_these_layers_and_every_package():
    """docs/development.md's table of layers is this file's, row by row, and its tree (the docs hook) names
    every package in that order."""
    import importlib.util

    root = SRC.parents[1]
    spec = importlib.util.spec_from_file_location("package_layout", root / "docs" / "hooks" / "package_layout.py")
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    page = (root / "docs" / "development.md").read_text()
    packages = [p for layer in LAYERS for p in layer if (SRC / p / "__init__.py").is_file()]
    assert hook.layer_order(page) == packages
    tree = hook.render(page)
    assert [line.split()[0] for line in tree.splitlines()[5:-1]] == [p + "/" for p in packages]
