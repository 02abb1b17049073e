"""Storage and statistics of a study run by ``compare.py``: what is on disk, and how to read it.

An output folder holds:

``study.json``
    What defines the worlds (``seed``, ``steps``, ``preset``, ``overrides``, and for a sweep the
    swept fields) and what was asked (``policies``, ``agents``, ``sigma``, ``trials``, and for a
    sweep ``sweep``: ``{field: [values]}``); a rerun into the same folder must agree on the
    first and may add policies, settings, trials and sweep values.
``trials.csv``
    One row per finished trial, appended as trials finish: ``policy, n_agents, sigma``, the
    swept fields of a ``--sweep`` study (one column each, the value as the config normalised
    it, written as JSON; a string as itself when that cannot be read as other JSON), ``trial,
    seed``, every metric of ``env.core.metrics()`` (NaN written ``nan``: e.g.
    ``time_to_all_detected`` when not every target was found), and ``seconds`` (the episode's
    wall time, the one column that is not reproducible). The columns between ``sigma`` and
    ``trial`` are the swept fields. A rerun skips the trials found here (and in the series
    store); a row written twice (an interrupted flush) is read once.
``series/<policy>__n<n>__sigma<sigma>[__<field>=<value>...].npz``
    Per setting: ``trial`` (T,), ``seed`` (T,), ``time`` (S,) and per trial ``mean_uncertainty``,
    ``total_target_strength``, ``coverage`` (T, S, float16, every ``stride``-th step) and
    ``cell_mean_uncertainty``, ``cell_uncertainty_variance`` (T, ny * nx, float32, row-major as
    ``own_map``); plus ``grid`` (nx, ny), ``policy``, ``n_agents``, ``sigma``, ``stride`` and,
    in a sweep, ``sweep`` (the JSON list of ``[field, CSV text]`` pairs of the setting).
``summary.json``
    ``{"study": ..., "confidence": 0.95, "metrics": [...], "results": [{"policy", "n_agents",
    "sigma", "trials", "metrics": {name: {"mean", "ci95", "std", "n"}}}]}``; ``ci95`` is the
    half-width of the Student-t 95% interval over the ``n`` trials with a finite value. In a
    sweep each result also has ``"sweep": {field: value}``.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "KEY_COLUMNS",
    "SERIES_NAMES",
    "SeriesStore",
    "TrialCsv",
    "detection_time",
    "mean_ci",
    "read_rows",
    "row_point",
    "summarise",
    "summary_table",
    "sweep_cell",
    "sweep_value",
]

#: Columns that identify a trial, first in every CSV row.
KEY_COLUMNS: tuple[str, ...] = ("policy", "n_agents", "sigma", "trial", "seed")
#: Time series kept per trial (from ``env.core.time_series()``).
SERIES_NAMES: tuple[str, ...] = ("mean_uncertainty", "total_target_strength", "coverage")
#: Per-cell arrays kept per trial.
CELL_NAMES: tuple[str, ...] = ("cell_mean_uncertainty", "cell_uncertainty_variance")
#: The wall-time column, last in every row.
SECONDS = "seconds"

#: One value of every swept field: ``((field, CSV text), ...)`` in the order of the sweep;
#: ``()`` outside a sweep. The text (:func:`sweep_cell`) makes it hashable and exact.
Point = tuple[tuple[str, str], ...]
TrialKey = tuple[str, int, float, Point, int]
Group = tuple[str, int, float, Point]


def detection_time(row: Mapping[str, Any], n_targets: int) -> float:
    """The mean over all ``n_targets`` targets of the time to first detection, a target never
    detected counting as the episode's length: the trials' own mean covers only the targets
    found, so a policy that finds fewer would look faster."""
    found = int(row["targets_detected"])
    mean_found = row["mean_time_to_first_detection"] if found else 0.0
    return (found * mean_found + (n_targets - found) * row["time"]) / n_targets


def trial_key(policy: str, n_agents: int, sigma: float, trial: int, point: Point = ()) -> TrialKey:
    return (str(policy), int(n_agents), float(sigma), tuple(point), int(trial))


# ------------------------------------------------------------------------------- sweeps
def sweep_cell(value: Any) -> str:
    """The CSV text of a swept value: JSON, except a string that reads back as itself."""
    if isinstance(value, str) and not _is_json(value):
        return value
    return json.dumps(value, separators=(",", ":"), allow_nan=False)


def sweep_value(text: str) -> Any:
    """The value of a swept field's CSV text (the inverse of :func:`sweep_cell`)."""
    return _json_or_text(text)


