"""metrics.csv checked as a whole before a resume continues it or a reader (``zenrl plot``, ``zenrl.Run``)
draws it: the header of a run's columns, and rows only of what a run writes, so that neither a resume
nor pandas meets a field it cannot take."""
from __future__ import annotations

import csv
import math
from pathlib import Path

from zenrl.algos.config import MAX_COUNT

from .run_files import RunFileError, check_regular_file

KINDS = ("episode", "update", "eval")  # MetricsLog's rows
WHOLE = ("env_steps", "updates", "weights_version")  # counts: digits, at most MAX_COUNT (env_steps: always given)
FINITE = ("wall_s", "episode_return", "episode_length", "eval_mean", "eval_std")  # finite where given
READ_BY_ALL = ("kind", "env_steps")  # the columns every reader of metrics.csv selects rows by
MOST_FIELD_CHARS = 64  # a number as a run writes it is at most about 25 characters


def check_metrics(path: Path, columns: tuple[str, ...] | None = None) -> None:
    """RunFileError naming the line, unless ``path`` (when it exists) has ``columns`` as its header (None:
    any header that names READ_BY_ALL, and each column once, as of any algorithm) and every row is one a
    run writes: a kind of KINDS, counts in WHOLE (env_steps always; digits when ``columns`` are given, as
    a resume gives them), finite numbers in FINITE where given
    (wall_s always), and numbers or nothing elsewhere, none longer than MOST_FIELD_CHARS. A crash may
    cut the last line short, which is allowed (a resume drops it)."""
    path = Path(path)
    if not path.exists():
        return
    check_regular_file(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = tuple(next(reader, ()))
            _check_header(path, header, columns)
            rows = list(reader)
    except UnicodeDecodeError:
        raise RunFileError(f"{path}: not a text file") from None
    except csv.Error as exc:  # a field beyond csv's limit, a NUL byte
        raise RunFileError(f"{path}, line {reader.line_num}: {exc}, which no run writes") from None
    for number, row in enumerate(rows, start=2):
        if len(row) != len(header):
            if number == len(rows) + 1:
                continue  # a last line cut short by a crash: dropped on resume
            raise RunFileError(f"{path}, line {number}: {len(row)} fields, the header has {len(header)}")
        for name, value in zip(header, row):
            problem = _field_problem(name, value, whole=columns is not None)
            if problem:
                raise RunFileError(f"{path}, line {number}: {name} is {value[:20]!r}, {problem}")


def read_metrics(path: Path):
    """metrics.csv as a pandas DataFrame, checked first (``check_metrics``): RunFileError names the file."""
    import pandas as pd  # only readers draw or tabulate metrics; a run's processes never need pandas
    check_metrics(path)  # only what a run writes reaches pandas
    try:
        return pd.read_csv(path)
    except (ValueError, UnicodeDecodeError) as exc:  # pandas' ParserError is a ValueError
        raise RunFileError(f"{path}: not a metrics file pandas can read ({' '.join(str(exc).split())[:200]})") \
            from None


def _check_header(path: Path, header: tuple[str, ...], columns: tuple[str, ...] | None) -> None:
    if columns is not None and header != tuple(columns):
        raise RunFileError(f"{path}: its columns are not the ones this run logs; is it another algorithm's?")
    if not set(READ_BY_ALL) <= set(header) or len(set(header)) != len(header):
        raise RunFileError(f"{path}: its header is not a run's (it names {' and '.join(READ_BY_ALL)}, and each "
                           "column once)")


def _field_problem(name: str, value: str, whole: bool) -> str | None:
    """What is wrong with ``value`` in column ``name``, if anything. ``whole``: counts are digits (a resume
    converts them with int()); else any number in the counts' range (pandas writes 500.0), for readers."""
    if len(value) > MOST_FIELD_CHARS:
        return f"{len(value)} characters long, more than a number a run writes"
    if name == "kind":
        return None if value in KINDS else f"not one of {', '.join(KINDS)}"
    if name in WHOLE and whole and (value or name == "env_steps"):
        if not (value.isascii() and value.isdigit() and int(value) <= MAX_COUNT):
            return f"not a count (a whole number in [0, {MAX_COUNT:.0e}])"
        return None
    if not value and name not in ("wall_s", "env_steps"):
        return None
    try:
        number = float(value)
    except ValueError:
        return "not a number"
    if name in FINITE and not math.isfinite(number):
        return "not a finite number"
    if name in WHOLE and not 0 <= number <= MAX_COUNT:
        return f"not a count (a number in [0, {MAX_COUNT:.0e}])"
    return None
