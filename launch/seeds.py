"""The seeds of a grid of runs, as a command line gives them: ``parse_seeds`` reads a count or the seeds
themselves, for ``zenrl compare --seeds`` and ``zenrl sweep --seeds`` and for the scripts in bench/.

    parse_seeds("20")        # a count: seeds 0..19
    parse_seeds("5-9")       # a range, both ends in: 5, 6, 7, 8, 9
    parse_seeds("5,7,9")     # a list
    parse_seeds("0-4,10")    # ranges and seeds mixed: 0, 1, 2, 3, 4, 10
    parse_seeds("3-3")       # one seed, 3 (a lone "3" is a count)

A seed is a whole number >= 0, written in digits. No seeds, a reversed range and a seed named twice are
refused with ``argparse.ArgumentTypeError``, whose message argparse shows as it is when this is an
argument's ``type``.
"""
from __future__ import annotations

import re
from argparse import ArgumentTypeError
from collections import Counter

SEEDS_HELP = "a count K (seeds 0..K-1), or the seeds themselves: 5-9, 5,7,9 or 0-4,10"
_PART = re.compile(r"([0-9]+)(?:-([0-9]+))?")


def parse_seeds(text: str) -> list[int]:
    """The seeds ``text`` gives, in its order: a count K is seeds 0..K-1; otherwise comma-separated seeds
    and ranges FIRST-LAST (both ends in)."""
    text = text.strip()
    if text.isascii() and text.isdigit():
        if int(text) < 1:
            raise ArgumentTypeError(f"{text!r}: a count of seeds is at least 1")
        return list(range(int(text)))
    seeds: list[int] = []
    for part in text.split(","):
        match = _PART.fullmatch(part.strip())
        if match is None:
            raise ArgumentTypeError(f"{text!r}: give a count (20), a range (5-9), a list (5,7,9) or a mix (0-4,10); "
                                    "a seed is a whole number >= 0")
        first, last = int(match[1]), int(match[2] if match[2] is not None else match[1])
        if last < first:
            raise ArgumentTypeError(f"{text!r}: the range {part.strip()} runs backwards; write {last}-{first}")
        seeds += range(first, last + 1)
    if repeated := sorted(seed for seed, times in Counter(seeds).items() if times > 1):
        raise ArgumentTypeError(f"{text!r}: seed {', '.join(map(str, repeated))} named more than once")
    return seeds
