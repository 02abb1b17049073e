"""The README's figures that the code can check, and the install it describes.

Checked here: the default ``obs_dim`` and the observation parts, the configuration table's
defaults (and its integer ranges and choices) against ``CoopSearchConfig()`` and its defaults,
ranges and choices against the core's schema, the action table's
spaces, the usage example (it runs, prints the figure the README states, and prints it again in
a second run), the Gymnasium id it documents (in a fresh interpreter that never imported the
package), that ``.ci/run`` runs the README's test command, and that every dependency in
``pyproject.toml`` has a bounded range and pygame comes from one distribution only; and that
the README and docs/ stand on their own (no ``../shared`` path, every relative link a file of
the repository).
"""

from __future__ import annotations

import ast
import dataclasses
import json
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from gymnasium import spaces
from packaging.requirements import Requirement

import coopsearch_env
from coopsearch_env import CoopSearchConfig, _core

REPO_ROOT = Path(__file__).resolve().parents[1]
README = (REPO_ROOT / "README.md").read_text(encoding="utf-8")


def section(title: str) -> str:
    """The text of the README section ``## title`` (up to the next ``## `` heading)."""
    match = re.search(rf"^## {re.escape(title)}[^\n]*\n(.*?)(?=^## |\Z)", README, re.M | re.S)
    assert match, f"the README has no section {title!r}"
    return match.group(1)


