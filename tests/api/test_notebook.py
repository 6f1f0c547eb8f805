"""The notebooks a student runs: examples/acrobot_chapter.ipynb executes top to bottom headless
(nbclient, as autograding and CI run it) with every figure cell showing its figure, and
``zenrl.explore`` executes headless without stalling the cells after it."""
from __future__ import annotations

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
NOTEBOOK = Path(__file__).resolve().parents[2] / "examples" / "acrobot_chapter.ipynb"


def test_the_chapter_notebook_is_stored_clean_and_tags_its_figure_cells():
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(notebook)
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    assert not [cell for cell in code if cell.outputs or cell.execution_count], "stored with outputs"
    tagged = [cell for cell in code if {"figure", "animation"} & set(cell.metadata.get("tags", ()))]
    assert len(tagged) >= 10


def text_of(cell) -> str:
    """What a saved notebook shows of a cell without running it: its printed text and the plain text of
    what it displayed (a table's)."""
    return "".join(output.get("text", "") + output.get("data", {}).get("text/plain", "")
                   for output in cell.get("outputs", []))
