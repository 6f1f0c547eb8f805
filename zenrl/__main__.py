"""``python -m zenrl``: the same as the ``zenrl`` command."""
import sys

from zenrl.launch.cli import main

sys.exit(main())