def table(text: str, first_column: str) -> list[dict[str, str]]:
    """The rows of the markdown table in ``text`` whose first header cell is ``first_column``,
    as dicts from header to cell text."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells[0] == first_column:
            header = cells
            rows = []
            for row in lines[i + 2 :]:
                if not row.startswith("|"):
                    break
                values = [c.strip() for c in row.strip().strip("|").split("|")]
                assert len(values) == len(header), f"malformed table row: {row}"
                rows.append(dict(zip(header, values)))
            assert rows, f"the table {first_column!r} has no rows"
            return rows
    raise AssertionError(f"no table with first column {first_column!r}")


def code_blocks(text: str, language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", text, re.M | re.S)


def run_python(code: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """``code`` in a fresh interpreter outside the checkout, warnings as errors (as pytest)."""
    return subprocess.run(
        [sys.executable, "-W", "error", "-c", code],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
        check=False,
    )


# --- observations --------------------------------------------------------------------------


def test_default_obs_dim_is_the_readme_figure() -> None:
    match = re.search(r"Defaults give `obs_dim = (\d+)`", section("Observations"))
    assert match, "the README no longer states the default obs_dim"
    stated = int(match.group(1))
    env = coopsearch_env.parallel_env()
    assert env.observation_space(env.possible_agents[0]).shape == (stated,)
    config = CoopSearchConfig()
    nx, ny = config.grid
    formula = 6 + nx * ny + 6 * config.obs_neighbors + 4 * config.n_targets + 1
    assert formula == stated


def test_observation_parts_have_the_readme_lengths() -> None:
    config = CoopSearchConfig()
    (nx, ny), k, m = config.grid, config.obs_neighbors, config.n_targets
    env = coopsearch_env.parallel_env()
    observations, _ = env.reset(seed=0)
    parts = env.split_observation(observations[env.possible_agents[0]])
    rows = table(section("Observations"), "part")
    assert [row["part"].strip("`") for row in rows] == list(parts)
    for row in rows:
        # "6", "`nx ny`", "`6 K`": a product of numbers and symbols
        symbols = {"nx": nx, "ny": ny, "K": k, "m": m}
        factors = [int(f) if f.isdigit() else symbols[f] for f in row["length"].strip("`").split()]
        length = int(np.prod(factors))
        assert parts[row["part"].strip("`")].size == length, row


# --- configuration -------------------------------------------------------------------------


def parse_default(cell: str) -> Any:
    """A default as the table writes it: ``6``, ``"none"``, ``(20, 10)``, ``None (= `r`)``;
    a row naming several fields lists their defaults separated by commas."""
    text = re.sub(r"\s*\(=[^)]*\)$", "", cell.replace("`", "").strip())
    return ast.literal_eval(text)


def config_rows() -> list[tuple[str, Any, str]]:
    """``(field, default, allowed)`` for every field the configuration table names."""
    out = []
    for row in table(section("Configuration"), "field"):
        names = re.findall(r"`(\w+)`", row["field"])
        default = parse_default(row["default"])
        defaults = list(default) if len(names) > 1 else [default]
        assert len(defaults) == len(names), row
        out += [(name, value, row["unit / allowed"]) for name, value in zip(names, defaults)]
    return out


def test_config_table_defaults_are_the_configs() -> None:
    config = CoopSearchConfig()
    rows = config_rows()
    for name, default, _ in rows:
        assert getattr(config, name) == default, f"{name}: README {default!r}"
    documented = [name for name, _, _ in rows]
    assert len(documented) == len(set(documented)), "a field is listed twice"
    fields = {f.name for f in dataclasses.fields(CoopSearchConfig) if not f.name.startswith("_")}
    assert set(documented) == fields, "fields missing from (or unknown to) the README's table"


#: Choices that need other fields to be valid.
CHOICE_NEEDS: dict[tuple[str, str], dict[str, Any]] = {
    ("spawn", "explicit"): {"n_agents": 1, "start_poses": [(20.0, 20.0, 0.0)]},
}


def test_config_table_ranges_and_choices_hold() -> None:
    checked = 0
    for name, _default, allowed in config_rows():
        if span := re.fullmatch(r"(\d+)-(\d+)", allowed):
            low, high = map(int, span.groups())
            CoopSearchConfig.from_kwargs(**{name: low})
            CoopSearchConfig.from_kwargs(**{name: high})
            for outside in (low - 1, high + 1):
                with pytest.raises(ValueError, match=name):
                    CoopSearchConfig.from_kwargs(**{name: outside})
            checked += 1
        elif (choices := re.findall(r"`(\w+)`", allowed)) and "," in allowed:
            for choice in choices:
                CoopSearchConfig.from_kwargs(
                    **{name: choice}, **CHOICE_NEEDS.get((name, choice), {})
                )
            with pytest.raises(ValueError, match=name):
                CoopSearchConfig.from_kwargs(**{name: "no-such-choice"})
            checked += 1
    assert checked >= 5  # the table still writes ranges and choices in these forms


#: An interval as the table writes it: ``[1, 10000]``, ``(0, 100]``, ``[0, 1.5)``, ``[0, pi]``.
INTERVAL = re.compile(r"([\[(])(-?[\d.e]+|pi), (-?[\d.e]+|pi)([\])])")


def table_number(text: str) -> float:
    return math.pi if text == "pi" else float(text)


def test_config_table_is_the_cores_schema() -> None:
    """Each field's default, and each integer range, number range and list of choices the
    table writes, is the core's schema's (``_core.config_schema_json``)."""
    schema = {entry["name"]: entry for entry in json.loads(_core.config_schema_json())}
    rows = table(section("Configuration"), "field")
    ranges = 0
    for row in rows:
        names = [n for n in re.findall(r"`(\w+)`", row["field"]) if n in schema]
        allowed = row["unit / allowed"]
        defaults = dict(config_rows_of(row))
        for name in names:
            expected = schema[name]["default"]
            assert json.loads(json.dumps(defaults[name])) == expected, f"{name}: default"
        numeric = [n for n in names if "int" in schema[n] or "float" in schema[n]]
        spans = [(int(a), int(b)) for a, b in re.findall(r"(?<![\w-])(\d+)-(\d+)", allowed)]
        intervals = INTERVAL.findall(allowed)
        written = spans or intervals
        if not numeric:
            continue
        assert len(written) in (1, len(numeric)), f"{names}: ranges {written} in {allowed!r}"
        for name, found in zip(numeric, written * len(numeric) if len(written) == 1 else written):
            entry = schema[name]
            if "int" in entry:
                assert found == tuple(entry["int"]), f"{name}: README {found}, core {entry['int']}"
            else:
                opening, low, high, closing = found
                shown = ([table_number(low), table_number(high)], [opening == "(", closing == ")"])
                assert shown == (entry["float"], entry["open"]), f"{name}: README {found}"
            ranges += 1
    for row in rows:
        names = [n for n in re.findall(r"`(\w+)`", row["field"]) if n in schema]
        if len(names) == 1 and "choice" in schema[names[0]]:
            written = re.findall(r"`(\w+)`", row["unit / allowed"])
            assert written == schema[names[0]]["choice"], names[0]
            ranges += 1
    assert ranges >= 50, ranges  # nearly every field is checked


def config_rows_of(row: dict[str, str]) -> list[tuple[str, Any]]:
    """``(field, default)`` for the fields of one row of the configuration table."""
    names = re.findall(r"`(\w+)`", row["field"])
    default = parse_default(row["default"])
    return list(zip(names, list(default) if len(names) > 1 else [default]))


# --- actions -------------------------------------------------------------------------------


def test_action_table_spaces_are_the_envs() -> None:
    rows = table(section("Actions"), "mode")
    assert len(rows) == 3
    for row in rows:
        mode = re.search(r'`"(\w+)"`', row["mode"])
        assert mode, row
        expected = eval(  # a space written as Python: Box(-1, 1, (3,), float32) or Discrete(12)
            row["space"].strip("`"),
            {"Box": spaces.Box, "Discrete": spaces.Discrete, "float32": np.float32},
        )
        env = coopsearch_env.parallel_env(action_mode=mode.group(1))
        for agent in env.possible_agents:
            assert env.action_space(agent) == expected, row
        if "(default)" in row["mode"]:
            assert CoopSearchConfig().action_mode == mode.group(1)


# --- the usage example ---------------------------------------------------------------------


def usage_example() -> str:
    blocks = code_blocks(section("Usage"), "python")
    assert len(blocks) == 1
    return blocks[0]


def test_usage_example_runs_and_prints_the_same_figure_every_run(tmp_path: Path) -> None:
    code = usage_example()
    # what its comments promise, checked after it ran
    frame = re.search(r"frame = env\.render\(\)\s+# \((\d+), (\d+), 3\) uint8", code)
    own_map = re.search(r"own_map \((\d+), (\d+)\)", code)
    stated = re.search(r"print\(.*\)\s+# ([0-9.]+):", code)
    assert frame and own_map and stated, "the example's comments changed: update this test"
    checks = (
        f"\nassert frame.shape == ({frame[1]}, {frame[2]}, 3) and frame.dtype.name == 'uint8'"
        f"\nassert parts['own_map'].shape == ({own_map[1]}, {own_map[2]})"
    )
    runs = [run_python(code + checks, tmp_path) for _ in range(2)]
    for run in runs:
        assert run.returncode == 0, run.stderr
    assert runs[0].stdout == runs[1].stdout, "the example's output changes from run to run"
    printed = float(runs[0].stdout.split()[-1])
    assert f"{printed:.{len(stated[1].split('.')[1])}f}" == stated[1]
    # the prose beside the example states the same figure
    assert f"`{stated[1]}`" in section("Usage")


def test_documented_gymnasium_id_works_without_importing_the_package(tmp_path: Path) -> None:
    ids = re.findall(r'gymnasium\.make\("([^"]+)"', README)
    prefixed = [i for i in ids if ":" in i]
    assert prefixed, "the README no longer documents the module-prefixed Gymnasium id"
    for env_id in prefixed:
        run = run_python(
            "import sys, gymnasium\n"
            "assert 'coopsearch_env' not in sys.modules\n"
            f"env = gymnasium.make({env_id!r}, max_steps=3)\n"
            "env.reset(seed=0)\n"
            "env.action_space.seed(0)\n"
            "env.step(env.action_space.sample())\n"
            "print(type(env.unwrapped).__name__)\n",
            tmp_path,
        )
        assert run.returncode == 0, run.stderr
        assert run.stdout.split()[-1] == "CoopSearchEnv"


# --- the install ---------------------------------------------------------------------------


def readme_test_command() -> list[str]:
    """The README's test command, split at ``&&``."""
    for block in code_blocks(section("Two commands"), "bash"):
        if "pytest" in block:
            return [part.strip() for part in block.strip().split("&&")]
    raise AssertionError("the README has no test command")


