"""The learner's progress line: steps, ETA, rate, returns, headline metrics, actors. Rewritten in place
(``\r``) on a terminal, one line each time into a pipe or a file, and not printed at all where the
caller shows the progress as a bar of its own (a notebook's: ``ZENRL_PROGRESS_BAR``)."""
from __future__ import annotations

import os
import sys

import numpy as np

from zenrl.algos import TrainConfig

from .roster import Roster
from .stats import RunStats

# Set (to "1") by a caller that shows the run's progress itself, as a notebook's progress bar fed by the
# run's metrics: this process, and the children a processes-mode run starts with its environment, then
# print no progress lines.
BAR_ENV = "ZENRL_PROGRESS_BAR"


def line_style() -> str:
    """How progress lines show here: "bar" (not at all: a bar elsewhere shows them), "redraw" (one line
    rewritten in place: a terminal, or a supervisor that passes the output on to one, ZENRL_TTY) or
    "lines" (a line each time: a pipe, a file, a notebook without a bar)."""
    if os.environ.get(BAR_ENV):
        return "bar"
    return "redraw" if sys.stdout.isatty() or os.environ.get("ZENRL_TTY") else "lines"


class ProgressLine:
    """Every ``--progress-every`` seconds one line, rewritten in place on a terminal::

        line = ProgressLine(cfg, algorithm.headline_metrics, stats, roster)   # after a resume's restore
        if line.due(now):
            line.print(now)
        line.end()                                                            # as the run ends
    """

    def __init__(self, cfg: TrainConfig, headline_metrics, stats: RunStats, roster: Roster):
        """``due`` and ``print`` are given the time on the clock of ``stats`` (the learner loop's)."""
        self.cfg, self.headline_metrics, self.stats, self.roster = cfg, headline_metrics, stats, roster
        # This session's rate and ETA count from here (a resumed run starts with its old counters)
        now = stats.clock()
        self._steps_at_start, self._session_start = stats.env_steps, now
        self._steps_at_last_line, self._last_line_at = stats.env_steps, now

    def due(self, now: float) -> bool:
        return bool(self.cfg.progress_every) and now - self._last_line_at >= self.cfg.progress_every

    def print(self, now: float) -> None:
        stats = self.stats
        rate = (stats.env_steps - self._steps_at_last_line) / max(now - self._last_line_at, 1e-9)
        self._steps_at_last_line, self._last_line_at = stats.env_steps, now
        recent = f"{np.mean(stats.recent_returns):7.1f}" if stats.recent_returns else "    n/a"
        m = stats.last_update_metrics
        eta = f"ETA (budget) {self.eta(now)}" if self.cfg.stop_when_solved else f"ETA {self.eta(now)}"
        fields = [f"[{self.cfg.algo}] {stats.env_steps:>9,d} / {self.cfg.steps:,} steps "
                  f"{100 * stats.env_steps / self.cfg.steps:5.1f}%", eta, f"{rate:>8,.0f} steps/s",
                  f"return(100) {recent}"]
        if stats.last_eval is not None:
            fields.append(f"greedy {stats.last_eval:.1f}")
        fields += [f"{label} {m[name]:.3f}" for name, label in self.headline_metrics if name in m]
        lag = f"{np.mean(stats.lags):.2f}" if stats.lags else "n/a"
        fields += [f"weights v{stats.version}", f"lag {lag}", f"actors {len(self.roster.actors_alive)}"]
        line = " | ".join(fields)
        if silent := self.roster.silent_actors():
            line += f" ({len(silent)} silent: {', '.join(silent)})"
        style = line_style()
        if style == "redraw":
            print("\r" + line, end="", flush=True)
        elif style == "lines":
            print(line, flush=True)

    def eta(self, now: float) -> str:
        """Time left to the budget at this session's mean rate; with ``--stop-when-solved`` the line says it is
        the budget's, since a solve ends the run sooner."""
        done = self.stats.env_steps - self._steps_at_start
        if done <= 0:
            return "  --:--"
        left_s = (self.cfg.steps - self.stats.env_steps) / (done / max(now - self._session_start, 1e-9))
        minutes, seconds = divmod(int(max(left_s, 0)), 60)
        return f"{minutes // 60}:{minutes % 60:02d}:{seconds:02d}" if minutes >= 60 else f"{minutes:3d}:{seconds:02d}"

    def end(self) -> None:
        """End the line the terminal shows, so that what is printed next starts on a line of its own."""
        if self.cfg.progress_every and sys.stdout.isatty() and line_style() == "redraw":
            print()
