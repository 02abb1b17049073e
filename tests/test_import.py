"""Importing the package: a source folder without the compiled core (the repository checkout
shadowing the installed package) fails with a message that says what to do."""

from __future__ import annotations

import re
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
    # it names the installed package that the folder shadows, and both ways out
    assert f"instead of the installed package in {PACKAGE}:" in last
    assert f"Run Python from another folder (`cd` out of {tmp_path})" in last
    assert f"`pip install -e .` in {tmp_path}" in last
    assert "circular import" not in last


def test_a_source_folder_without_an_installed_package_says_how_to_install(
    tmp_path: Path,
) -> None:
    source_copy(tmp_path)
    # -S: without site-packages (and the .pth of an editable install) nothing is installed
    result = subprocess.run(
        [sys.executable, "-S", "-c", "import coopsearch_env"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode != 0
    last = result.stderr.strip().splitlines()[-1]
    assert "without the compiled core" in last
    assert "no installed coopsearch-env was found" in last
    assert f"Install the checkout with `pip install -e .` in {tmp_path}" in last


def readme_usage() -> tuple[str, str]:
    """The README's Usage section: its text before the example, and the example."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    match = re.search(r"^## Usage\n(.*?)^```python\n(.*?)^```", text, re.M | re.S)
    assert match, "the README has no Usage example"
    return match.group(1), match.group(2)


def test_the_readme_usage_example_in_a_checkout_says_what_to_do(tmp_path: Path) -> None:
    """Pasted into Python in a checkout installed without -e (where the README's two commands
    leave a user), the example stops at its import with the message above; the README says so
    beside it, with the same two ways out."""
    before, example = readme_usage()
    source_copy(tmp_path)
    result = subprocess.run(
        [sys.executable, "-c", example],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode != 0
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError: coopsearch_env was imported from"), last
    assert "`cd` out of" in last and "`pip install -e .`" in last
    said = " ".join(before.split())
    assert "ImportError" in said and "`cd` elsewhere" in said, said
    assert "`pip install -e .`" in said, said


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
