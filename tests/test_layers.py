"""The import layers of pyproject.toml (docs/architecture.md): kept by the code as it is, and
broken, with the offending import named, by a deliberately added upward import."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or shutil.which("lint-imports")


def _lint(tree: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    return subprocess.run([LINT, "--config", str(tree / "pyproject.toml")], cwd=tree, env=env, capture_output=True,
                          text=True)


@pytest.fixture
def tree(tmp_path):
    """A copy of the packages, as import-linter sees them (bitelab_data is the data folder)."""
    for package in ("study", "analysis", "controller", "sim"):
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "data", tmp_path / "bitelab_data", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


@pytest.mark.skipif(LINT is None, reason="import-linter is not installed")
@pytest.mark.slow
@pytest.mark.parametrize("module, upward", [
    ("study/log/reader.py", "import study.trial.runner"),  # the log format may not know who runs trials
    ("sim/world.py", "import controller.config"),  # the world and the controller are independent
    ("study/trial/robot.py", "import study.trial.closed_loop"),  # inside a room: the robot under its loop
    ("analysis/tables.py", "import study.cli"),  # the CLI is the composition root
])
def test_an_upward_import_breaks_the_layers(tree, module, upward):
    assert _lint(tree).returncode == 0
    path = tree / module
    path.write_text(path.read_text() + f"\n{upward}  # noqa\n")
    result = _lint(tree)
    assert result.returncode != 0 and "BROKEN" in result.stdout, result.stdout
    imported = upward.split()[1]
    assert imported in result.stdout, result.stdout


def test_the_kernel_cache_key_changes_with_any_module_whose_constants_a_kernel_freezes(tree):
    """numba keys a cached kernel on its own file; bitelab_data.jit keys the cache folder on every
    source the kernel modules import, so a changed log column width (frozen into the tick's row
    writer) compiles afresh instead of running the old offsets; a CLI edit keeps the cache."""
    from bitelab_data.jit import kernel_sources_sha256

    (tree / "data").symlink_to(tree / "bitelab_data")
    before = kernel_sources_sha256(tree)
    schema = tree / "study" / "log" / "schema.py"
    schema.write_text(schema.read_text().replace('("kP", "float", 3,', '("kP", "float", 6,'))
    assert kernel_sources_sha256(tree) != before
    refresh = tree / "controller" / "feeding_controller.py"
    changed = kernel_sources_sha256(tree)
    refresh.write_text(refresh.read_text() + "\n# an edit\n")
    assert kernel_sources_sha256(tree) != changed
    changed = kernel_sources_sha256(tree)
    cli = tree / "study" / "cli" / "common.py"
    cli.write_text(cli.read_text() + "\n# an edit\n")
    assert kernel_sources_sha256(tree) == changed


def test_every_module_with_kernels_is_one_the_cache_key_starts_from():
    """A kernel module left out of KERNEL_MODULES would leave its imports out of the cache key."""
    from bitelab_data.jit import KERNEL_MODULES

    root = Path(__file__).resolve().parent.parent
    with_kernels = {".".join(path.relative_to(root).with_suffix("").parts)
                    for package in ("sim", "controller", "study", "analysis") for path in (root / package).rglob("*.py")
                    if "from bitelab_data.jit import JIT" in path.read_text()}
    assert with_kernels and with_kernels == set(KERNEL_MODULES)
