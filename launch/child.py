"""``zenrl.launch.child``: a learner or an actor process of a ``processes`` run.

The supervisor starts each role as a fresh interpreter that imports only zenrl (never the caller's
``__main__``, which multiprocessing's spawn would re-import: a notebook has none to import, and a
script without a main guard would start training again). The role and its arguments arrive as one
JSON object on standard input; with ``--warm ROLE`` the interpreter imports what ROLE needs before it
reads them.
"""
import signal

# First of all, before the imports that take a second or two: a stop signal from now on is noted,
# never a KeyboardInterrupt traceback (the supervisor started this process with both ignored).
_received: list[str] = []
for _sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(_sig, lambda signum, _frame: _received.append(signal.Signals(signum).name))

import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402


def main() -> None:
    from zenrl.launch.streams import outlive_readers
    outlive_readers()
    if "--warm" in sys.argv:  # started before the run was set up (launch/spawn.py): import while waiting
        from zenrl.launch import roles  # noqa: F401  (torch, Zenoh, the actor and the learner)
    from zenrl.protocol import spans
    spans.moment("imports done")
    line = sys.stdin.readline()
    if not line:  # the command ended without a run for this interpreter
        os._exit(0)
    spec = json.loads(line)
    spans.name_process(f"{spec['role']}-{spec['kwargs'].get('actor_id', 0)}")  # learner-0, actor-0, actor-1 ...
    from zenrl.actors.envs import register_passed_envs
    register_passed_envs()  # an env id the caller registered in its own process (a notebook's, say)
    from zenrl.launch.roles import actor_main, learner_main
    from zenrl.launch.signals import StopRequested
    kwargs = spec["kwargs"]
    if kwargs.pop("lock", False):  # the supervisor shares the run directory's lock: held from here on
        from pathlib import Path

        from zenrl.launch.handover import receive_lock
        from zenrl.launch.runlock import LOCK_FILE
        try:
            kwargs["lock"] = receive_lock(Path(kwargs["config"]["run_dir"]) / LOCK_FILE)
        except (RuntimeError, OSError) as exc:  # no lock, no file written: this process does nothing
            print(f"zenrl learner: error: {exc}", file=sys.stderr, flush=True)
            os._exit(2)
    stop = StopRequested(kwargs.get("supervisor_pid"), received=tuple(_received))
    threading.Thread(target=_read_stop_requests, args=(stop,), daemon=True, name="stop-requests").start()
    from zenrl.launch.errors import FILES_NOT_WRITTEN
    from zenrl.learner.run_files import RunFilesNotWritten
    role = {"learner": learner_main, "actor": actor_main}[spec["role"]]
    spans.moment("role started")
    try:
        role(**kwargs, stop=stop)
    except RunFilesNotWritten as exc:  # a full disk or a read-only run directory: one line, no traceback
        print(f"zenrl learner: error: {exc}", file=sys.stderr, flush=True)
        os._exit(FILES_NOT_WRITTEN)
    # The role has closed its session and written its files. An interpreter's own exit, tearing down
    # torch and Zenoh's threads, took another 0.7 s that the user waited through for the result.
    spans.write()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _read_stop_requests(stop) -> None:
    """Each line the supervisor writes is a stop request (the name of the signal it got); the end of
    standard input means the supervisor is gone, even if it was killed with SIGKILL."""
    for line in sys.stdin:
        stop.signals.append(line.strip() or "stop requested")
    stop.gone = True


if __name__ == "__main__":
    main()
