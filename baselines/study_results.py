"""Storage and statistics of a study run by ``compare.py``: what is on disk, and how to read it.

An output folder holds:

``study.json``
    What defines the worlds (``seed``, ``steps``, ``preset``, ``overrides``) and what was asked
    (``policies``, ``agents``, ``sigma``, ``trials``); a rerun into the same folder must agree on
    the first four.
``trials.csv``
    One row per finished trial, appended as trials finish: ``policy, n_agents, sigma, trial,
    seed``, every metric of ``env.core.metrics()`` (NaN written ``nan``: e.g.
    ``time_to_all_detected`` when not every target was found), and ``seconds`` (the episode's
    wall time, the one column that is not reproducible). A rerun skips the trials found here
    (and in the series store); a row written twice (an interrupted flush) is read once.
``series/<policy>__n<n>__sigma<sigma>.npz``
    Per setting: ``trial`` (T,), ``seed`` (T,), ``time`` (S,) and per trial ``mean_uncertainty``,
    ``total_target_strength``, ``coverage`` (T, S, float16, every ``stride``-th step) and
    ``cell_mean_uncertainty``, ``cell_uncertainty_variance`` (T, ny * nx, float32, row-major as
    ``own_map``); plus ``grid`` (nx, ny), ``policy``, ``n_agents``, ``sigma``, ``stride``.
``summary.json``
    ``{"study": ..., "confidence": 0.95, "metrics": [...], "results": [{"policy", "n_agents",
    "sigma", "trials", "metrics": {name: {"mean", "ci95", "std", "n"}}}]}``; ``ci95`` is the
    half-width of the Student-t 95% interval over the ``n`` trials with a finite value.
"""

from __future__ import annotations

import csv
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
    "mean_ci",
    "read_rows",
    "summarise",
    "summary_table",
]

#: Columns that identify a trial, first in every CSV row.
KEY_COLUMNS: tuple[str, ...] = ("policy", "n_agents", "sigma", "trial", "seed")
#: Time series kept per trial (from ``env.core.time_series()``).
SERIES_NAMES: tuple[str, ...] = ("mean_uncertainty", "total_target_strength", "coverage")
#: Per-cell arrays kept per trial.
CELL_NAMES: tuple[str, ...] = ("cell_mean_uncertainty", "cell_uncertainty_variance")
#: The wall-time column, last in every row.
SECONDS = "seconds"

TrialKey = tuple[str, int, float, int]
Group = tuple[str, int, float]


def trial_key(policy: str, n_agents: int, sigma: float, trial: int) -> TrialKey:
    return (str(policy), int(n_agents), float(sigma), int(trial))


