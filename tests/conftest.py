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


# gcs fly's exit code when the flight completed (landed, disarmed) but the formation had not
# arrived at its goal slots by the mission's time limit: what a test that cuts a flight short
# on purpose (its subject a fault or a policy, not the arrival) expects
CUT_SHORT = 4


def cut_short(proc) -> bool:
    """Whether a gcs fly process completed a flight that its time limit cut short."""
    return proc.returncode == CUT_SHORT and "did not arrive" in proc.stderr


def low(doc: dict, base_m: float = 4.0) -> dict:
    """doc with its vehicles at 4, 5, 6 ... m instead of the paper's 10, 12, 14: the same
    formation, faults and policies, with about 11 s less landing (0.7 m/s) and 3 s less
    climb in vehicle time. For the fault flights, none of which is about altitude."""
    for i, v in enumerate(doc["vehicles"]):
        v["altitude_m"] = base_m + i
    return doc


@pytest.fixture(scope="session")
def paper_mission():
    from gcs import mission

    return mission.load(PAPER)


# computation in this process (or a short `gcs plan`/`gcs sim`): no stub flight in them
COMPUTE_MODULES = {"test_cli", "test_control", "test_fuzz", "test_hermite", "test_metrics", "test_mission",
                   "test_planner", "test_planner_properties", "test_px4_model_fit", "test_response", "test_scenarios",
                   "test_sim",
                   "test_stub_physics"}


# modules that fly: the bundled stub, real PX4 or gcs fly (marker `flight`; the benchmarks'
# smokes fly the stub too), and modules of long computations or installs (marker `slow`);
# `make check` runs neither; `make test` runs everything but the flights on two workers, then
# the flights one after the other
FLIGHT_MODULES = {"test_benchmarks", "test_fly", "test_forward", "test_kill", "test_link", "test_link_contract",
                  "test_plan_mavsdk", "test_px4_flight", "test_px4_parity", "test_safety", "test_security",
                  "test_stub_faults_cli", "test_stub_link", "test_stub_mavsdk", "test_stub_px4", "test_web_map"}
SLOW_MODULES = {"test_scenarios", "test_benchmarks", "test_sweep_dask", "test_install", "test_notebook",
                "test_zones_import"}


def pytest_collection_modifyitems(config, items):
    """Markers `flight` and `slow` by module (FLIGHT_MODULES, SLOW_MODULES); then groups
    for pytest-xdist (`pytest -n 2 --dist loadgroup`, a developer's shortcut; `make
    test` runs serially): the real-PX4 tests with the computation-only modules, and every
    test that flies the stub, so a module-scoped flight runs once and two sped-up stub
    flights never share the CPU. Even so, a stub flight at 4x (1.1 cores) beside a PX4
    flight or a computation test starves on two cores: CI-like runs failed one to seven
    timing-sensitive flights that way, and at nice 10 the PX4 flights aborted instead."""
    for item in items:
        name = item.module.__name__.rsplit(".", 1)[-1]
        if name in FLIGHT_MODULES:
            item.add_marker(pytest.mark.flight)
        if name in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
        item.add_marker(pytest.mark.xdist_group("px4+compute" if _px4_or_compute(item) else "stub flights"))


def _px4_or_compute(item) -> bool:
    return item.get_closest_marker("px4") is not None or item.module.__name__.rsplit(".", 1)[-1] in COMPUTE_MODULES
