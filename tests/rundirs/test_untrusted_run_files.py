"""Every run file a command reads, crafted, through every command that reads it: each gives success or
one line that names a run file or --config (exit code 2 from the command line, a ValueError-style error from Python),
never a traceback, and no command changes a file of the run. Commands that would train stop where training would begin
(``would_train``): everything a resume or ``--config`` checks is checked by then, and nothing is written."""
from __future__ import annotations

import io
import os
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import zenrl
from zenrl.cli.commands import main
from zenrl.launch.errors import TrainingError
from zenrl.launch.rundir import RUN_FILES
from zenrl.launch.watch import read_endpoint
from zenrl.learner.metrics_file import check_metrics
from zenrl.learner.run_files import RunFileError, read_json
from zenrl.learner.visited import load_visited


class WouldTrain(Exception):
    """Raised where a command would start training, once everything before that has passed."""


@pytest.fixture
def would_train(monkeypatch):
    """``zenrl.launch.train.train`` checks the config as a run does before it touches a file, then stops."""
    from zenrl.launch import rundir

    def fake(cfg, resume=False, overwrite=False, sinks=()):
        rundir.check_config(cfg)
        raise WouldTrain(cfg)
    monkeypatch.setattr("zenrl.launch.train.train", fake)
    monkeypatch.setattr("zenrl.launch.watch.watch", lambda *args, **kwargs: (_ for _ in ()).throw(WouldTrain()))
    monkeypatch.setattr("zenrl.launch.watch.record", lambda *args, **kwargs: (_ for _ in ()).throw(WouldTrain()))


def snapshot(run_dir: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}


def header_claiming(shape: tuple[int, ...]) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": "<f4", "fortran_order": False, "shape": shape})
    return buffer.getvalue()


def npz(**members: bytes) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, data in members.items():
            archive.writestr(f"{name}.npy", data)
    return buffer.getvalue()


def saved(arrays: dict, compressed: bool = False) -> bytes:
    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)
    return buffer.getvalue()


def torch_bytes(obj) -> bytes:
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def metrics_with(real: bytes, change) -> bytes:
    lines = real.decode().splitlines()
    header, rows = lines[0], [row.split(",") for row in lines[1:]]
    return change(header, rows).encode()


def set_field(column: int, value: str):
    return lambda header, rows: "\n".join([header, *[",".join(r[:column] + [value] + r[column + 1:])
                                                     for r in rows[:1]], *[",".join(r) for r in rows[1:]]]) + "\n"


def deep(levels: int) -> bytes:
    return b"[" * levels + b"]" * levels


FIFO, DEVICE = "a FIFO", "a link to /dev/zero"  # made in place of the file: a reader must not block on them
GARBAGE = {"empty": b"", "binary": bytes(range(256)) * 8, "one long line": b"x" * 300_000, FIFO: FIFO,
           DEVICE: DEVICE}
