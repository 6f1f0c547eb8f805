"""The chapter notebook at the budgets a student runs: does every result it shows come out?

    python -m bench.chapter [--scale 1.0] [--out bench/results/chapter]

Executes examples/acrobot_chapter.ipynb headless (nbclient, as autograding runs it) with its ``SCALE``
set to ``--scale`` (every training budget is multiplied by it; 1.0 is the student's), in OUT, where
its runs land under OUT/chapter and the executed notebook is saved as OUT/executed.ipynb. It prints
the wall and CPU seconds it took, each training cell's result line and each table the notebook
showed, then every problem ``problems`` finds (a cell that raised, a figure cell without its figure,
and at full budgets a table with a missing value, a training run or policy-gradient experiment that
did not solve) and exits 1 if there is any. At the student's budgets it trains four runs and 26
sweep runs, several minutes of both cores: the test suite executes the notebook at a small scale
(tests/api/test_notebook_slow.py), and this script is the check that its budgets are enough.
"""
from __future__ import annotations

import argparse
import re
import resource
import sys
import time
from pathlib import Path

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "acrobot_chapter.ipynb"
STUDENT_SCALE = "SCALE = 1.0"


def read_notebook(scale: float = 1.0):
    """The chapter notebook, its SCALE set to ``scale``."""
    import nbformat
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    setup = notebook.cells[1]
    if STUDENT_SCALE not in setup.source:
        raise ValueError(f"the notebook's setup cell no longer says {STUDENT_SCALE!r}")
    setup.source = setup.source.replace(STUDENT_SCALE, f"SCALE = {scale!r}")
    return notebook


def execute(notebook, folder: Path, cell_timeout_s: int) -> float:
    """Execute ``notebook`` in place with ``folder`` as its working directory; returns the seconds it
    took. A cell that raises ends it with its traceback (nbclient's CellExecutionError)."""
    import nbclient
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


def code_cells(notebook) -> list:
    return [cell for cell in notebook.cells if cell.cell_type == "code"]


def training_cells(notebook) -> list:
    return [cell for cell in code_cells(notebook) if "= trained(" in cell.source]


def experiment_cells(notebook) -> list:
    return [cell for cell in code_cells(notebook) if "zenrl.sweep(" in cell.source]


def result_line(cell) -> str:
    """The last line a training cell printed: the run's result (a saved progress bar shows only 0%)."""
    streams = [o for o in cell.outputs if o.output_type == "stream"]
    return streams[-1]["text"].strip().splitlines()[-1] if streams else ""


def problems(notebook, full_budgets: bool) -> list[str]:
    """What is wrong with an executed chapter notebook: a cell that raised, a figure or animation cell
    that shows none, a training cell without its result line, a missing experiment or table; and, at the
    student's budgets (``full_budgets``), a results or experiment table with a missing value, a training
    run that did not solve, or a policy-gradient experiment with no setting that solved."""
    found = []
    for cell in code_cells(notebook):
        if [o for o in cell.outputs if o.output_type == "error"]:
            found.append(f"a cell raised:\n{cell.source}")
        tags = set(cell.metadata.get("tags", ()))
        if "figure" in tags and "image/png" not in data_of(cell):
            found.append(f"no figure shown by:\n{cell.source}")
        if "animation" in tags and "<script" not in data_of(cell).get("text/html", ""):
            found.append(f"no animation shown by:\n{cell.source}")
    training = training_cells(notebook)
    if len(training) != 4:
        found.append(f"{len(training)} training cells, not 4")
    for cell in training:
        last = result_line(cell)
        if "greedy" not in last or (full_budgets and "solved at" not in last):
            found.append(f"a training cell ends with {last!r}:\n{cell.source}")
    experiments = experiment_cells(notebook)
    if [cell.source.split('"')[1] for cell in experiments] != ["dqn", "reinforce", "ac", "ppo"]:
        found.append("the experiments are not DQN's, REINFORCE's, the actor-critic's and PPO's, in that order")
    results = [cell for cell in code_cells(notebook) if "rows.append" in cell.source]
    for cell in results[:1] + experiments:
        tables = tables_of(cell)
        if len(tables) != 1:
            found.append(f"{len(tables)} tables shown by:\n{cell.source}")
        elif full_budgets and ("None" in tables[0] or "NaN" in tables[0]):  # short runs leave cells empty
            found.append(f"a missing value in the table of:\n{cell.source}\n{tables[0]}")
    if full_budgets:
        for cell in experiments[1:]:  # the policy-gradient experiments' budgets let their settings solve
            table = "".join(tables_of(cell))
            if not re.search(r"\b[12]/2\b", table):
                found.append(f"no setting solved in:\n{table}")
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", type=float, default=1.0, help="the notebook's SCALE (1.0: the student's budgets)")
    parser.add_argument("--out", default="bench/results/chapter", help="the folder it runs in (must not exist)")
    parser.add_argument("--cell-timeout", type=int, default=1800, help="seconds one cell may take")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if out.exists():
        parser.error(f"{out} exists: give a fresh --out (its runs would be opened, not trained)")
    out.mkdir(parents=True)
    notebook = read_notebook(args.scale)
    cpu_before = cpu_seconds_of_children()
    took = execute(notebook, out, args.cell_timeout)
    cpu = cpu_seconds_of_children() - cpu_before  # the kernel and its runs' processes, once ended
    import nbformat
    nbformat.write(notebook, out / "executed.ipynb")
    print(f"examples/acrobot_chapter.ipynb at SCALE {args.scale:g}: {took:.0f} s, {cpu:.0f} CPU seconds")
    for cell in training_cells(notebook):
        print(f"- {cell.source.splitlines()[0]}\n  {result_line(cell)}")
    for cell in experiment_cells(notebook):
        print(f"\n{cell.source.splitlines()[0]}")
        print("\n".join(tables_of(cell)))
    found = problems(notebook, full_budgets=args.scale >= 1.0)
    for problem in found:
        print(f"\nPROBLEM: {problem}", file=sys.stderr)
    print(f"\n{len(found)} problem(s); the executed notebook is {out / 'executed.ipynb'}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
