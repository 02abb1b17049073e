"""Option parsing shared by the scripts in this folder."""

from __future__ import annotations

import importlib
import json
from collections.abc import Mapping, Sequence
from typing import Any


def config_overrides(
    items: Sequence[str],
    option: str,
    reserved: Mapping[str, str],
    error: type[Exception],
) -> dict[str, Any]:
    """``KEY=VALUE`` items as config overrides, each value parsed as JSON when it parses.

    ``reserved`` maps keys that have an option of their own to that option; giving one, or an
    item without ``=``, raises ``error`` with a one-line message naming ``option``.
    """
    overrides: dict[str, Any] = {}
    for item in items:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise error(f"{option} {item!r}: expected KEY=VALUE")
        if key in reserved:
            raise error(f"{option} {key}: use {reserved[key]} for it")
        try:
            overrides[key] = json.loads(text)
        except json.JSONDecodeError:
            overrides[key] = text
    return overrides


#: The pip name of each module the scripts may need, where it differs from the import name.
DISTRIBUTIONS = {
    "PIL": "Pillow",
    "imageio_ffmpeg": "imageio-ffmpeg",
    "stable_baselines3": "stable-baselines3",
    "ray.rllib.algorithms.ppo": "ray[rllib]",
}


def require(needs: Sequence[tuple[str, str, str]], error: type[Exception]) -> None:
    """Import every module of ``needs`` up front, before a script does any work.

    ``needs``: ``(module, what it is for, what installs it)``; the last is an extra of this
    package in brackets (``"[experiments]"``) or a pip requirement (``"ray[rllib]"``).
    Raises ``error`` with one line naming every module that does not import, what it is for,
    and the ``pip install`` command that installs them all (the extras merged: ``pip install
    "coopsearch-env[experiments,ray]"``).
    """
    problems: list[str] = []
    extras: list[str] = []
    others: list[str] = []
    for module, purpose, source in needs:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            name = DISTRIBUTIONS.get(module, module)
            found = exc.name
            if found is not None and (module == found or module.startswith(found + ".")):
                problems.append(f"{name} ({purpose}) is not installed")
            else:  # installed, but one of its own imports fails
                reason = " ".join(str(exc).split())
                problems.append(f"{name} ({purpose}) fails to import ({reason})")
            extra = source.startswith("[") and source.endswith("]")
            group, item = (extras, source[1:-1]) if extra else (others, source)
            if item not in group:
                group.append(item)
    if problems:
        packages = [f"coopsearch-env[{','.join(extras)}]"] if extras else []
        command = "pip install " + " ".join(f'"{p}"' for p in [*packages, *others])
        raise error(f"{'; '.join(problems)}: {command}")
