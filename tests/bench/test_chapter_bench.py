"""bench/chapter.py, the check that the chapter notebook's budgets give every result it shows."""
from __future__ import annotations

import pytest

from bench import chapter

nbformat = pytest.importorskip("nbformat")


def test_the_chapter_check_finds_what_a_broken_notebook_shows():
    """bench/chapter.py's problems, on made-up outputs: a raised cell, a figure cell without its figure, and
    at the student's budgets only, a run that did not solve and a table with a missing value."""
    new_cell, stream = nbformat.v4.new_code_cell, nbformat.v4.new_output
    def table(text):
        return nbformat.v4.new_output("display_data", data={"text/plain": text, "text/html": "<table></table>"})
    results = ("solved at 90,000 env steps, greedy -80.1 +/- 9.0", "not solved, greedy -500.0 +/- 0.0",
               "solved at 21,000 env steps, greedy -90.0 +/- 20.0", "solved at 9 env steps, greedy -1 +/- 0")
    cells = [new_cell("x = trained('ppo')", outputs=[stream("stream", name="stdout", text=f"ppo: {result}\n")])
             for result in results]
    cells += [new_cell(f'table, runs = zenrl.sweep("{algo}", {{}})', outputs=[table("gamma 0.99  2/2")])
              for algo in ("dqn", "reinforce", "ac", "ppo")]
    cells += [new_cell("rows.append(1)", outputs=[table("ppo  -80.1")])]
    good = nbformat.v4.new_notebook(cells=cells)
    assert chapter.problems(good, full_budgets=False) == []
    assert [p.split(" ends with")[0] for p in chapter.problems(good, full_budgets=True)] == ["a training cell"]
    broken = nbformat.v4.new_notebook(cells=[*cells, new_cell("plot()", metadata={"tags": ["figure"]}),
                                             new_cell("1/0", outputs=[stream("error", ename="ZeroDivisionError",
                                                                              evalue="", traceback=[])])])
    broken.cells[-3].outputs = [table("ppo  None")]
    found = chapter.problems(broken, full_budgets=False)
    assert [p.split(":")[0] for p in found] == ["no figure shown by", "a cell raised"]
    found = chapter.problems(broken, full_budgets=True)
    assert [p.split(":")[0].split(" ends with")[0] for p in found] == [
        "no figure shown by", "a cell raised", "a training cell", "a missing value in the table of"]
