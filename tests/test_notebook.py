"""examples/formation.ipynb runs top to bottom (nbclient, this venv's kernel): the notebook
API loads, plans, simulates and sweeps, and its figures display as pictures."""

from pathlib import Path

import pytest

from tests.conftest import ROOT

pytestmark = pytest.mark.timeout(300)
NOTEBOOK = ROOT / "examples" / "formation.ipynb"


def test_the_example_notebook_runs_top_to_bottom_and_shows_its_figures(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit the notebook without outputs"
    nbclient.NotebookClient(nb, timeout=240, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
                            ).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    pictures = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(pictures) == 3                                   # the plan, Fig. 9, Fig. 10
    text = "".join(o.get("text", "") for o in outputs)
    assert "collision-free: True" in text and "violations: 0" in text
    assert list(Path(tmp_path).iterdir()) == []                 # the API wrote no files