def test_ci_runs_the_readme_test_command() -> None:
    ci = (REPO_ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    command = readme_test_command()
    assert command[0].startswith("pip install")
    for part in command[1:]:
        assert part in ci, f"{part!r} of the README's test command is not a line of .ci/run"
    for script in (
        "baselines/benchmark.py --quick",
        "baselines/scaling.py --quick",
        "baselines/compare.py --quick",
    ):
        assert any(script in line for line in ci), f".ci/run does not run {script}"


def pyproject_requirements() -> dict[str, list[Requirement]]:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    groups = {"dependencies": project["project"]["dependencies"]}
    groups |= {f"[{k}]": v for k, v in project["project"]["optional-dependencies"].items()}
    groups["build-system"] = project["build-system"]["requires"]
    return {group: [Requirement(r) for r in reqs] for group, reqs in groups.items()}


def test_every_dependency_has_a_bounded_range() -> None:
    for group, requirements in pyproject_requirements().items():
        for req in requirements:
            if req.name == "coopsearch-env":
                continue  # the package's own extras, bounded where they are listed
            operators = {spec.operator for spec in req.specifier}
            assert operators & {">=", ">", "~=", "=="}, f"{group}: {req} has no lower bound"
            assert operators & {"<", "<=", "~=", "=="}, f"{group}: {req} has no upper bound"


def test_pygame_comes_from_one_distribution() -> None:
    # mpe2 needs pygame-ce, which provides `import pygame` as well: pygame and pygame-ce in one
    # environment overwrite each other's files
    for group, requirements in pyproject_requirements().items():
        names = {req.name.lower() for req in requirements}
        assert "pygame" not in names, f"{group} asks for pygame; use pygame-ce"


# --- the documents stand on their own ------------------------------------------------------

#: The README and the pages under docs/: what a clone or a source distribution carries.
DOCUMENTS = [REPO_ROOT / "README.md", *sorted((REPO_ROOT / "docs").glob("*.md"))]


def without_code(text: str) -> str:
    """``text`` less its fenced code blocks and inline code spans (no links live there)."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def links(text: str) -> list[str]:
    """The targets of the markdown links and images in ``text`` (inline and reference-style)."""
    prose = without_code(text)
    text_part = r"\[(?:[^\[\]]|\[[^\[\]]*\])*\]"  # link text, brackets inside: M'[eta]
    inline = re.findall(text_part + r"\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)", prose)
    return inline + re.findall(r"^\s*\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", prose, re.M)


def anchors(text: str) -> set[str]:
    """The anchors GitHub gives the headings of a markdown page."""
    seen: dict[str, int] = {}
    out = set()
    for heading in re.findall(
        r"^#{1,6}\s+(.*?)\s*#*\s*$", re.sub(r"^```.*?^```", "", text, flags=re.M | re.S), re.M
    ):
        shown = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link shows its text
        slug = re.sub(r"[^\w\- ]", "", shown.lower()).replace(" ", "-")
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        out.add(slug if count == 0 else f"{slug}-{count}")
    return out


def test_no_document_points_outside_the_repository() -> None:
    """The paper's source and the design notes (../shared) are not in a clone or a wheel."""
    for document in DOCUMENTS:
        text = document.read_text(encoding="utf-8")
        name = document.relative_to(REPO_ROOT)
        assert "../shared" not in text, f"{name} refers to ../shared"
        assert not re.search(r"\bSPEC\b", text), f"{name} cites SPEC; cite docs/model.md"


def test_every_relative_link_resolves_in_the_repository() -> None:
    checked = 0
    for document in DOCUMENTS:
        name = document.relative_to(REPO_ROOT)
        for target in links(document.read_text(encoding="utf-8")):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):  # https:, mailto:
                continue
            path, _, anchor = target.partition("#")
            resolved = (document.parent / path).resolve() if path else document
            assert resolved.is_relative_to(REPO_ROOT), f"{name}: {target} leaves the repository"
            assert resolved.is_file(), f"{name}: {target} is not a file of the repository"
            if anchor and resolved.suffix == ".md":
                assert anchor in anchors(resolved.read_text(encoding="utf-8")), (
                    f"{name}: {target}: {resolved.name} has no heading with that anchor"
                )
            checked += 1
    assert checked >= 10, f"only {checked} relative links found: is the link pattern right?"
