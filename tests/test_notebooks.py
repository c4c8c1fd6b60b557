"""The notebooks. CI runs each one top to bottom on a Jupyter kernel with nbmake, on its quick
settings (`python -m pytest -m integration --nbmake tests notebooks`; tests/conftest.py marks
them integration; `python -m pytest --nbmake notebooks` runs them alone); each ends with a
"Check" cell of assertions about what it computed, which fails the run if they do not hold.
Here: that every notebook is set up so (default set), and that figures drawn through jaxad.plot
show on a real kernel (integration)."""

import json
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))


def _code_cells(path):
    return ["".join(cell["source"]) for cell in json.loads(path.read_text())["cells"]
            if cell["cell_type"] == "code"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs_quick_and_ends_with_its_check(path):
    """The first code cell sets QUICK = True (what CI runs), the last one asserts; the
    notebook is committed without outputs."""
    code = _code_cells(path)
    assert code and "\nQUICK = True" in code[0], "CI runs notebooks on quick settings"
    assert code[-1].lstrip().startswith("assert"), "the last code cell checks the results"
    cells = json.loads(path.read_text())["cells"]
    assert all(not cell.get("outputs") for cell in cells if cell["cell_type"] == "code")


@pytest.mark.integration
def test_figures_drawn_with_jaxad_plot_show_on_a_kernel(tmp_path, monkeypatch):
    """A notebook that imports jaxad.plot and draws shows the figure: an executed cell's
    outputs hold an image/png. Importing jaxad.plot switched the kernel's inline backend to
    Agg, and no figure showed."""
    import nbclient
    import nbformat

    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel chooses its inline backend
    notebook = nbformat.v4.new_notebook()
    notebook.cells = [
        nbformat.v4.new_code_cell("import numpy as np\nfrom jaxad import plot"),
        nbformat.v4.new_code_cell(
            "time_s = np.linspace(0.0, 1.0, 11)\n"
            "ax = plot.trajectories([('one cell', time_s, 20.0 * time_s)])"),
    ]
    notebook.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                       "language": "python"}
    executed = nbclient.NotebookClient(notebook, timeout=300, kernel_name="python3",
                                       resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = executed.cells[1].outputs
    images = [output for output in outputs if "image/png" in output.get("data", {})]
    assert len(images) == 1, outputs
    assert "text/plain" in images[0]["data"]  # the figure's repr beside its picture
