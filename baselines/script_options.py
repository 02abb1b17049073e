"""Option parsing and progress bars shared by the scripts in this folder.

``compare.py``, ``evaluate.py``, ``record.py`` and ``suite.py`` build their command lines from
these pieces: :func:`script_parser` (bad options raise the script's own error, which it prints
as one ``error:`` line, :func:`report_error`), the options they share (``add_*``), the
defaults that ``--quick`` changes (:func:`fill_defaults`), the ``--NAME must be at least 1``
checks (:func:`require_at_least_one`), ``KEY=VALUE`` config overrides
(:func:`config_overrides`) and the progress bar (:func:`progress_bar`, tqdm when installed).
``train.py`` and ``train_rllib.py`` take the same :class:`ErrorParser`, option types
(:func:`positive_int`, :func:`non_negative_number`) and bar.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

from coopsearch_env.policies import POLICIES
from coopsearch_env.seeding import seed_argument


# ------------------------------------------------------------------------------- the parser
class ErrorParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors raise ``error(message)`` instead of printing the
    usage and exiting: the script reports them as its one ``error:`` line."""

    def __init__(self, *args: Any, error: type[Exception], **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.error_type = error

    def error(self, message: str) -> NoReturn:
        raise self.error_type(message)


def script_parser(
    prog: str, doc: str, error: type[Exception], *, epilog: str | None = None
) -> ErrorParser:
    """The parser of a script named ``prog``: the first line of its docstring ``doc`` as the
    description, bad options raising ``error``."""
    return ErrorParser(
        prog=prog,
        description=doc.splitlines()[0],
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        error=error,
    )


def report_error(error: Exception) -> int:
    """Print ``error`` as one ``error: ...`` line on stderr; returns the exit status, 2."""
    print("error: " + " ".join(str(error).split()), file=sys.stderr)
    return 2


# ------------------------------------------------------------------------------- options
def positive_int(text: str) -> int:
    """An option's integer of at least 1 (``20_000_000`` reads as 20000000)."""
    try:
        value = int(text.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return value


def non_negative_number(text: str) -> float:
    """An option's finite number >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number >= 0")
    return value


def policy_help(tail: str = "") -> str:
    """What a policy option accepts, for its help: every name of
    ``coopsearch_env.policies.POLICIES``, an ``.npz`` actor, ``module:attr`` or a ``.py``
    file; ``tail`` follows."""
    return f"{', '.join(POLICIES)}, an .npz actor, module:attr or a .py file{tail}"


def add_agents(
    parser: argparse.ArgumentParser, default: list[int], help: str = "team sizes n"
) -> None:
    """``--agents N [N ...]``, the team sizes of the settings."""
    parser.add_argument("--agents", nargs="+", type=int, default=default, help=help)


def add_sigmas(
    parser: argparse.ArgumentParser, default: list[float], help: str = "perception noise (m)"
) -> None:
    """``--sigma S [S ...]``, the perception noise of the settings."""
    parser.add_argument("--sigma", nargs="+", type=float, default=default, help=help)


def add_trials(
    parser: argparse.ArgumentParser, default: int | None, help: str, option: str = "--trials"
) -> None:
    """``--trials N`` (or ``option``): episodes per policy and setting."""
    parser.add_argument(option, type=int, default=default, help=help)


def add_steps(parser: argparse.ArgumentParser, help: str = "steps per episode (400)") -> None:
    """``--steps N``, the episode length (``None`` unless given: the script's default)."""
    parser.add_argument("--steps", type=int, default=None, help=help)


def add_seed(parser: argparse.ArgumentParser, default: int, help: str) -> None:
    """``--seed S``, an int in ``[0, 2**64 - 1]`` (``coopsearch_env.seeding``)."""
    parser.add_argument("--seed", type=seed_argument, default=default, help=help)


def add_overrides(parser: argparse.ArgumentParser, help: str, option: str = "--set") -> None:
    """``--set KEY=VALUE`` (or ``option``), repeatable: config overrides, parsed by
    :func:`config_overrides`."""
    parser.add_argument(option, action="append", default=[], metavar="KEY=VALUE", help=help)


def add_workers(
    parser: argparse.ArgumentParser, default: int | None, help: str | None = None
) -> None:
    """``--workers N``, the worker processes."""
    parser.add_argument("--workers", type=int, default=default, help=help)


def add_out(parser: argparse.ArgumentParser, default: Path | None, help: str | None = None) -> None:
    """``--out PATH``, the output folder or file."""
    parser.add_argument("--out", type=Path, default=default, help=help)


def fill_defaults(
    args: argparse.Namespace, defaults: Mapping[str, Any], quick: Mapping[str, Any]
) -> None:
    """Set each option of ``defaults`` that was not given (``None``): to its ``quick`` value
    where there is one (``--quick``), else to its default."""
    for name, default in defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, quick.get(name, default))


def require_at_least_one(
    args: argparse.Namespace, names: Sequence[str], error: type[Exception]
) -> None:
    """Raise ``error("--NAME must be at least 1, got V")`` for the first option of ``names``
    below 1."""
    for name in names:
        value = getattr(args, name)
        if value < 1:
            raise error(f"--{name} must be at least 1, got {value}")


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


# ------------------------------------------------------------------------------- progress
class NoBar:
    """Stands in for a tqdm bar when there is none (tqdm not installed, or no bar asked for)."""

    def __enter__(self) -> NoBar:
        return self

    def __exit__(self, *_: Any) -> None:
        pass

    def update(self, _: int) -> None:
        pass

    def set_postfix(self, **_: Any) -> None:
        pass

    def write(self, message: str) -> None:
        """``message`` on stdout, as tqdm writes beside its bar."""
        print(message, flush=True)

    def close(self) -> None:
        pass


def progress_bar(
    total: int,
    unit: str,
    *,
    enabled: bool = True,
    leave: bool = True,
    initial: int = 0,
    unit_scale: bool = False,
    smoothing: float = 0.3,
) -> Any:
    """A tqdm bar over ``total`` ``unit``s on stderr (left out when stderr is not a terminal),
    or a :class:`NoBar` when ``enabled`` is false or tqdm is not installed: the bar is a
    nicety. Use it as a context manager or call ``close()``. ``initial``, ``unit_scale`` and
    ``smoothing`` are tqdm's (its defaults)."""
    if not enabled:
        return NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return NoBar()
    return tqdm(
        total=total,
        unit=unit,
        disable=None,
        dynamic_ncols=True,
        leave=leave,
        initial=initial,
        unit_scale=unit_scale,
        smoothing=smoothing,
    )
