"""The notebooks a student runs: examples/acrobot_chapter.ipynb executes top to bottom headless
(nbclient, as autograding and CI run it) with every figure cell showing its figure, and
``zenrl.explore`` executes headless without stalling the cells after it."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "acrobot_chapter.ipynb"


def execute(notebook, folder: Path, cell_timeout_s: int) -> float:
    """Execute ``notebook`` in place with ``folder`` as its working directory; returns the seconds it
    took. A cell that raises fails the test with its traceback (CellExecutionError)."""
    client = nbclient.NotebookClient(notebook, timeout=cell_timeout_s, kernel_name="python3",
                                     resources={"metadata": {"path": str(folder)}})
    started = time.monotonic()
    client.execute()
    return time.monotonic() - started


def data_of(cell) -> dict:
    """Every mime type's data the cell displayed."""
    found = {}
    for output in cell.get("outputs", []):
        found.update(output.get("data", {}))
    return found


def test_the_chapter_notebook_is_stored_clean_and_tags_its_figure_cells():
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(notebook)
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    assert not [cell for cell in code if cell.outputs or cell.execution_count], "stored with outputs"
    tagged = [cell for cell in code if {"figure", "animation"} & set(cell.metadata.get("tags", ()))]
    assert len(tagged) >= 10


@pytest.mark.slow
@pytest.mark.timeout(900)  # trains four algorithms and three experiments, if briefly
def test_the_chapter_notebook_runs_top_to_bottom_and_every_figure_cell_shows_its_figure(tmp_path):
    """Every cell, at a hundredth of its budgets (its SCALE): what the cells do is what is tested here,
    not how well the runs learn (tests/test_training.py's job)."""
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    setup = notebook.cells[1]
    assert "SCALE = 1.0" in setup.source
    setup.source = setup.source.replace("SCALE = 1.0", "SCALE = 0.01")
    took = execute(notebook, tmp_path, cell_timeout_s=600)
    print(f"examples/acrobot_chapter.ipynb executed in {took:.0f} s")
    for cell in notebook.cells:
        if cell.cell_type != "code":
            continue
        assert not [o for o in cell.outputs if o.output_type == "error"], cell.source
        tags = set(cell.metadata.get("tags", ()))
        if "figure" in tags:
            assert "image/png" in data_of(cell), f"no figure shown by:\n{cell.source}"
        if "animation" in tags:
            assert "<script" in data_of(cell).get("text/html", ""), f"no animation shown by:\n{cell.source}"
    assert (tmp_path / "chapter" / "ppo" / "summary.json").exists()  # its runs went into its own folder


@pytest.mark.slow
def test_explore_executes_headless_and_the_next_cells_run(finished_runs, tmp_path):
    pytest.importorskip("ipywidgets")
    new_cell = nbformat.v4.new_code_cell
    notebook = nbformat.v4.new_notebook(cells=[
        new_cell(f"import zenrl\nbox = zenrl.explore(zenrl.load({str(finished_runs['ppo'])!r}))\nbox"),
        new_cell("figure = box.figure\nbox.children[0].children[0].value = 3.0\nprint(box.figure is figure)"),
        new_cell("print('the next cell ran')")])
    execute(notebook, tmp_path, cell_timeout_s=60)
    first, moved, last = notebook.cells
    assert "image/png" in data_of(first)  # the maps show even where no widget can
    assert "application/vnd.jupyter.widget-view+json" in data_of(first)
    assert moved.outputs[0]["text"].strip() == "True"  # redrawn in place
    assert last.outputs[0]["text"].strip() == "the next cell ran"
