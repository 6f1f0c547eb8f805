"""bench/optimizer.py: its rounds alternate the sides' order and set each side's torch threads, and it
prints both of its tables."""
from __future__ import annotations

import sys

import torch

from bench import optimizer


def test_rounds_alternate_the_order_and_each_side_steps_at_its_own_thread_count():
    calls = []
    threads_before = torch.get_num_threads()
    try:
        sides = {"one": (1, lambda: calls.append(("one", torch.get_num_threads()))),
                 "two": (2, lambda: calls.append(("two", torch.get_num_threads())))}
        times = optimizer.interleaved(sides, rounds=3, steps=2)
    finally:
        torch.set_num_threads(threads_before)
    assert calls == [("one", 1)] * 2 + [("two", 2)] * 4 + [("one", 1)] * 4 + [("two", 2)] * 2
    assert {side: len(ms) for side, ms in times.items()} == {"one": 3, "two": 3}
    assert all(ms > 0 for side in times.values() for ms in side)


def test_the_ratio_is_the_median_of_the_per_round_ratios():
    times = {"a": [1.0, 2.0, 9.0], "b": [1.0, 1.0, 1.0]}
    assert optimizer.ratio(times, "a", "b") == 2.0


def test_it_prints_the_optimizers_table_and_the_threads_table(monkeypatch, capsys):
    threads_before = torch.get_num_threads()
    monkeypatch.setattr(sys, "argv", ["bench.optimizer", "--rounds", "1", "--steps", "2"])
    try:
        optimizer.main()
    finally:
        torch.set_num_threads(threads_before)
    lines = capsys.readouterr().out.splitlines()
    for case in optimizer.CASES:
        rows = [line for line in lines if line.startswith(case)]
        assert len(rows) == 2  # one in each table
        assert all(row.rstrip().endswith("x") and len(row[len(case):].split()) == 3 for row in rows)
    assert any("1 thread" in line and "2 threads" in line for line in lines)
