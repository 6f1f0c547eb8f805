"""``python -m zenrl``: the same as the ``zenrl`` command."""
import sys

from zenrl.launch.entry import main

sys.exit(main())