def _json_or_text(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _is_json(text: str) -> bool:
    try:
        json.loads(text)
    except json.JSONDecodeError:
        return False
    return True


def row_point(row: Mapping[str, Any], fields: Sequence[str]) -> Point:
    """The sweep point of a row that carries the swept ``fields`` (as values)."""
    return tuple((f, sweep_cell(row[f])) for f in fields)


def point_values(point: Point) -> dict[str, Any]:
    return {field: sweep_value(text) for field, text in point}


def show_value(value: Any) -> str:
    """A swept value as people read it: ``1``, ``2.5``, ``perceived``, ``[10,5]``."""
    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    if isinstance(value, (int, float)):
        return f"{value:g}"
    if isinstance(value, str):
        return value
    return json.dumps(value, separators=(",", ":"))


def point_label(point: Point) -> str:
    """``"tau=1, collision_distance=2"`` (empty outside a sweep)."""
    return ", ".join(f"{f}={show_value(sweep_value(t))}" for f, t in point)


def point_slug(point: Point) -> str:
    """A file-name part for a sweep point, distinct for distinct points."""
    text = "__".join(f"{f}={show_value(sweep_value(t))}" for f, t in point)
    safe = re.sub(r"[^A-Za-z0-9_.=-]+", "_", text)
    # a string that reads as JSON ("1") shows like that value (1): then the hash tells them apart
    quoted = any(isinstance(sweep_value(t), str) and t.startswith('"') for _, t in point)
    if safe != text or quoted:
        safe += "-" + format(hash_text(json.dumps(point)), "x")[:8]
    return safe


def sweep_columns(header: Sequence[str]) -> list[str]:
    """The swept fields of a ``trials.csv`` header: the columns between sigma and trial."""
    if "sigma" not in header or "trial" not in header:
        return []
    return list(header[header.index("sigma") + 1 : header.index("trial")])


def read_header(path: Path) -> list[str]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return next(csv.reader(f), [])


def _order_key(value: Any) -> tuple[int, float, str]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (0, float(value), "")
    return (1, 0.0, sweep_cell(value))


def value_order(texts: Iterable[str], known: Sequence[Any] = ()) -> list[str]:
    """CSV texts of one field in display order: the ``known`` values first, in their order
    (a study's own order), then the others, numbers ascending."""
    present = set(texts)
    first = [t for t in dict.fromkeys(sweep_cell(v) for v in known) if t in present]
    rest = sorted(present - set(first), key=lambda t: _order_key(sweep_value(t)))
    return [*first, *rest]


def point_ranks(
    points: Iterable[Point], known: Mapping[str, Sequence[Any]] | None = None
) -> dict[Point, tuple[int, ...]]:
    """A sort key for each point: its values' ranks in :func:`value_order`, field by field."""
    points = list(dict.fromkeys(points))
    known = known or {}
    fields = [f for f, _ in points[0]] if points else []
    ranks = []
    for k, field in enumerate(fields):
        order = value_order((p[k][1] for p in points), known.get(field, ()))
        ranks.append({t: i for i, t in enumerate(order)})
    return {p: tuple(ranks[k][t] for k, (_, t) in enumerate(p)) for p in points}


def sweep_points(sweep: Sequence[tuple[str, Sequence[str]]]) -> list[Point]:
    """Every combination of the swept values (``[()]`` without a sweep)."""
    fields = [f for f, _ in sweep]
    return [
        tuple(zip(fields, texts, strict=True))
        for texts in itertools.product(*(v for _, v in sweep))
    ]


class TrialCsv:
    """``trials.csv``: appended one row per finished trial, flushed at once."""

    def __init__(self, path: Path, metrics: Sequence[str], sweep: Sequence[str] = ()) -> None:
        self.path = path
        self.sweep = list(sweep)
        self.columns = [*KEY_COLUMNS[:3], *sweep, *KEY_COLUMNS[3:], *metrics, SECONDS]
        if path.exists() and path.stat().st_size > 0:
            with path.open(newline="") as f:
                header = next(csv.reader(f), [])
            if header != self.columns:
                raise ValueError(
                    f"{path} has columns {header}, but this study (and build of "
                    f"coopsearch_env) writes {self.columns}; write to another --out"
                )
            self._file = path.open("a", newline="")
        else:
            self._file = path.open("w", newline="")
            csv.writer(self._file).writerow(self.columns)
            self._file.flush()
        self._writer = csv.writer(self._file)

    def append(self, row: Mapping[str, Any]) -> None:
        cells = [
            sweep_cell(row[c]) if c in self.sweep else _cell(row.get(c, math.nan))
            for c in self.columns
        ]
        self._writer.writerow(cells)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _cell(value: Any) -> Any:
    if isinstance(value, float):
        return repr(value)  # round-trips exactly; NaN as "nan"
    return value


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of ``trials.csv``, typed, one per trial (the last copy of a repeated one); the
    swept fields (:func:`sweep_columns`) as their values."""
    if not path.exists():
        return []
    fields = sweep_columns(read_header(path))
    skip = {*KEY_COLUMNS, *fields}
    rows: dict[TrialKey, dict[str, Any]] = {}
    with path.open(newline="") as f:
        for raw in csv.DictReader(f):
            if None in raw or any(v is None for v in raw.values()):
                continue  # a line cut short by an interruption
            try:
                row: dict[str, Any] = {k: float(v) for k, v in raw.items() if k not in skip}
                row.update({k: sweep_value(raw[k]) for k in fields})
                row.update(
                    policy=raw["policy"],
                    n_agents=int(raw["n_agents"]),
                    sigma=float(raw["sigma"]),
                    trial=int(raw["trial"]),
                    seed=int(raw["seed"]),
                )
            except (KeyError, ValueError):
                continue
            point = tuple((k, raw[k]) for k in fields)
            rows[trial_key(row["policy"], row["n_agents"], row["sigma"], row["trial"], point)] = row
    return list(rows.values())


def series_file(folder: Path, policy: str, n_agents: int, sigma: float, point: Point = ()) -> Path:
    """Where the series of one (policy, setting) live."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", policy)
    if safe != policy:  # two labels that clean up alike must not share a file
        safe += "-" + format(abs(hash_text(policy)), "x")[:8]
    swept = f"__{point_slug(point)}" if point else ""
    return folder / f"{safe}__n{n_agents}__sigma{sigma:g}{swept}.npz"


