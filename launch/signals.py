"""How a role hears that it should stop: the first SIGTERM, SIGINT or SIGHUP asks for a clean stop
(checkpoint and summary written), a third forces the way out, and a role whose supervisor is gone
stops on its own. Every role, in-process or in its own process, polls a ``StopRequested``.
"""
from __future__ import annotations

import os
import signal
import sys
import threading

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)  # SIGHUP: the terminal or ssh session closed
STOP_SIGNAL_NAMES = tuple(sig.name for sig in STOP_SIGNALS)  # as a summary's stopped_by names them


class StopRequested:
    """Becomes true on the first SIGTERM, SIGINT or SIGHUP, or when the supervising process is gone.

    The first signal asks for a clean stop: the run writes its checkpoint and summary. A second one
    does not interrupt that (it only says what is going on); a third raises KeyboardInterrupt, to force
    the way out. Handlers are installed only from the main thread, and ``restore`` puts the previous
    ones back (an in-process run in a notebook leaves the kernel's own)."""

    FORCE_AT = 3

    def __init__(self, supervisor_pid: int | None = None, received: tuple[str, ...] = ()):
        self.supervisor_pid = supervisor_pid
        self.signals: list[str] = list(received)
        self.gone = False
        self.previous = {}
        if threading.current_thread() is threading.main_thread():
            self.previous = {sig: signal.signal(sig, self._on_signal) for sig in STOP_SIGNALS}

    def _on_signal(self, signum, _frame) -> None:
        self.signals.append(signal.Signals(signum).name)
        if len(self.signals) >= self.FORCE_AT:
            raise KeyboardInterrupt(f"{self.FORCE_AT} signals")
        if len(self.signals) == self.FORCE_AT - 1:
            print(f"\nzenrl: {self.signals[-1]} again: still writing the checkpoint and summary; one more "
                  "abandons them", file=sys.stderr, flush=True)

    @property
    def signal(self) -> str | None:
        if self.signals:
            return self.signals[0]
        return "supervisor gone" if self.gone else None

    def restore(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        self.previous = {}

    def __bool__(self) -> bool:
        if self.supervisor_pid is not None and os.getppid() != self.supervisor_pid:
            self.gone = True
        return self.signal is not None
