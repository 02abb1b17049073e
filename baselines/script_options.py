"""Option parsing shared by the scripts in this folder."""

from __future__ import annotations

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
