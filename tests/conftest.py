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
