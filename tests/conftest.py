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
    """Under pytest-xdist (--dist loadgroup): every real-PX4 test in one group, so two never
    run at once (they share PX4 instance numbers and UDP 14550); every other test with its
    module, so a module-scoped fixture (a whole flight) runs once."""
    for item in items:
        group = "px4" if item.get_closest_marker("px4") else item.module.__name__
        item.add_marker(pytest.mark.xdist_group(group))
