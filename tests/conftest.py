import copy
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "missions" / "paper.json"


@pytest.fixture
def paper_doc() -> dict:
    """A fresh copy of missions/paper.json as decoded JSON, to mutate in a test."""
    return copy.deepcopy(json.loads(PAPER.read_text()))


@pytest.fixture(scope="session")
def paper_mission():
    from gcs import mission

    return mission.load(PAPER)


# computation in this process (or a short `gcs plan`/`gcs sim`): no stub flight in them
COMPUTE_MODULES = {"test_cli", "test_control", "test_fuzz", "test_hermite", "test_metrics", "test_mission",
                   "test_planner", "test_planner_properties", "test_px4_model_fit", "test_scenarios", "test_sim",
                   "test_stub_physics"}


def pytest_collection_modifyitems(config, items):
    """Two groups for pytest-xdist (`make test` runs -n 2 --dist loadgroup): the real-PX4
    tests with the computation-only modules, and every test that flies the stub. Two
    sped-up stub flights at once want more than the two cores CI has (a starved control
    loop is not a test of the controller); PX4 flies in real time on about a core and held
    its bars beside everything else. A module's tests stay together, so a module-scoped
    flight runs once."""
    for item in items:
        module = item.module.__name__.rsplit(".", 1)[-1]
        px4_or_compute = item.get_closest_marker("px4") is not None or module in COMPUTE_MODULES
        item.add_marker(pytest.mark.xdist_group("px4+compute" if px4_or_compute else "stub flights"))
