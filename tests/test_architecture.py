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

#: Top to bottom. A part is a subpackage or a top-level module of ``monsterpp``.
LAYERS: List[Tuple[str, ...]] = [
    ("cli",),
    ("app", "__init__"),        # __init__: the package's facade (monsterpp.load_model, ...)
    ("train", "eval", "mvs", "methods", "video", "pairs", "demo", "camera", "testing", "bags", "shards"),
    ("inference", "predictor"),
    ("runtimes", "export"),
    ("pipeline", "results", "tiling", "precision", "hostmem"),
    ("models",),
    ("checkpoints", "weights"),
    ("mono", "volume", "refine", "layers"),
    ("data", "registry", "config", "errors", "types", "viz", "device", "version"),
]
LAYER_OF: Dict[str, int] = {part: i for i, parts in enumerate(LAYERS) for part in parts}


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_module(name: str) -> bool:
    rel = Path(*name.split(".")[1:])
    return (SRC / rel).with_suffix(".py").is_file() or (SRC / rel / "__init__.py").is_file()


def _imports(path: Path) -> Set[str]:
    """Every ``monsterpp...`` module name the file imports (resolved for relative imports)."""
    name = _module_name(path)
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
            submodules = {f"{mod}.{a.name}" for a in node.names if _is_module(f"{mod}.{a.name}")}
            if len(submodules) < len(node.names):
                out.add(mod)
            out.update(submodules)
    return out


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _graph() -> Dict[str, Set[str]]:
    """``{part: parts it imports}`` over every non-entry module."""
    graph: Dict[str, Set[str]] = {}
    for path in SRC.rglob("*.py"):
        if path.name == "__main__.py":
            continue
        src = _part(_module_name(path))
        deps = {_part(m) for m in _imports(path)} - {src}
        graph.setdefault(src, set()).update(
            d for d in deps if d == "__init__" or (SRC / d).exists() or (SRC / f"{d}.py").exists())
    return graph


def test_every_part_has_a_layer():
    parts = {p.stem for p in SRC.glob("*.py") if p.stem not in ("__init__", "__main__")}
    parts |= {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert parts - set(LAYER_OF) == set(), "parts without a layer (add them to LAYERS and the docs)"


def test_no_import_runs_up_a_layer():
    bad = [f"{src} (layer {LAYER_OF[src]}) imports {dst} (layer {LAYER_OF[dst]})"
           for src, deps in sorted(_graph().items()) for dst in sorted(deps) if LAYER_OF[dst] < LAYER_OF[src]]
    assert bad == []


def test_no_import_cycle_between_parts():
    graph = _graph()
    cycles = []

    def visit(node: str, path: List[str]) -> None:
        for nxt in sorted(graph.get(node, ())):
            if nxt in path:
                cycle = path[path.index(nxt):] + [nxt]
                if min(cycle[:-1]) == cycle[0]:
                    cycles.append(" -> ".join(cycle))
            elif len(path) < 12:
                visit(nxt, path + [nxt])

    for start in sorted(graph):
        visit(start, [start])
    assert sorted(set(cycles)) == []


def test_checker_sees_a_violation(tmp_path):
    """The reader finds relative and function-level imports (so the tests above can fail)."""
    pkg = SRC / "predictor.py"
    assert "monsterpp.models.confidence" in _imports(pkg) or "monsterpp.models" in {m.rsplit(".", 1)[0] for m in
                                                                                    _imports(pkg)}
    assert {"monsterpp.checkpoints", "monsterpp.config"} <= _imports(SRC / "models" / "factory.py")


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
