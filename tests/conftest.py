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


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (`make test` runs -n 2 --dist loadgroup): the real-PX4 tests in one
    group, everything else in another. PX4 flies in real time on about a core, so its
    flights run beside the rest, which keeps one worker: two sped-up stub flights at once
    want more than the two cores CI has, and a starved control loop is not a test of the
    controller. One group per module would also run module-scoped flights once."""
    for item in items:
        item.add_marker(pytest.mark.xdist_group("px4" if item.get_closest_marker("px4") else "main"))
