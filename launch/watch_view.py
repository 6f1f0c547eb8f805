"""What ``zenrl watch`` shows of a run, bounded whatever anyone publishes on its metrics keys.

A run has one learner (``metrics/learner/0``) and actors with ids below MAX_ACTORS, as the learner
admits them; a message from any other source is refused and counted by reason, never shown. The live
block is at most a screenful: the learner's line first, then the actors in id order, and a summary
line for the actors it has no room for and for what was refused. Each source's line is printed at
most every ``LINE_EVERY_S`` seconds into a pipe, and a terminal is redrawn at most every
``REDRAW_EVERY_S``, so neither a flood of sources nor a flood of messages floods the output::

    view = LiveView(rows=shutil.get_terminal_size().lines, columns=shutil.get_terminal_size().columns)
    if view.admit(message):
        lines = view.block(now) if on_a_terminal else view.line(message, now)
"""
from __future__ import annotations

from collections import Counter

from zenrl.protocol import Metrics
from zenrl.protocol.keys import actor_id_of

LINE_EVERY_S = 0.5  # a source's line into a pipe, at most this often (each role publishes about once a second)
REDRAW_EVERY_S = 0.2  # a terminal's block, redrawn at most this often
REFUSED_EVERY_S = 10.0  # the count of refused messages, into a pipe, at most this often (when it grew)
FOOTER_ROWS = 2  # the block keeps this many rows for its summary lines (actors not shown, messages refused)


def source_of(message: Metrics) -> tuple[int, int] | str:
    """Where ``message`` sorts in the block, (0, 0) for the learner and (1, id) for an actor; or the
    reason it is refused."""
    if message.role == "learner":
        return (0, 0) if message.source_id == "0" else "not_the_learners_id"
    if message.role == "actor":
        actor = actor_id_of(message.source_id)
        return (1, actor) if actor is not None else "bad_actor_id"
    return "unknown_role"


class LiveView:
    """The newest line of each admitted source, the refused messages by reason, and what to print."""

    def __init__(self, rows: int, render=str, columns: int | None = None):
        """``rows`` and ``columns``: the screen's size, the block's bound (a line longer than the screen is
        cut, so it cannot wrap past the last row); ``render``: a message's line (``watch.live_line``)."""
        self.rows, self.columns, self.render = max(rows, FOOTER_ROWS + 2), columns, render
        self.latest: dict[tuple[int, int], str] = {}
        self.refused: Counter[str] = Counter()
        self.printed_at: dict[tuple[int, int], float] = {}
        self.drawn_at: float | None = None
        self.changed = False
        self.refused_told: tuple[int, float | None] = (0, None)  # the count last told, and when

    def admit(self, message: Metrics) -> bool:
        """Take ``message`` if it comes from the run's learner or an actor; otherwise count it refused."""
        source = source_of(message)
        if isinstance(source, str):
            self.refused[source] += 1
            return False
        self.latest[source] = self.render(message)
        self.changed = True
        return True

    def line(self, message: Metrics, now: float) -> list[str]:
        """For a pipe: the line of an admitted ``message``, unless its source had one within LINE_EVERY_S."""
        source = source_of(message)
        last = self.printed_at.get(source)
        if last is not None and now - last < LINE_EVERY_S:
            return []
        self.printed_at[source] = now
        return [self.latest[source]]

    def block(self, now: float) -> list[str]:
        """For a terminal: the whole block, when something changed and none was drawn within
        REDRAW_EVERY_S; otherwise nothing."""
        if not self.changed or (self.drawn_at is not None and now - self.drawn_at < REDRAW_EVERY_S):
            return []
        self.drawn_at, self.changed = now, False
        return self.screen()

    def screen(self) -> list[str]:
        """At most ``rows`` lines: the learner's and the actors' that fit, then the summary lines."""
        sources = sorted(self.latest)
        shown = sources[:self.rows - FOOTER_ROWS]
        lines = [self.latest[source] for source in shown]
        hidden = [actor for _, actor in sources[len(shown):]]
        if hidden:
            lines.append(f"... and {len(hidden)} more actors (ids {hidden[0]} to {hidden[-1]}), not shown")
        if self.refused:
            lines.append(self.refused_line())
        return [line[:self.columns] for line in lines] if self.columns else lines

    def refused_news(self, now: float) -> str | None:
        """For a pipe: the refused line, when more were refused since it was last told and that was
        REFUSED_EVERY_S ago (or never)."""
        count, told_at = self.refused_told
        total = sum(self.refused.values())
        if total == count or (told_at is not None and now - told_at < REFUSED_EVERY_S):
            return None
        self.refused_told = (total, now)
        return self.refused_line()

    def refused_line(self) -> str:
        reasons = ", ".join(f"{reason} {count}" for reason, count in sorted(self.refused.items()))
        return f"refused {sum(self.refused.values())} metrics messages from no source of this run ({reasons})"
