"""zenrl installs as one import package, ``zenrl``, and nothing else."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent


def test_version_flag_prints_the_installed_version():
    from importlib.metadata import version
    result = subprocess.run([str(BIN / "zenrl"), "--version"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0
    assert result.stdout.strip() == f"zenrl {version('zenrl')}"
