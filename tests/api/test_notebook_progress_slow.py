"""Progress where it is read: one line rewritten in place on a terminal, a line each time into a pipe,
and in a notebook one updating progress bar, fed by the run's metrics, in place of the progress lines
and the result block, in both modes."""
from __future__ import annotations

import pytest


@pytest.mark.slow
def test_a_notebook_shows_one_bar_per_run_in_both_modes_and_no_progress_lines(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("tqdm")
    pytest.importorskip("ipywidgets")
    cell = "import zenrl\nrun = zenrl.train('ppo', mode={mode!r}, run_dir={mode!r}, steps=4096, eval_episodes=1, " \
           "progress_every=0.1)\nrun.summary['env_steps']"
    notebook = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(cell.format(mode=mode))
                                               for mode in ("inprocess", "processes")])
    nbclient.NotebookClient(notebook, timeout=120, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    for cell in notebook.cells:
        assert not [o for o in cell.outputs if o.output_type == "error"], cell.outputs
        widgets = [o for o in cell.outputs if "application/vnd.jupyter.widget-view+json" in o.get("data", {})]
        assert len(widgets) == 1, cell.outputs  # one bar
        text = "".join(o.get("text", "") for o in cell.outputs if o.output_type == "stream")
        assert "[ppo]" not in text and "greedy evaluation" not in text, text  # no progress line, no result block
        # what a saved notebook shows without the widget: the result, as the cell's last text
        last = [o for o in cell.outputs if o.output_type == "stream"][-1]["text"].strip().splitlines()[-1]
        assert last.startswith("ppo seed 0: ") and "greedy" in last and "env steps in" in last, last
        assert "solved at" in last or "not solved" in last
        assert int(cell.outputs[-1]["data"]["text/plain"]) >= 4096
    assert (tmp_path / "processes" / "summary.json").exists()
