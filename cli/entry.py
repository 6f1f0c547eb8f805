"""The ``zenrl`` command's entry point: quiet about a stop that comes while Python is still importing.

Importing the command line takes a moment (NumPy, Zenoh; each command imports the rest of what it
runs, torch included, in its handler, where an interrupt ends it with one line). A Ctrl-C or SIGTERM
in that moment would print a KeyboardInterrupt traceback from deep inside an import, so until the
imports are done either signal simply ends the command (nothing has been written yet, and a learner
interpreter started early sees the command gone and exits). Then Ctrl-C
is KeyboardInterrupt again, and SIGTERM is made to behave like it, until a training run installs its
own handlers (which write the checkpoint and summary).
"""
import os
import signal
import sys


def _quit_quietly(signum, _frame) -> None:
    # os._exit, not SystemExit: an exception raised inside an import can be caught there (a bare
    # except), and the stop would be lost
    print(f"zenrl: {signal.Signals(signum).name} before starting; nothing was done", file=sys.stderr, flush=True)
    spawn = sys.modules.get("zenrl.launch.spawn")
    if spawn is not None:
        spawn.kill_early()
    os._exit(128 + signum)


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def main() -> int:
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _quit_quietly)
    from zenrl.launch.spawn import start_learner_early
    start_learner_early(sys.argv[1:])  # it imports torch beside us (it writes nothing until given a run)
    from zenrl.cli.commands import main as cli_main
    from zenrl.launch.streams import outlive_readers
    from zenrl.protocol import spans
    spans.name_process("command")
    spans.moment("imports done")
    outlive_readers()  # `zenrl train | head -1` must not end the run with a BrokenPipeError
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGHUP, _interrupt)  # a closed terminal or ssh session
    code = cli_main()
    spans.write()
    # Everything is written and printed: skip the interpreter's teardown of torch and Zenoh, which
    # kept the user waiting after the result.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    sys.exit(main())