class TrialCsv:
    """``trials.csv``: appended one row per finished trial, flushed at once."""

    def __init__(self, path: Path, metrics: Sequence[str]) -> None:
        self.path = path
        self.columns = [*KEY_COLUMNS, *metrics, SECONDS]
        if path.exists() and path.stat().st_size > 0:
            with path.open(newline="") as f:
                header = next(csv.reader(f), [])
            if header != self.columns:
                raise ValueError(
                    f"{path} has columns {header}, but this build of coopsearch_env reports "
                    f"{self.columns}; write to another --out"
                )
            self._file = path.open("a", newline="")
        else:
            self._file = path.open("w", newline="")
            csv.writer(self._file).writerow(self.columns)
            self._file.flush()
        self._writer = csv.writer(self._file)

    def append(self, row: Mapping[str, Any]) -> None:
        self._writer.writerow([_cell(row.get(c, math.nan)) for c in self.columns])
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _cell(value: Any) -> Any:
    if isinstance(value, float):
        return repr(value)  # round-trips exactly; NaN as "nan"
    return value


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of ``trials.csv``, typed, one per trial (the last copy of a repeated one)."""
    if not path.exists():
        return []
    rows: dict[TrialKey, dict[str, Any]] = {}
    with path.open(newline="") as f:
        for raw in csv.DictReader(f):
            if None in raw or any(v is None for v in raw.values()):
                continue  # a line cut short by an interruption
            try:
                row: dict[str, Any] = {k: float(v) for k, v in raw.items() if k not in KEY_COLUMNS}
                row.update(
                    policy=raw["policy"],
                    n_agents=int(raw["n_agents"]),
                    sigma=float(raw["sigma"]),
                    trial=int(raw["trial"]),
                    seed=int(raw["seed"]),
                )
            except (KeyError, ValueError):
                continue
            rows[trial_key(row["policy"], row["n_agents"], row["sigma"], row["trial"])] = row
    return list(rows.values())


def series_file(folder: Path, policy: str, n_agents: int, sigma: float) -> Path:
    """Where the series of one (policy, setting) live."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", policy)
    if safe != policy:  # two labels that clean up alike must not share a file
        safe += "-" + format(abs(hash_text(policy)), "x")[:8]
    return folder / f"{safe}__n{n_agents}__sigma{sigma:g}.npz"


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

    def load(self, policy: str, n_agents: int, sigma: float) -> dict[int, dict[str, Any]]:
        """The stored trials of one setting (reads its files on first use)."""
        group = (policy, int(n_agents), float(sigma))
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
                trials = {}
                for k, trial in enumerate(npz["trial"].tolist()):
                    record = {n: npz[n][k] for n in (*SERIES_NAMES, *CELL_NAMES)}
                    record["seed"] = int(npz["seed"][k])
                    trials[int(trial)] = record
        except (OSError, ValueError, KeyError, EOFError):
            return  # unreadable (cut short): its trials run again
        self._meta[group] = meta
        self._data[group].update(trials)

    def add_chunk(self, items: Sequence[Mapping[str, Any]]) -> None:
        """Keep the ``{"row", "series"}`` items of one finished chunk (one policy and setting)
        and write them as a part file."""
        if not items:
            return
        first = items[0]["row"]
        group = (str(first["policy"]), int(first["n_agents"]), float(first["sigma"]))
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

    def consolidate(self) -> None:
        """Merge the part files into one ``.npz`` per setting (then delete the parts)."""
        for group in sorted(self._merged):
            main = series_file(self.folder, *group)
            self._write(main, group, self._data[group], compress=True)
            for part in self.parts.glob(main.stem + ".part-*.npz"):
                part.unlink()
        self._merged.clear()
        if self.parts.exists() and not any(self.parts.iterdir()):
            self.parts.rmdir()

    def _write(
        self, path: Path, group: Group, trials: Mapping[int, Any], compress: bool = False
    ) -> None:
        order = sorted(trials)
        meta = self._meta[group]
        arrays = {n: np.stack([trials[t][n] for t in order]) for n in (*SERIES_NAMES, *CELL_NAMES)}
        partial = path.with_name(path.stem + ".partial.npz")
        save = np.savez_compressed if compress else np.savez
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
            **arrays,
        )
        os.replace(partial, path)

    def groups(self) -> list[Group]:
        """Every (policy, n_agents, sigma) with stored series."""
        found = set(self._data)
        paths = [*self.folder.glob("*.npz"), *self.parts.glob("*.npz")]
        for path in paths:
            if path.name.endswith(".partial.npz"):
                continue
            try:
                with np.load(path) as npz:
                    found.add((str(npz["policy"]), int(npz["n_agents"]), float(npz["sigma"])))
            except (OSError, ValueError, KeyError, EOFError):
                continue
        return sorted(found)

    def time(self, policy: str, n_agents: int, sigma: float) -> np.ndarray | None:
        self.load(policy, n_agents, sigma)
        meta = self._meta.get((policy, int(n_agents), float(sigma)))
        return None if meta is None else meta["time"]

    def stacked(self, policy: str, n_agents: int, sigma: float, name: str) -> np.ndarray | None:
        """``(trials, ...)`` float64 array of one series or cell array, ``None`` if absent."""
        trials = self.load(policy, n_agents, sigma)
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
    rows: Sequence[Mapping[str, Any]], metrics: Sequence[str], policies: Sequence[str] = ()
) -> list[dict[str, Any]]:
    """One entry per (policy, n_agents, sigma): trial count and ``mean_ci`` of each metric.

    Entries are ordered by setting, then by policy in the order of ``policies`` (others after
    them, in the order they appear in ``rows``).
    """
    groups: dict[Group, list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["policy"], row["n_agents"], row["sigma"]), []).append(row)
    rank = {p: k for k, p in enumerate(dict.fromkeys([*policies, *(r["policy"] for r in rows)]))}
    out = []
    for (policy, n, sigma), members in sorted(
        groups.items(), key=lambda g: (g[0][1], g[0][2], rank[g[0][0]])
    ):
        stats = {m: mean_ci(r.get(m, math.nan) for r in members) for m in [*metrics, SECONDS]}
        out.append(
            {
                "policy": policy,
                "n_agents": n,
                "sigma": sigma,
                "trials": len(members),
                "metrics": stats,
            }
        )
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
    """A markdown table: one row per policy and setting, mean ± 95% CI of the key metrics."""
    header = ["policy", "n", "sigma", "trials", *(h for _, h in TABLE_COLUMNS)]
    lines = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" for _ in header) + "|",
    ]
    for entry in results:
        cells = [
            entry["policy"],
            str(entry["n_agents"]),
            f"{entry['sigma']:g}",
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
