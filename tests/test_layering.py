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
