"""The notebooks a student runs: examples/acrobot_chapter.ipynb executes top to bottom headless
(nbclient, as autograding and CI run it) with every figure cell showing its figure, and
``zenrl.explore`` executes headless without stalling the cells after it."""
from __future__ import annotations

import pytest

from bench import chapter
from tests.api.test_notebook import nbformat

pytest.importorskip("nbclient")


@pytest.mark.slow
@pytest.mark.timeout(900)  # trains four algorithms and four experiments, briefly
def test_the_chapter_notebook_runs_top_to_bottom_and_its_saved_outputs_hold_every_result(tmp_path):
    """Every cell, at a fiftieth of the student's budgets, headless: every figure cell shows its figure,
    every training cell's saved text ends with the run's result (a saved progress bar shows only 0%), and
    the results and each experiment show their table. That every table is full and the student's budgets
    solve is bench/chapter.py's check (``python -m bench.chapter``), which takes several
    minutes of both cores; learning itself is tests/algos/test_training_slow.py's."""
    notebook = chapter.read_notebook(scale=0.02)
    chapter.execute(notebook, tmp_path, cell_timeout_s=600)
    nbformat.write(notebook, tmp_path / "executed.ipynb")  # what a student's saved notebook holds
    assert chapter.problems(notebook, full_budgets=False) == []
    assert (tmp_path / "chapter" / "ppo" / "summary.json").exists()  # its runs went into its own folder


@pytest.mark.slow
def test_explore_executes_headless_and_the_next_cells_run(finished_runs, tmp_path):
    pytest.importorskip("ipywidgets")
    new_cell = nbformat.v4.new_code_cell
    notebook = nbformat.v4.new_notebook(cells=[
        new_cell(f"import zenrl\nbox = zenrl.explore(zenrl.load({str(finished_runs['ppo'])!r}))\nbox"),
        new_cell("figure = box.figure\nbox.children[0].children[0].value = 3.0\nprint(box.figure is figure)"),
        new_cell("print('the next cell ran')")])
    chapter.execute(notebook, tmp_path, cell_timeout_s=60)
    first, moved, last = notebook.cells
    assert "image/png" in chapter.data_of(first)  # the maps show even where no widget can
    assert "application/vnd.jupyter.widget-view+json" in chapter.data_of(first)
    assert moved.outputs[0]["text"].strip() == "True"  # redrawn in place
    assert last.outputs[0]["text"].strip() == "the next cell ran"
