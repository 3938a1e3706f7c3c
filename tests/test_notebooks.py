"""The notebooks (notebooks/*.ipynb) are stored without outputs, run top to bottom in a fresh
kernel (nbclient and the test extra's ipykernel), show the paper's figures, and a planted
error in a cell fails the run."""
import nbformat
import pytest
from conftest import REPO
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError
from nbformat.v4 import new_code_cell

NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))
TUTORIAL = REPO / "notebooks" / "tutorial.ipynb"

# Appended to the tutorial (in memory) and run in its kernel: the physics it shows.
CHECKS = """
names = {p.name for p in paths}
assert {"axis_x.png", "axis_y.png", "deviation.png"} <= names, names
assert np.abs(results["proposed_bl"]["s"][0]).max() <= 1e-9
m = metrics
assert m["nominal"]["max_dev_m"] == 0.0
assert m["proposed_bl"]["max_dev_m"] < 1e-3, m["proposed_bl"]["max_dev_m"]
assert m["proposed_bl"]["max_dev_m"] < 0.05 * m["impedance"]["max_dev_m"]
dev = {k: np.linalg.norm(r["x"] - base, axis=1).max() for k, r in variants.items()}
both = dev["proposed (DOB + ISMC)"]
assert dev["no DOB"] > 10 * both and dev["no ISMC"] > 10 * both, dev
assert page.stat().st_size > 10_000
"""


def execute(nb, timeout: int = 600):
    """Run ``nb`` in a fresh python3 kernel, in notebooks/ (as `make notebook` opens it)."""
    NotebookClient(nb, timeout=timeout, kernel_name="python3",
                   resources={"metadata": {"path": str(REPO / "notebooks")}}).execute()
    return nb


def test_there_is_a_tutorial():
    assert TUTORIAL in NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_a_notebook_is_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, cell.source[:80]


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_a_notebook_runs_top_to_bottom(path):
    """Every cell runs; the tutorial's figures are the paper's (axis_x, axis_y, deviation
    shown inline, and the DOB/ISMC comparison), its numbers say what the paper says."""
    nb = nbformat.read(path, as_version=4)
    if path == TUTORIAL:
        nb.cells.append(new_code_cell(CHECKS))
    execute(nb)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    if path == TUTORIAL:
        images = [o for o in outputs if "image/png" in o.get("data", {})]
        assert len(images) >= 4                     # three paper figures + the comparison
        html = [o["data"]["text/html"] for o in outputs if "text/html" in o.get("data", {})]
        assert any("<iframe" in h for h in html) and any("<table>" in h for h in html)


def test_a_planted_error_in_a_cell_fails_the_run():
    nb = nbformat.read(TUTORIAL, as_version=4)
    cell = next(c for c in nb.cells if c.cell_type == "code" and "load_experiment(" in c.source
                and "exp =" in c.source)
    cell.source = cell.source.replace('exp.cases["proposed_bl"]', 'exp.cases["no_such_case"]')
    assert "no_such_case" in cell.source
    with pytest.raises(CellExecutionError):
        execute(nb)
