"""The packages' layering: gcs and sitl_stub each import the shared px4wire,
never each other, and px4wire imports neither. Read from the source with ast, so a lazy
import inside a function counts too."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"gcs": {"sitl_stub"}, "sitl_stub": {"gcs"}, "px4wire": {"gcs", "sitl_stub"}}


def imported_packages(source: str) -> set[str]:
    """Top-level package names imported anywhere in `source` (absolute imports)."""
    names = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_import_crosses_between_the_ground_station_and_the_stub(package):
    crossing = [f"{f.relative_to(ROOT)} imports {sorted(imported_packages(f.read_text()) & FORBIDDEN[package])}"
                for f in sorted((ROOT / package).rglob("*.py"))
                if imported_packages(f.read_text()) & FORBIDDEN[package]]
    assert not crossing, "; ".join(crossing)


def test_the_check_sees_a_lazy_import_inside_a_function():
    assert "sitl_stub" in imported_packages("def f():\n    from sitl_stub import world\n")
    assert "gcs" in imported_packages("import gcs.mission as m\n")
    assert imported_packages("from . import sibling\n") == set()


# gcs's own layers, lowest first: a module may import its own layer and the ones before it
# (docs/architecture.md, "Layout"); the root's entry points (api, cli, the package's
# __init__ and __main__) may import any. Imports under `if TYPE_CHECKING:` are for the
# type checker only and do not count.
LAYERS = ["errors", "_jitcache", "mission", "planning", "control", "safety", "sim", "link", "io", "ui", "flight"]
TOP = {"api", "cli", "__init__", "__main__"}


def gcs_layers_imported(source: str) -> set[str]:
    """The gcs layers (LAYERS, or a root module's name) `source` imports at run time."""
    tree = ast.parse(source)
    typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                   and getattr(node.test, "id", getattr(node.test, "attr", None)) == "TYPE_CHECKING"
                   for n in ast.walk(node)}
    out = set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            mods = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            mods = [node.module] if node.module != "gcs" else [f"gcs.{a.name}" for a in node.names]
        else:
            continue
        out |= {m.split(".")[1] for m in mods if m.startswith("gcs.")}
    return out


def test_no_module_in_gcs_imports_a_layer_above_its_own():
    upward = []
    for f in sorted((ROOT / "gcs").rglob("*.py")):
        rel = f.relative_to(ROOT / "gcs")
        layer = rel.parts[0].removesuffix(".py")
        if layer in TOP or "bundled" in rel.parts:
            continue
        assert layer in LAYERS, f"gcs/{rel}: not in any layer (tests/test_layering.py LAYERS)"
        for other in gcs_layers_imported(f.read_text()):
            if other in TOP or (other in LAYERS and LAYERS.index(other) > LAYERS.index(layer)):
                upward.append(f"gcs/{rel} ({layer}) imports {other}")
    assert not upward, "; ".join(upward)


def test_the_layer_check_sees_upward_and_lazy_imports_but_not_typing_only_ones():
    src = ("from gcs.flight import fly\ndef f():\n    from gcs import sim\n"
           "if TYPE_CHECKING:\n    from gcs.ui import plot\n")
    assert gcs_layers_imported(src) == {"flight", "sim"}
    assert gcs_layers_imported("import gcs.mission.geometry\nfrom gcs import errors\n") == {"mission", "errors"}
