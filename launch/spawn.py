"""Starting a role's interpreter (``zenrl.launch.child``, never importing from the current directory), and
starting the learner's early.

A learner's interpreter spends seconds importing torch before it can listen for actors; the ``zenrl
train`` command that supervises it needs no torch, but its own imports and the checks of the run
directory take a moment too. So the command starts the learner's interpreter first of all, before its
own imports (``start_learner_early``): the two work side by side, on two cores, and the learner is
handed its role once the run is set up. A command that never starts a learner (a bad flag, ``--mode
inprocess`` from a ``--config`` file) just exits, which closes the interpreter's standard input: it
sees the end before any role and exits without a word, having written nothing.

Only the standard library here: this runs before the command has imported anything else.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from .handover import CHANNEL_ENV, open_channel

_early: dict[str, subprocess.Popen] = {}

# The span recorder's variables (protocol/spans.py: ENV, LAUNCHED_ENV), spelt out here, where importing
# zenrl.protocol would import NumPy before the learner's interpreter is started
SPANS_ENV, SPANS_LAUNCHED_ENV = "ZENRL_SPANS", "ZENRL_SPANS_LAUNCHED"

# How a child starts: ``python -c`` with this, not ``python -m zenrl.launch.child``. ``-m`` puts the
# current directory first on sys.path, so a student's msgpack.py, gym.py or torch.py there would be
# imported in place of the real one. ``-c`` puts '' (the current directory) there too, but only after
# start-up and before its code runs, so the code drops it before it imports anything. Not ``-P`` (Python
# 3.11+ only) and not ``-I``, which would also drop PYTHONPATH, the user's site-packages and every
# PYTHON* setting the user made; this keeps them all and takes away only the current directory.
# The module comes as the first argument, so the command line still names it (ps, pgrep).
CHILD_BOOT = ("import sys; sys.path[:] = [p for p in sys.path if p]; import runpy; "
              "runpy.run_module(sys.argv.pop(1), run_name='__main__', alter_sys=True)")


def start_interpreter(warm_role: str = "") -> subprocess.Popen:
    """A child interpreter that waits on its standard input for its role. ``warm_role``: import what that
    role needs meanwhile.

    Its own session: a terminal's Ctrl-C reaches only the supervisor, which relays one signal, so a second
    Ctrl-C cannot interrupt the learner's final save. SIGINT and SIGTERM are ignored until the child has
    its handlers (ignored signals stay ignored across exec), so a stop in the first second prints no
    KeyboardInterrupt traceback. It sees the same ``sys.path`` as this process, and not the current
    directory unless this process has it (``CHILD_BOOT``)."""
    parent, child = open_channel()  # for the run directory's lock (handover.py)
    env = {**child_environment(), "ZENRL_TTY": "1" if isatty(sys.stdout) else "", CHANNEL_ENV: str(child.fileno())}
    warm = ["--warm", warm_role] if warm_role else []
    try:
        popen = subprocess.Popen([sys.executable, "-c", CHILD_BOOT, "zenrl.launch.child", *warm],
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                                 start_new_session=True, preexec_fn=_ignore_stop_signals, pass_fds=(child.fileno(),))
    except BaseException:
        parent.close()
        raise
    finally:
        child.close()
    popen.lock_channel = parent
    return popen


def child_environment() -> dict[str, str]:
    """The environment of a zenrl interpreter this process starts: this one's, with its ``sys.path``; in a
    profiled run, with the moment it is launched (built just before it is)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    if env.get(SPANS_ENV):
        env[SPANS_LAUNCHED_ENV] = repr(time.time())
    return env


def start_learner_early(argv: list[str]) -> None:
    """For ``zenrl train`` in processes mode (the default), start the learner's interpreter now."""
    asks_inprocess = any(a in ("--mode=inprocess", "inprocess") for a in argv)
    if argv[:1] == ["train"] and not asks_inprocess and not {"-h", "--help"} & set(argv):
        _early["learner"] = start_interpreter(warm_role="learner")


def take_early(role: str) -> subprocess.Popen | None:
    """The interpreter started early for ``role``, if there is one and it is still waiting."""
    popen = _early.pop(role, None)
    return popen if popen is not None and popen.poll() is None else None


def kill_early() -> None:
    """End the interpreters started early at once: the command is stopping before it had a run, and an
    interpreter still importing torch would read the end of its input only seconds later."""
    for popen in _early.values():
        popen.kill()
        popen.lock_channel.close()
    _early.clear()


def release_early() -> None:
    """Let go of an interpreter started early that the run turned out not to need (``--mode inprocess``
    from a ``--config`` file): its input ends, and it exits instead of idling beside the run."""
    for popen in _early.values():
        popen.stdin.close()
        popen.lock_channel.close()
    _early.clear()


def _ignore_stop_signals() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def isatty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False
