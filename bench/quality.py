"""How well each algorithm learns Acrobot-v1 with its defaults, over several seeds.

    python bench/quality.py [--algos dqn,reinforce,ac,ppo] [--seeds 5] [--actors 1] [--mode processes]
                            [--out bench/results] [--stop-when-solved]

Each run is ``zenrl train --algo A --seed S`` with every setting at its default (processes mode: a
learner and an actor process, so one run at a time on two cores): it trains for the algorithm's
whole default budget, records when the mean of 100 training episodes first reached -100 (the wall
seconds and env steps to solve), and ends with the greedy evaluation of the trained policy over 100
episodes. ``--stop-when-solved`` stops each run at that moment instead, so the evaluation is of the
first policy that solved (quicker, and weaker). Prints one table (algorithm, seeds solved,
median wall seconds and env steps to solve, greedy evaluation mean and std as medians over seeds,
the worst seed) and writes it as table.csv and table.md, with every run's summary in runs.csv and
the learning curves of all algorithms overlaid (curves_*.png). Finished runs under OUT/runs are kept:
rerun with the same --out to finish a stopped benchmark, or give a fresh --out to measure again.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from scaling import seed_list as named_seeds  # bench/, on the path of a script run from it

from zenrl.launch.experiments import compare_settings, run_grid, write_report


def seed_list(text: str) -> list[int]:
    """'5' is seeds 0-4 (a count, where bench/scaling.py takes one seed); '5-9' and '5,6,7' name them."""
    return list(range(int(text))) if text.isdigit() else named_seeds(text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", default="dqn,reinforce,ac,ppo")
    parser.add_argument("--seeds", default="5", type=seed_list,
                        help="a count K (seeds 0..K-1), or the seeds themselves: 5-9 or 5,7,9 (choose defaults on "
                             "some, report on others)")
    parser.add_argument("--actors", type=int, default=1, help="actor processes of every run (the only setting "
                                                                "changed from the defaults)")
    parser.add_argument("--mode", default="processes", choices=("processes", "inprocess"))
    parser.add_argument("--out", default="bench/results")
    parser.add_argument("--stop-when-solved", action="store_true",
                        help="stop each run once solved instead of training its whole budget")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    settings = compare_settings(args.algos.split(","))
    if args.actors != 1:
        settings = [setting._replace(name=f"{setting.name} x{args.actors}", overrides={"actors": args.actors})
                    for setting in settings]
    runs = run_grid(settings, args.seeds, out, mode=args.mode, stop_when_solved=args.stop_when_solved)
    table = write_report(settings, runs, out)
    print()
    print(table.rename(columns={"setting": "algorithm"}).to_string(index=False, float_format=lambda x: f"{x:,.1f}"))


if __name__ == "__main__":
    main()
