import copy
import json
import os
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
    flight runs once. The PX4 tests come first in their group: the computation after them
    runs at a lower CPU priority (_yield_the_cpu_to_flights)."""
    items.sort(key=lambda item: item.get_closest_marker("px4") is None)      # stable: PX4 first
    for item in items:
        item.add_marker(pytest.mark.xdist_group("px4+compute" if _px4_or_compute(item) else "stub flights"))


def _px4_or_compute(item) -> bool:
    return item.get_closest_marker("px4") is not None or item.module.__name__.rsplit(".", 1)[-1] in COMPUTE_MODULES


_NICE = 10


@pytest.fixture(autouse=True)
def _yield_the_cpu_to_flights(request):
    """Under xdist, a computation-only test runs at nice 10 (its subprocesses too): beside a
    sped-up stub flight on the other worker it would otherwise take a whole core, and the
    flight's 10-20 ms control loop stalled for 200 ms (a fly-away crossed the fence before
    its prediction). A process can raise its niceness but not lower it back, so this
    worker's PX4 tests run before it (collection order above)."""
    if "PYTEST_XDIST_WORKER" in os.environ and request.node.get_closest_marker("px4") is None \
            and _px4_or_compute(request.node) and os.nice(0) < _NICE:
        os.nice(_NICE - os.nice(0))
    yield
