"""The import layering (eqscan/_layers.py): no module imports a higher layer, every module
is placed in a layer, and the stages compute without touching files (the orchestrator,
eqscan.study, owns checkpoints and I/O). Parses the source; imports nothing of eqscan's
modules but the layer table."""

import ast
from pathlib import Path

import pytest

from eqscan._layers import LAYERS, layer_of

ROOT = Path(__file__).resolve().parents[1] / "eqscan"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(name: str) -> bool:
    rel = Path(*name.split("."))
    return (ROOT.parent / rel).with_suffix(".py").is_file() or (ROOT.parent / rel).is_dir()


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every eqscan import, function-level ones too."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.append((node.lineno, sub if _is_module(sub) else node.module))
    return [(line, m) for line, m in out if m == "eqscan" or m.startswith("eqscan.")]


SOURCES = sorted(ROOT.rglob("*.py"))


def test_every_module_has_a_layer():
    unplaced = [_module_name(p) for p in SOURCES if layer_of(_module_name(p)) is None]
    assert unplaced == []


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: _module_name(p))
def test_no_module_imports_a_higher_layer(path):
    me = layer_of(_module_name(path))
    bad = [f"{path.name}:{line} imports {m} ({LAYERS[layer_of(m)][0]} above "
           f"{LAYERS[me][0]})" for line, m in _imports(path)
           if m != "eqscan" and layer_of(m) > me]
    assert bad == []


def test_the_checker_catches_an_upward_import(tmp_path):
    """The rule can fail: an io module importing the study is flagged."""
    f = tmp_path / "fake.py"
    f.write_text("def g():\n    from eqscan.study import run_study\n")
    (line, m), = _imports(f)
    assert layer_of(m) > layer_of("eqscan.io.hdf5") and line == 2


@pytest.mark.parametrize("package, forbidden", [("multistart", "eqscan.io"),
                                                ("io", "eqscan.multistart"),
                                                ("scan", "eqscan.io")])
def test_stages_and_files_are_decoupled(package, forbidden):
    """Issue 14: multistart/ computes blocks, the study checkpoints them; io/ writes what
    a result holds and knows no multistart module."""
    hits = [(p.name, m) for p in (ROOT / package).rglob("*.py") for _, m in _imports(p)
            if m == forbidden or m.startswith(forbidden + ".")]
    assert hits == []


def test_hdf5_helpers_do_not_import_the_config_writer():
    assert [m for _, m in _imports(ROOT / "io" / "hdf5.py") if m.startswith("eqscan.config")] == []
