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
    loop is not a test of the controller). A module's tests stay together, so a
    module-scoped flight runs once."""
    for item in items:
        item.add_marker(pytest.mark.xdist_group("px4+compute" if _px4_or_compute(item) else "stub flights"))


def _px4_or_compute(item) -> bool:
    return item.get_closest_marker("px4") is not None or item.module.__name__.rsplit(".", 1)[-1] in COMPUTE_MODULES


_NICE = 10


@pytest.fixture(autouse=True)
def _yield_the_cpu_to_stub_flights(request):
    """Under xdist the PX4-and-computation worker runs at nice 10 (PX4 and every subprocess
    too), so a sped-up stub flight on the other worker gets the CPU it needs: a stub flight
    at 4x takes 1.1 cores, a PX4 flight about one, a computation test one, and a starved
    10-20 ms control loop stalled for 200 ms (a fly-away crossed the fence before its
    prediction; UAV1 predicted inside O1). PX4 flies in real time and holds its bars on
    what is left; it did so beside everything else at nice 0."""
    if "PYTEST_XDIST_WORKER" in os.environ and _px4_or_compute(request.node) and os.nice(0) < _NICE:
        os.nice(_NICE - os.nice(0))
    yield
