"""The seeds a command line gives (launch/seeds.py): a count, ranges and lists, and what is refused."""
from __future__ import annotations

from argparse import ArgumentTypeError

import pytest

from zenrl.cli.commands import main
from zenrl.launch.seeds import parse_seeds


@pytest.mark.parametrize("text, seeds", [
    ("1", [0]),
    ("3", [0, 1, 2]),  # a count
    ("20", list(range(20))),
    (" 2 ", [0, 1]),
    ("5-9", [5, 6, 7, 8, 9]),  # both ends in
    ("3-3", [3]),  # one seed
    ("0-4", [0, 1, 2, 3, 4]),
    ("5,7,9", [5, 7, 9]),
    ("0,2", [0, 2]),
    ("9,5", [9, 5]),  # in the order given
    ("0-2,10", [0, 1, 2, 10]),  # a lone number beside others is a seed, not a count
    ("10, 0-1", [10, 0, 1]),
    ("0,", None), ("", None), (" ", None), ("a", None), ("1.5", None), ("0x3", None), ("٣", None),
    ("0", None),  # a count of no seeds
    ("4-2", None),  # reversed
    ("-1", None), ("-1-3", None), ("0--3", None), ("0,-2", None),  # negative
    ("2,2", None), ("0-3,2", None), ("1-2,2-3", None),  # a seed twice
])
def test_a_count_a_range_a_list_or_a_mix(text, seeds):
    if seeds is not None:
        assert parse_seeds(text) == seeds
    else:
        with pytest.raises(ArgumentTypeError):
            parse_seeds(text)


def test_a_refusal_says_what_was_wrong():
    for text, words in (("4-2", "runs backwards; write 2-4"), ("0-3,2,3", "seed 2, 3 named more than once"),
                        ("0", "at least 1"), ("-1", "a seed is a whole number >= 0")):
        with pytest.raises(ArgumentTypeError, match=words):
            parse_seeds(text)


@pytest.mark.parametrize("command", [["compare", "--algos", "ppo"], ["sweep", "--algo", "ppo", "--set", "gamma=0.9"]])
def test_a_grid_refuses_bad_seeds_before_any_run(command, tmp_path, capsys):
    with pytest.raises(SystemExit) as stopped:
        main([*command, "--seeds", "4-2", "--out", str(tmp_path / "out")])
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert "--seeds: '4-2': the range 4-2 runs backwards" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("given, seeds", [([], [0, 1, 2]), (["--seeds", "2"], [0, 1]),
                                          (["--seeds", "5-7,9"], [5, 6, 7, 9])])
def test_a_grid_runs_on_the_seeds_given_a_count_as_before_or_the_seeds_themselves(given, seeds, monkeypatch, tmp_path):
    import pandas as pd

    from zenrl.cli import experiments
    from zenrl.launch.grid_settings import seed_list
    asked = []

    def fake_report(settings, seeds, out, jobs=None, **common):
        asked.append(seed_list(seeds))
        return pd.DataFrame({"setting": [s.name for s in settings]}), []
    monkeypatch.setattr(experiments, "run_report", fake_report)
    assert main(["compare", "--algos", "ppo", *given, "--out", str(tmp_path / "out")]) == 0
    assert asked == [seeds]


@pytest.mark.parametrize("given, seeds", [(3, [0, 1, 2]), ([4, 2], [4, 2]), ("5-7,9", [5, 6, 7, 9]), ("2", [0, 1])])
def test_python_takes_a_count_a_list_or_the_command_lines_text(given, seeds):
    from zenrl.launch.grid_settings import seed_list
    assert seed_list(given) == seeds


@pytest.mark.parametrize("given, message", [(0, "a count of at least 1"), ("4-2", "runs backwards"),
                                            ("", "give a count"), ([1, 1], "distinct")])
def test_python_refuses_what_the_command_line_refuses_without_naming_a_flag(given, message):
    from zenrl.algos import ConfigError
    from zenrl.launch.grid_settings import seed_list
    with pytest.raises(ConfigError, match=message) as refused:
        seed_list(given)
    assert "--seeds" not in str(refused.value)
