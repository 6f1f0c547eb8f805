"""``python -m zenrl.cli``: the same as the ``zenrl`` command, with the current directory dropped from
sys.path first, as ``python -m zenrl`` does (zenrl/__main__.py says why)."""
import os
import sys

if not getattr(sys.flags, "safe_path", False) and sys.path and sys.path[0] in ("", os.getcwd()):
    del sys.path[0]

from zenrl.cli.entry import main  # noqa: E402

sys.exit(main())
