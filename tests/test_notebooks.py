"""The walkthrough notebooks run top to bottom on small data (about a minute for all four).

Each is executed from a fresh kernel in the notebooks folder; the committed copies
keep their outputs and are not modified. Notebook 01 opens the real Scotsman leg
when ../shared/data is present and a simulated leg otherwise, so it runs either way.
"""

from __future__ import annotations

from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
WALKTHROUGHS = (
    "01_open_a_leg.ipynb",
    "02_detection.ipynb",
    "03_classify_one_contact.ipynb",
    "04_survey_run.ipynb",
)


@pytest.mark.slow
@pytest.mark.parametrize("name", WALKTHROUGHS)
def test_notebook_runs(name, tmp_path, monkeypatch):
    # the notebooks make their folders with tempfile: under this test's folder, removed
    # by pytest, not left in the system's temporary folder after every run
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    path = NOTEBOOKS / name
    nb = nbformat.read(path, as_version=4)
    assert any(c.cell_type == "code" for c in nb.cells)
    # committed executed: every code cell has run, in order
    counts = [c.execution_count for c in nb.cells if c.cell_type == "code"]
    assert counts == list(range(1, len(counts) + 1)), f"{name} is not committed executed"
    client = nbclient.NotebookClient(
        nb,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOKS)}},
    )
    client.execute()  # raises CellExecutionError with the failing cell's traceback
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    assert not errors
