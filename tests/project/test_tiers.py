"""The test tiers: a root-only test skips on a laptop, saying what went unchecked, and fails where CI
requires it (ZENRL_REQUIRE_ROOT_TESTS=1)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
ROOT_ONLY = '''
import pytest

@pytest.mark.root(checks="that namespaces work")
def test_needs_namespaces():
    assert False, "ran"
'''


@pytest.fixture
def shared_dir():
    """A directory an ordinary user can use (pytest's tmp_path lies under a directory only root enters)."""
    path = Path(tempfile.mkdtemp(prefix="zenrl-tiers-"))
    path.chmod(0o777)
    yield path
    shutil.rmtree(path, ignore_errors=True)


def run_as_ordinary_user(tmp_path: Path, require: bool) -> subprocess.CompletedProcess:
    """pytest, with this suite's conftest as a plugin, on a root-only test, as a user who is not root."""
    test_file = tmp_path / "test_root_only.py"
    test_file.write_text(ROOT_ONLY)
    drop = []
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("running as root without setpriv, so no ordinary user to run as")
        drop = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"]
    env = {"PATH": os.environ.get("PATH", ""), "HOME": str(tmp_path), "PYTHONPATH": str(REPO),
           **({"ZENRL_REQUIRE_ROOT_TESTS": "1"} if require else {})}
    return subprocess.run([*drop, sys.executable, "-m", "pytest", "-p", "tests.conftest", "-p", "no:cacheprovider",
                           "-rs", "-q", "--rootdir", str(tmp_path), "-c", os.devnull, str(test_file)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=120)


def test_a_root_test_skips_without_root_and_says_what_went_unchecked(shared_dir):
    result = run_as_ordinary_user(shared_dir, require=False)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "1 skipped" in result.stdout and "unchecked: that namespaces work" in result.stdout, result.stdout


def test_a_root_test_fails_without_root_when_ci_requires_it(shared_dir):
    result = run_as_ordinary_user(shared_dir, require=True)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "ZENRL_REQUIRE_ROOT_TESTS=1, but this machine cannot build network namespaces" in result.stdout
    assert "AssertionError: ran" not in result.stdout  # failed before its body ran
