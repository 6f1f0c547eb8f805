"""What the command line and ``import zenrl`` load: the help of every command, the version, the algorithm
registry, ``zenrl watch`` and ``zenrl record`` and the supervisor of a processes-mode run import no torch
(nor Gymnasium, pandas or matplotlib where the command needs none), and torch loads as soon as a network
is built.

Each check runs in a fresh interpreter, whose ``sys.modules`` says what was imported. How long these
take is measured by bench/startup.py, not here.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from tests.helpers import free_endpoint
from zenrl.cli.commands import HANDLERS

HEAVY = ("torch", "gymnasium", "pandas", "matplotlib")


def fresh_interpreter(script: str, timeout_s: float = 120) -> dict:
    """Run ``script`` in a new interpreter; it ends by printing one JSON line, returned here."""
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, text=True,
                          timeout=timeout_s)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


HELP_ARGVS = [["--help"], ["--version"], *([name, "--help"] for name in HANDLERS)]


def test_help_and_version_of_every_command_import_no_torch():
    """The ``zenrl`` command itself (cli/entry.py, as the installed script calls it) with each argv."""
    found = fresh_interpreter(f"""
        import contextlib, io, json, sys
        from zenrl.cli.entry import main
        loaded, exits, printed = {{}}, {{}}, {{}}
        for argv in {HELP_ARGVS!r}:
            sys.argv = ["zenrl", *argv]
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                try:
                    main()
                except SystemExit as exit_:
                    exits[" ".join(argv)] = exit_.code
            printed[" ".join(argv)] = out.getvalue()
            loaded[" ".join(argv)] = [m for m in {HEAVY!r} if m in sys.modules]
        print(json.dumps({{"loaded": loaded, "exits": exits, "printed": printed}}))
    """)
    assert found["exits"] == {" ".join(argv): 0 for argv in HELP_ARGVS}
    assert found["printed"]["--version"].startswith("zenrl ")
    assert "--stop-when-solved" in found["printed"]["train --help"]
    assert "RUN_ID|RUN_DIR" in found["printed"]["watch --help"]
    assert found["loaded"] == {" ".join(argv): [] for argv in HELP_ARGVS}


def test_the_algorithm_registry_is_read_without_torch_and_a_network_loads_it():
    found = fresh_interpreter(f"""
        import json, sys
        import zenrl
        import zenrl.algos
        from zenrl.algos import ALGORITHMS
        configs = {{name: algorithm.config().validate().to_dict()["algo"] for name, algorithm in ALGORITHMS.items()}}
        summaries = [algorithm.summary for algorithm in zenrl.algos.ALGORITHMS.values()]
        before = [m for m in {HEAVY!r} if m in sys.modules]
        cfg = ALGORITHMS["ppo"].config().validate()
        policy = ALGORITHMS["ppo"].make_policy(cfg, 6, 3)
        import torch
        print(json.dumps({{"configs": configs, "summaries": len(summaries), "before": before,
                          "after": "torch" in sys.modules, "module": isinstance(policy, torch.nn.Module)}}))
    """)
    assert found["configs"] == {"dqn": "dqn", "reinforce": "reinforce", "ac": "ac", "ppo": "ppo", "qrdqn": "qrdqn"}
    assert found["summaries"] == 5
    assert found["before"] == [], "import zenrl and reading the algorithm registry imported these"
    assert found["after"] and found["module"]


def test_the_commands_that_need_no_torch_import_none(tmp_path):
    """``zenrl watch`` and ``zenrl record`` (which only read a run's metrics over Zenoh) run to their end:
    here they reach no learner within their --duration and exit 2, having opened their session. And the
    modules ``zenrl train`` supervises a processes-mode run with, which the slow test below runs."""
    endpoint = free_endpoint()
    commands = [["watch", "x", "--connect", endpoint, "--duration", "1"],
                ["record", "x", "--connect", endpoint, "--out", str(tmp_path / "m.csv"), "--duration", "1"]]
    found = fresh_interpreter(f"""
        import contextlib, io, json, sys
        from zenrl.cli.commands import main
        codes, loaded = [], {{}}
        for command in {commands!r}:
            with contextlib.redirect_stderr(io.StringIO()):
                codes.append(main(command))
            loaded[command[0]] = [m for m in ("torch", "pandas", "matplotlib") if m in sys.modules]
        import zenrl.launch.train
        loaded["train"] = [m for m in ("torch", "pandas", "matplotlib") if m in sys.modules]
        print(json.dumps({{"codes": codes, "loaded": loaded}}))
    """)
    assert found["codes"] == [2, 2]
    assert found["loaded"] == {"watch": [], "record": [], "train": []}

