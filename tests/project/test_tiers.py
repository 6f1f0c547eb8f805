"""The test tiers: every test file is wholly fast or wholly slow (``test_*_slow.py``), and a root-only test
skips on a laptop, saying what went unchecked, and fails where CI requires it (ZENRL_REQUIRE_ROOT_TESTS=1)."""
from __future__ import annotations

import ast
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


def off_tier_tests(path: Path) -> list[str]:
    """The tests of ``path`` whose tier is not the one its name says (slow in a ``test_*_slow.py`` file, fast
    in any other), and any slow mark the check cannot place: it reads a test as slow by its
    ``@pytest.mark.slow`` or the module's ``pytestmark``, which is how this suite marks them."""
    tree = ast.parse(path.read_text())
    slow_named = path.stem.endswith("_slow")

    def says_slow(node) -> bool:
        return any(ast.unparse(mark) == "pytest.mark.slow" for mark in node.decorator_list)
    module_marks = [node.value for node in tree.body if isinstance(node, ast.Assign)
                    and any(isinstance(target, ast.Name) and target.id == "pytestmark" for target in node.targets)]
    module_slow = any(ast.unparse(mark) == "pytest.mark.slow" for value in module_marks
                      for mark in (value.elts if isinstance(value, (ast.List, ast.Tuple)) else [value]))
    tests = [node for node in tree.body if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
             and node.name.startswith("test_")]
    off = [f"{node.name} is {'fast' if slow_named else 'slow'}" for node in tests
           if (module_slow or says_slow(node)) != slow_named]
    placed = sum(says_slow(node) for node in tests) + module_slow
    marks = sum(ast.unparse(node) == "pytest.mark.slow" for node in ast.walk(tree) if isinstance(node, ast.Attribute))
    if marks != placed:
        off.append("a slow mark not on a test function or in pytestmark: mark a whole test, in a _slow file")
    return off


def test_every_test_file_is_of_one_tier_and_its_name_says_which():
    files = sorted((REPO / "tests").rglob("test_*.py"))
    assert len(files) > 60  # the walk sees the subject folders
    off = {str(path.relative_to(REPO)): wrong for path in files if (wrong := off_tier_tests(path))}
    assert not off, off


@pytest.mark.parametrize("name, source, expected", [
    ("test_mixed.py", "import pytest\n\ndef test_a():\n    pass\n\n@pytest.mark.slow\ndef test_b():\n    pass\n",
     ["test_b is slow"]),
    ("test_mixed_slow.py", "import pytest\n\ndef test_a():\n    pass\n\n@pytest.mark.slow\ndef test_b():\n    pass\n",
     ["test_a is fast"]),
    ("test_whole_slow.py", "import pytest\npytestmark = [pytest.mark.slow]\n\ndef test_a():\n    pass\n", []),
    ("test_param.py", "import pytest\n\n@pytest.mark.parametrize('x', [pytest.param(1, marks=pytest.mark.slow)])\n"
                      "def test_a(x):\n    pass\n", ["a slow mark not on a test function or in pytestmark: mark a "
                                                   "whole test, in a _slow file"]),
])
def test_the_tier_check_finds_a_file_that_mixes_tiers_or_whose_name_says_the_other(tmp_path, name, source,
                                                                                   expected):
    (tmp_path / name).write_text(source)
    assert off_tier_tests(tmp_path / name) == expected
