"""Importing the package: a source folder without the compiled core (the repository checkout
shadowing the installed package) fails with a message that says what to do."""

from __future__ import annotations

import shutil
import subprocess
import sys
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path

import pytest

import coopsearch_env

PACKAGE = Path(coopsearch_env.__file__).resolve().parent


def source_copy(root: Path) -> Path:
    """The package's Python sources (not its compiled core) in ``root/coopsearch_env``, as in
    a fresh checkout."""
    target = root / "coopsearch_env"
    target.mkdir()
    for source in PACKAGE.glob("*.py"):
        shutil.copy(source, target / source.name)
    return target


def import_in(folder: Path) -> subprocess.CompletedProcess[str]:
    """``python -c "import coopsearch_env"`` run in ``folder``: the current folder comes first
    on ``sys.path``, so a ``coopsearch_env`` folder there shadows the installed package."""
    return subprocess.run(
        [sys.executable, "-c", "import coopsearch_env; print(coopsearch_env.__file__)"],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_a_source_folder_without_the_core_says_what_to_do(tmp_path: Path) -> None:
    source_copy(tmp_path)
    result = import_in(tmp_path)
    assert result.returncode != 0
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError: coopsearch_env was imported from")
    assert str(tmp_path / "coopsearch_env") in last
    assert "without the compiled core" in last
    assert "Run Python from another folder" in last
    assert "`pip install -e .`" in last
    assert "circular import" not in last


def test_a_core_that_fails_to_load_is_named(tmp_path: Path) -> None:
    target = source_copy(tmp_path)
    broken = target / f"_core{EXTENSION_SUFFIXES[0]}"
    broken.write_bytes(b"not a shared object")
    result = import_in(tmp_path)
    assert result.returncode != 0
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError: coopsearch_env's compiled core")
    assert str(broken) in last and "failed to load" in last and "rebuild" in last


def test_the_package_imports_from_another_folder(tmp_path: Path) -> None:
    result = import_in(tmp_path)
    assert result.returncode == 0, result.stderr
    assert Path(result.stdout.strip()).resolve() == Path(coopsearch_env.__file__).resolve()


@pytest.mark.skipif(
    not any((PACKAGE / f"_core{s}").exists() for s in EXTENSION_SUFFIXES),
    reason="the installed package keeps its core elsewhere",
)
def test_the_installed_package_has_its_core_beside_the_sources() -> None:
    """What an editable install (``pip install -e .``) and a wheel both provide."""
    assert Path(coopsearch_env._core.__file__).resolve().parent == PACKAGE