def hash_text(text: str) -> int:
    """A hash of ``text`` that is the same in every process (unlike ``hash``)."""
    value = 1469598103934665603
    for byte in text.encode():
        value = ((value ^ byte) * 1099511628211) % 2**64
    return value


class SeriesStore:
    """The per-trial series of every (policy, setting), in memory and in ``series/``.

    Each finished chunk of trials is written at once as a small part file
    (``series/parts/<setting>.part-<first>-<last>.npz``); :meth:`consolidate` merges the parts
    into the one ``.npz`` per setting. Reading takes both, so nothing finished is lost when a
    study is killed.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.parts = folder / "parts"
        self._data: dict[Group, dict[int, dict[str, Any]]] = {}
        self._meta: dict[Group, dict[str, Any]] = {}
        self._merged: set[Group] = set()  # groups whose parts are not yet consolidated

    def load(
        self, policy: str, n_agents: int, sigma: float, point: Point = ()
    ) -> dict[int, dict[str, Any]]:
        """The stored trials of one setting (reads its files on first use)."""
        group = (policy, int(n_agents), float(sigma), tuple(point))
        if group not in self._data:
            self._data[group] = {}
            main = series_file(self.folder, *group)
            parts = sorted(self.parts.glob(main.stem + ".part-*.npz"))
            for path in [main, *parts]:
                self._read(group, path)
            if parts:
                self._merged.add(group)
        return self._data[group]

    def _read(self, group: Group, path: Path) -> None:
        if not path.exists():
            return
        try:
            with np.load(path) as npz:
                meta = {"time": npz["time"], "grid": npz["grid"], "stride": int(npz["stride"])}
                # each array read once: an npz reads (and inflates) it again on every access
                arrays = {n: npz[n] for n in (*SERIES_NAMES, *CELL_NAMES)}
                seeds = npz["seed"].tolist()
                trials = {}
                for k, trial in enumerate(npz["trial"].tolist()):
                    record: dict[str, Any] = {n: values[k] for n, values in arrays.items()}
                    record["seed"] = int(seeds[k])
                    trials[int(trial)] = record
        except (OSError, ValueError, KeyError, EOFError):
            return  # unreadable (cut short): its trials run again
        self._meta[group] = meta
        self._data[group].update(trials)

    def add_chunk(self, items: Sequence[Mapping[str, Any]]) -> None:
        """Keep the ``{"row", "series"[, "point"]}`` items of one finished chunk (one policy
        and setting) and write them as a part file."""
        if not items:
            return
        first = items[0]["row"]
        point = tuple(tuple(pair) for pair in items[0].get("point", ()))
        group = (str(first["policy"]), int(first["n_agents"]), float(first["sigma"]), point)
        trials = self.load(*group)
        added = {}
        for item in items:
            row, series = item["row"], item["series"]
            added[int(row["trial"])] = {
                **{n: np.asarray(series[n], dtype=np.float16) for n in SERIES_NAMES},
                **{n: np.asarray(series[n], dtype=np.float32) for n in CELL_NAMES},
                "seed": int(row["seed"]),
            }
        series = items[-1]["series"]
        self._meta[group] = {
            "time": np.asarray(series["time"], dtype=np.float32),
            "grid": np.asarray(series["grid"], dtype=np.int32),
            "stride": int(series["stride"]),
        }
        trials.update(added)
        self.parts.mkdir(parents=True, exist_ok=True)
        stem = series_file(self.folder, *group).stem
        self._write(self.parts / f"{stem}.part-{min(added)}-{max(added)}.npz", group, added)
        self._merged.add(group)

    def consolidate(self, groups: Iterable[Group] | None = None) -> None:
        """Merge the part files into one ``.npz`` per setting (then delete the parts): of every
        setting, or of ``groups`` only (a setting whose trials are all done, merged while
        the others still run)."""
        chosen = self._merged if groups is None else self._merged & set(groups)
        for group in sorted(chosen):
            main = series_file(self.folder, *group)
            self._write(main, group, self._data[group], compress=True)
            for part in self.parts.glob(main.stem + ".part-*.npz"):
                part.unlink()
        self._merged -= chosen
        if groups is None and self.parts.exists() and not any(self.parts.iterdir()):
            self.parts.rmdir()

    def _write(
        self, path: Path, group: Group, trials: Mapping[int, Any], compress: bool = False
    ) -> None:
        order = sorted(trials)
        meta = self._meta[group]
        arrays = {n: np.stack([trials[t][n] for t in order]) for n in (*SERIES_NAMES, *CELL_NAMES)}
        partial = path.with_name(path.stem + ".partial.npz")
        save = np.savez_compressed if compress else np.savez
        swept = {"sweep": np.str_(json.dumps(group[3]))} if group[3] else {}
        save(
            partial,
            trial=np.asarray(order, dtype=np.int32),
            seed=np.asarray([trials[t]["seed"] for t in order], dtype=np.uint64),
            time=meta["time"],
            grid=meta["grid"],
            stride=np.int32(meta["stride"]),
            policy=np.str_(group[0]),
            n_agents=np.int32(group[1]),
            sigma=np.float64(group[2]),
            **swept,
            **arrays,
        )
        os.replace(partial, path)

    def groups(self) -> list[Group]:
        """Every (policy, n_agents, sigma, point) with stored series."""
        found = set(self._data)
        paths = [*self.folder.glob("*.npz"), *self.parts.glob("*.npz")]
        for path in paths:
            if path.name.endswith(".partial.npz"):
                continue
            try:
                with np.load(path) as npz:
                    point = json.loads(str(npz["sweep"])) if "sweep" in npz.files else ()
                    key = (str(npz["policy"]), int(npz["n_agents"]), float(npz["sigma"]))
                    found.add((*key, tuple(tuple(pair) for pair in point)))
            except (OSError, ValueError, KeyError, EOFError, TypeError):
                continue
        return sorted(found)

    def time(
        self, policy: str, n_agents: int, sigma: float, point: Point = ()
    ) -> np.ndarray | None:
        self.load(policy, n_agents, sigma, point)
        meta = self._meta.get((policy, int(n_agents), float(sigma), tuple(point)))
        return None if meta is None else meta["time"]

    def stacked(
        self, policy: str, n_agents: int, sigma: float, name: str, point: Point = ()
    ) -> np.ndarray | None:
        """``(trials, ...)`` float64 array of one series or cell array, ``None`` if absent."""
        trials = self.load(policy, n_agents, sigma, point)
        if not trials:
            return None
        return np.stack([trials[t][name] for t in sorted(trials)]).astype(np.float64)


# ------------------------------------------------------------------------------- statistics
#: Student-t 97.5% quantiles for 1..30 degrees of freedom.
_T975 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip


def t975(df: int) -> float:
    """The Student-t 97.5% quantile (Cornish-Fisher beyond the table: error < 1e-4)."""
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959964
    return z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)


def mean_ci(values: Iterable[float]) -> dict[str, float | int | None]:
    """Mean, 95% CI half-width, standard deviation and count of the finite values."""
    array = np.asarray([v for v in values if v is not None], dtype=np.float64)
    array = array[np.isfinite(array)]
    n = int(array.size)
    if n == 0:
        return {"mean": None, "ci95": None, "std": None, "n": 0}
    std = float(array.std(ddof=1)) if n > 1 else 0.0
    half = t975(n - 1) * std / math.sqrt(n) if n > 1 else 0.0
    return {"mean": float(array.mean()), "ci95": half, "std": std, "n": n}


def summarise(
    rows: Sequence[Mapping[str, Any]],
    metrics: Sequence[str],
    policies: Sequence[str] = (),
    sweep: Sequence[str] = (),
    known: Mapping[str, Sequence[Any]] | None = None,
) -> list[dict[str, Any]]:
    """One entry per (policy, n_agents, sigma, values of the swept fields ``sweep``): trial
    count and ``mean_ci`` of each metric (and ``"sweep": {field: value}`` in a sweep).

    Entries are ordered by setting (swept values in the order of ``known``, the study's, then
    ascending), then by policy in the order of ``policies`` (others after them, in the order
    they appear in ``rows``).
    """
    groups: dict[Group, list[Mapping[str, Any]]] = {}
    for row in rows:
        key = (row["policy"], row["n_agents"], row["sigma"], row_point(row, sweep))
        groups.setdefault(key, []).append(row)
    rank = {p: k for k, p in enumerate(dict.fromkeys([*policies, *(r["policy"] for r in rows)]))}
    ranks = point_ranks((g[3] for g in groups), known)
    out = []
    for (policy, n, sigma, point), members in sorted(
        groups.items(), key=lambda g: (g[0][1], g[0][2], ranks[g[0][3]], rank[g[0][0]])
    ):
        stats = {m: mean_ci(r.get(m, math.nan) for r in members) for m in [*metrics, SECONDS]}
        entry: dict[str, Any] = {"policy": policy, "n_agents": n, "sigma": sigma}
        if sweep:
            entry["sweep"] = point_values(point)
        entry.update(trials=len(members), metrics=stats)
        out.append(entry)
    return out


#: Columns of the printed summary table: metric name and header.
TABLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("mean_uncertainty", "M'[eta]"),
    ("uncertainty_variance", "Var"),
    ("agent_collisions", "collisions"),
    ("coverage", "coverage"),
    ("targets_detected", "targets"),
)


def _format(stat: Mapping[str, Any]) -> str:
    if stat.get("mean") is None:
        return "-"
    return f"{stat['mean']:.3f} ± {stat['ci95']:.3f}"


def summary_table(results: Sequence[Mapping[str, Any]]) -> str:
    """A markdown table: one row per policy and setting (and swept values), mean ± 95% CI of
    the key metrics."""
    fields = list(results[0].get("sweep", {})) if results else []
    header = ["policy", "n", "sigma", *fields, "trials", *(h for _, h in TABLE_COLUMNS)]
    lines = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" for _ in header) + "|",
    ]
    for entry in results:
        cells = [
            entry["policy"],
            str(entry["n_agents"]),
            f"{entry['sigma']:g}",
            *(show_value(entry["sweep"][f]) for f in fields),
            str(entry["trials"]),
        ]
        cells += [_format(entry["metrics"].get(m, {})) for m, _ in TABLE_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as JSON (NaN as null) atomically."""
    partial = path.with_suffix(path.suffix + ".partial")
    partial.write_text(json.dumps(_clean(data), indent=2) + "\n")
    os.replace(partial, path)


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        return _clean(value.item())
    return value
