"""``python -m zenrl.launch.child``: a learner or an actor process of a ``processes`` run.

The supervisor starts each role as a fresh interpreter that imports only zenrl (never the caller's
``__main__``, which multiprocessing's spawn would re-import: a notebook has none to import, and a
script without a main guard would start training again). The role and its arguments arrive as one
JSON object on standard input.
"""
from __future__ import annotations

import json
import sys


def main() -> None:
    spec = json.loads(sys.stdin.readline())
    from zenrl.launch import train
    role = {"learner": train.learner_main, "actor": train.actor_main}[spec["role"]]
    role(**spec["kwargs"])


if __name__ == "__main__":
    main()