JSON_FILES = {
    "nested 100,000 levels": deep(100_000),
    "nested 900 levels": b'{"algo": "ppo", "a": ' + deep(900) + b"}",
    "a list": b"[1, 2]",
    "a 5,000-digit number": b'{"algo": "ppo", "steps": ' + b"9" * 5000 + b"}",
    "1e400": b'{"algo": "ppo", "gamma": 1e400}',
    "NaN": b'{"algo": "ppo", "gamma": NaN}',
    "a string where a number goes": b'{"algo": "ppo", "gamma": "high", "stopped_by": [1], "eval_mean": "x", '
                                    b'"eval_episodes": 3, "solved": "yes"}',
    "an unknown algorithm": b'{"algo": "sarsa"}',
    "bad UTF-8": b'{"algo": "\xff"}',
}
CRAFTED = {  # file -> {what: its bytes, or a function of the real file's bytes}
    "config.json": {**GARBAGE, **JSON_FILES,
                    "another env": lambda real: real.replace(b'"Acrobot-v1"', b'"CartPole-v1"'),
                    "hidden nested": lambda real: real.replace(b'"64,64"', b'[[[64]]]')},
    "summary.json": {**GARBAGE, **JSON_FILES},
    "metrics.csv": {
        **GARBAGE,
        "no header": lambda real: b"\n".join(real.split(b"\n")[1:]),
        "only the header": lambda real: real.split(b"\n")[0] + b"\n",
        "a 200 KB field": lambda real: metrics_with(real, set_field(9, "1" * 200_000)),
        "env_steps of 5,000 digits": lambda real: metrics_with(real, set_field(2, "9" * 5000)),
        "env_steps in other digits": lambda real: metrics_with(real, set_field(2, "\u0663")),
        "wall_s NaN": lambda real: metrics_with(real, set_field(1, "nan")),
        "a kind no run writes": lambda real: metrics_with(real, set_field(0, "=cmd()")),
        "a loss that is text": lambda real: metrics_with(real, set_field(9, "loss")),
        "a NUL byte": lambda real: real.replace(b"update", b"upd\x00ate", 1),
        "a column twice": lambda real: real.replace(b"loss_value", b"loss_policy", 1),
        "a row too short mid-file": lambda real: real.replace(b"\n", b",\n", 1).replace(b",\n", b"\n", 1)
        .replace(b"\nupdate,", b"\nupdate\nupdate,", 1),
    },
    "visited.npz": {
        **GARBAGE,
        "a header claiming (10**12, 6)": npz(observations=header_claiming((10**12, 6)) + b"\0" * 64,
                                             env_steps=header_claiming((10**12,)), seen=header_claiming(())),
        "compressed, claiming (10**8, 6)": saved({"observations": np.zeros((10**5, 6), np.float32)}, compressed=True),
        "observations of 4 numbers": saved({"observations": np.zeros((5, 4), np.float32),
                                            "env_steps": np.zeros(5, np.int64), "seen": np.int64(5)}),
        "pickled objects": saved({"observations": np.array([None, 1], dtype=object)}),
        "seen below the sample": saved({"observations": np.zeros((5, 6), np.float32),
                                        "env_steps": np.zeros(5, np.int64), "seen": np.int64(2)}),
        "cut in half": lambda real: real[:len(real) // 2],
    },
    "checkpoint.pt": {
        **GARBAGE,
        "cut in half": lambda real: real[:len(real) // 2],
        "a list": torch_bytes([1, 2, 3]),
        "a solve that never was": lambda real: torch_bytes(_tampered(real, lambda c: c["counters"].update(
            solved_env_steps=1, solved_wall_s=0.1))),
        "a million returns": lambda real: torch_bytes(_tampered(real, lambda c: c.update(
            recent_returns=list(range(10**6))))),
        "a config nested deep": lambda real: torch_bytes(_tampered(real, lambda c: c["config"].update(
            hidden=[[[[64]]]]))),
        "another gamma": lambda real: torch_bytes(_tampered(real, lambda c: c["config"].update(gamma=0.5))),
        "a tensor for gamma": lambda real: torch_bytes(_tampered(real, lambda c: c["config"].update(
            gamma=torch.tensor([0.99, 0.5])))),
    },
    "endpoint.txt": {
        **GARBAGE,
        "two lines": b"tcp/127.0.0.1:7447\ntcp/127.0.0.1:7448\n",
        "no endpoint": b"no-such-thing\n",
        "a port of 0": b"tcp/127.0.0.1:0\n",
        "an escape sequence": b"tcp/127.0.0.1:7447\x1b[2J\n",
        "a good one": b"tcp/127.0.0.1:7447\n",
    },
}


def _tampered(real: bytes, change) -> dict:
    checkpoint = torch.load(io.BytesIO(real), weights_only=True)
    change(checkpoint)
    return checkpoint


def commands(run_dir: Path, out: Path) -> dict[str, list]:
    """What reads each file: command lines (lists) and Python calls (callables)."""
    resume = ["train", "--resume", str(run_dir), "--steps", "8192"]
    plot = ["plot", str(run_dir), "--out", str(out)]
    run = zenrl.Run
    return {
        "config.json": [resume, plot, ["train", "--config", str(run_dir / "config.json"), "--run-dir", str(out)],
                        lambda: run(run_dir).config, lambda: repr(run(run_dir)), lambda: run(run_dir).title],
        "summary.json": [resume, lambda: run(run_dir).summary, lambda: repr(run(run_dir))],
        "metrics.csv": [resume, plot, lambda: run(run_dir).metrics],
        "visited.npz": [resume, plot, lambda: run(run_dir).visited],
        "checkpoint.pt": [resume, plot, ["eval", str(run_dir), "--episodes", "1"],
                          ["eval", str(run_dir / "checkpoint.pt"), "--episodes", "1"], lambda: zenrl.load(run_dir),
                          lambda: run(run_dir).agent()],
        "endpoint.txt": [["watch", str(run_dir)], ["record", str(run_dir), "--out", str(out / "r.csv")]],
    }


@pytest.fixture(scope="module")
def real_run(tmp_path_factory, finished_runs) -> Path:
    """The finished tiny PPO run, with the endpoint.txt of a processes-mode run (watch and record read it)."""
    run_dir = tmp_path_factory.mktemp("real") / "ppo"
    shutil.copytree(finished_runs["ppo"], run_dir)
    (run_dir / "endpoint.txt").write_text("tcp/127.0.0.1:7447\n")
    return run_dir


CASES = [(name, what) for name, crafted in CRAFTED.items() for what in crafted]


@pytest.mark.parametrize("name, what", CASES, ids=[f"{name}: {what}" for name, what in CASES])
def test_every_crafted_run_file_is_success_or_one_line_through_every_command_and_nothing_changes(
        real_run, tmp_path, would_train, capsys, name, what):
    run_dir = tmp_path / "run"
    shutil.copytree(real_run, run_dir)
    if name == "endpoint.txt":  # watch and record read a run that is still going
        (run_dir / "summary.json").unlink()
    crafted, path = CRAFTED[name][what], run_dir / name
    if crafted in (FIFO, DEVICE):
        path.unlink(missing_ok=True)
        os.mkfifo(path) if crafted == FIFO else path.symlink_to("/dev/zero")
    else:
        path.write_bytes(crafted((real_run / name).read_bytes()) if callable(crafted) else crafted)
    before = snapshot(run_dir)
    for command in commands(run_dir, tmp_path / "out")[name]:
        outcome = _outcome(command, capsys)
        assert outcome == "ok" or (outcome.count("\n") == 0 and "Traceback" not in outcome
                                   and any(named in outcome for named in (*RUN_FILES, "--config"))), (command, outcome)
        assert snapshot(run_dir) == before, f"{command} changed the run's files"


def _outcome(command, capsys) -> str:
    """"ok", or the one error line; a traceback, a second line or an unexpected exception fails."""
    if callable(command):
        try:
            command()
        except (ValueError, TrainingError, FileNotFoundError) as exc:
            return f"{type(exc).__name__}: {exc}"
        return "ok"
    try:
        code = main(list(command))
    except WouldTrain:
        code = 0
    err = capsys.readouterr().err
    if code == 0:
        return "ok"
    assert code == 2, (command, code, err)
    lines = [line for line in err.splitlines() if not line.startswith("zenrl plot: ")]
    assert len(lines) == 1 and lines[0].startswith("zenrl: error: "), (command, err)
    return lines[0]


READERS = {  # a run file -> what reads it in Python, beside the commands above
    "config.json": lambda path: read_json(path),
    "summary.json": lambda path: read_json(path),
    "metrics.csv": lambda path: check_metrics(path),
    "visited.npz": lambda path: load_visited(path, 6),
    "endpoint.txt": lambda path: read_endpoint(path),
}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(sorted(READERS)), data=st.data())
def test_a_reader_of_any_bytes_gives_the_file_or_one_line_naming_it(real_run, tmp_path, name, data):
    """Whatever a run file holds (random bytes, or the real file with bytes changed, cut or repeated),
    its reader returns or raises RunFileError in one line that names the file."""
    real = (real_run / name).read_bytes()
    content = data.draw(st.one_of(
        st.binary(max_size=4096),
        st.tuples(st.integers(0, max(0, len(real) - 1)), st.binary(min_size=1, max_size=64))
        .map(lambda cut: real[:cut[0]] + cut[1] + real[cut[0] + len(cut[1]):]),
        st.integers(0, len(real)).map(lambda n: real[:n]),
        st.integers(2, 50).map(lambda n: real * n)))
    path = tmp_path / name
    path.write_bytes(content)
    try:
        READERS[name](path)
    except RunFileError as exc:
        assert str(exc).startswith(str(path)) and "\n" not in str(exc), str(exc)


@pytest.mark.parametrize("shape", [b"((2, 6)", b"(2, \x00\x00", b"('''2,", b"(2, 6\\"])
def test_a_visited_npz_whose_array_header_does_not_tokenize_is_one_line_naming_it(tmp_path, shape):
    """numpy tokenizes an array's header: an unbalanced bracket, a NUL or an open quote there is refused
    as the file's own fault (found by the fuzz test above)."""
    import io
    import zipfile

    import numpy as np
    buffer = io.BytesIO()
    np.save(buffer, np.zeros((2, 6), np.float32))
    raw = bytearray(buffer.getvalue())
    at = raw.index(b"(2, 6)")
    raw[at:at + 6] = shape.ljust(6, b" ")
    path = tmp_path / "visited.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as archive:
        archive.writestr("observations.npy", bytes(raw))
    with pytest.raises(RunFileError, match=f"{path}: not a visited-states file"):
        load_visited(path, 6)
