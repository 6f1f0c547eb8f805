"""What a user is told to do next with a run that ended short of what it should have written: the
command a resume would take, as ``zenrl train --resume`` would answer it (launch/resume.py)."""
from __future__ import annotations

import json
from pathlib import Path

from .run_files import CHECKPOINT


def resume_advice(run_dir: Path, checkpoint_env_steps: int | None = None) -> str:
    """What to do with ``run_dir``: nothing to resume without a checkpoint; a run whose summary.json says
    it finished (not stopped by a signal) takes a resume only with ``--steps`` above its checkpoint's
    env steps (``checkpoint_env_steps``, when the caller knows them); any other continues as it is."""
    run_dir = Path(run_dir)
    if not (run_dir / CHECKPOINT).exists():
        return f"there is no {CHECKPOINT} in {run_dir}, so there is nothing to resume"
    if _finished(run_dir):
        above = f"{checkpoint_env_steps:,}" if checkpoint_env_steps is not None else "its checkpoint's env steps"
        return (f"the run is finished: zenrl train --resume {run_dir} --steps N, with N above {above}, trains on "
                f"from its {CHECKPOINT}")
    return f"continue with zenrl train --resume {run_dir}"


def _finished(run_dir: Path) -> bool:
    """Whether summary.json says the run finished, as a resume reads it (stopped_by is null)."""
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(summary, dict) and summary.get("stopped_by") is None
