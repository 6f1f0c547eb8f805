"""The notebooks a student runs: examples/acrobot_chapter.ipynb executes top to bottom headless
(nbclient, as autograding and CI run it) with every figure cell showing its figure, and
``zenrl.explore`` executes headless without stalling the cells after it."""
from __future__ import annotations

import re
import resource
import time
from pathlib import Path

import pytest

from tests.api.test_notebook import NOTEBOOK, nbformat

nbclient = pytest.importorskip("nbclient")


def execute(notebook, folder: Path, cell_timeout_s: int) -> float:
    """Execute ``notebook`` in place with ``folder`` as its working directory; returns the seconds it
    took. A cell that raises fails the test with its traceback (CellExecutionError)."""
    client = nbclient.NotebookClient(notebook, timeout=cell_timeout_s, kernel_name="python3",
                                     resources={"metadata": {"path": str(folder)}})
    started = time.monotonic()
    client.execute()
    return time.monotonic() - started


def cpu_seconds_of_children() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def data_of(cell) -> dict:
    """Every mime type's data the cell displayed."""
    found = {}
    for output in cell.get("outputs", []):
        found.update(output.get("data", {}))
    return found


def tables_of(cell) -> list[str]:
    """The plain text of every table (a DataFrame's HTML beside it) the cell displayed."""
    return [output["data"]["text/plain"] for output in cell.get("outputs", [])
            if "<table" in output.get("data", {}).get("text/html", "")]


@pytest.mark.slow
@pytest.mark.timeout(1500)  # trains four algorithms and four experiments at the student's budgets
def test_the_chapter_notebook_runs_top_to_bottom_and_its_saved_outputs_hold_every_result(tmp_path):
    """Every cell, at the budgets a student runs (SCALE 1.0), headless: every figure cell shows its figure,
    every training cell's saved text ends with the run's result (a saved progress bar shows only 0%), and
    every table, the results' and each experiment's, holds a value in every cell, none missing."""
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    assert "SCALE = 1.0" in notebook.cells[1].source
    cpu_before = cpu_seconds_of_children()
    took = execute(notebook, tmp_path, cell_timeout_s=900)
    # the kernel and its runs' processes, once ended: what the notebook costs whatever else shares the machine
    print(f"examples/acrobot_chapter.ipynb executed in {took:.0f} s, "
          f"{cpu_seconds_of_children() - cpu_before:.0f} CPU seconds")
    nbformat.write(notebook, tmp_path / "executed.ipynb")  # what a student's saved notebook holds
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    for cell in code:
        assert not [o for o in cell.outputs if o.output_type == "error"], cell.source
        tags = set(cell.metadata.get("tags", ()))
        if "figure" in tags:
            assert "image/png" in data_of(cell), f"no figure shown by:\n{cell.source}"
        if "animation" in tags:
            assert "<script" in data_of(cell).get("text/html", ""), f"no animation shown by:\n{cell.source}"
    training = [cell for cell in code if "= trained(" in cell.source]
    assert len(training) == 4
    for cell in training:
        last = [o for o in cell.outputs if o.output_type == "stream"][-1]["text"].strip().splitlines()[-1]
        assert "solved at" in last and "greedy" in last, (cell.source, last)
    experiments = [cell for cell in code if "zenrl.sweep(" in cell.source]
    assert [cell.source.split('"')[1] for cell in experiments] == ["dqn", "reinforce", "ac", "ppo"]
    results = next(cell for cell in code if "rows.append" in cell.source)
    for cell in [results, *experiments]:
        [table] = tables_of(cell)
        assert "None" not in table and "NaN" not in table, f"a missing value in the table of:\n{cell.source}\n{table}"
    for cell in experiments[1:]:  # the policy-gradient experiments' budgets let their settings solve
        assert re.search(r"\b[12]/2\b", tables_of(cell)[0]), tables_of(cell)[0]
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
