"""``python -m zenrl``: the same as the ``zenrl`` command.

``-m`` puts the current directory first on sys.path, where a student's own torch.py, gym.py or
msgpack.py would be imported in place of the real module, by this command and by the learner and
actors it starts (they take its sys.path). The ``zenrl`` command has no such entry, so this drops it
before importing anything else; only the package itself has been imported from the path by then.
"""
import os
import sys

if not getattr(sys.flags, "safe_path", False) and sys.path and sys.path[0] in ("", os.getcwd()):
    del sys.path[0]

from zenrl.cli.entry import main  # noqa: E402

sys.exit(main())
