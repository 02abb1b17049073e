"""The paper's figures and collision table, drawn from a study's saved results.

Into ``<out>/figures``:

``mean_uncertainty_idc.png``
    IDC: mean cell uncertainty over time, one line per team size (the lowest sigma run).
``target_strength_idc.png``
    IDC: total target strength ``T(t)`` over time for the smallest and the largest team
    (the paper: n = 6 and 10).
``idc_vs_random.png``
    Mean uncertainty over time, IDC against random (and the other policies run), one panel
    per team size. A policy whose curve is exactly an earlier one's (``learned-hybrid``,
    which always plans, draws IDC's) is drawn dashed over it and says so in the legend; the
    sensitivity figures below do the same.
``cell_mean_uncertainty_sigma.png`` / ``cell_variance_sigma.png``
    IDC: the distribution over cells of each cell's time mean ``M[eta]`` (and time variance)
    of uncertainty, averaged over trials, one box per sigma, one panel per team size.
``collisions.md``
    Mean agent-agent collisions per trial (± 95% CI), one row per policy, one column per
    setting and one over all settings (the paper: IDC 0.7, random 6).

In a ``--sweep`` study the five figures above are drawn once per combination of swept values,
into ``<out>/figures/<field>=<value>[__<field>=<value>...]/``; ``collisions.md`` has a column
per setting and swept values, and for each swept field there are also:

``sensitivity_<field>.png``
    M'[eta] (the time mean of the mean cell uncertainty) with its 95% CI error bars against
    the field's value, one line per policy, one panel per team size (one row of panels per
    sigma and value of the other swept fields).
``sensitivity_<field>.md``
    The same as tables: M'[eta] and agent-agent collisions per trial (mean ± 95% CI), one row
    per policy and setting, one column per value of the field.

Lines are means over trials with their 95% confidence band. A figure whose policies or
settings were not run is skipped, with the reason returned.

While a study runs, :class:`EarlyFigures` draws each of the five series figures as soon as
the groups it reads (:func:`figure_inputs`) are finished, from the same series and so into
the same file; :func:`make_figures` then draws only the rest.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import study_results as results

__all__ = ["EarlyFigures", "figure_inputs", "make_figures"]

FOCUS = "idc"


def make_figures(
    folder: Path,
    rows: Sequence[Mapping[str, Any]],
    store: results.SeriesStore,
    policies: Sequence[str] = (),
    sweep: Mapping[str, Sequence[Any]] | None = None,
    drawn: Mapping[Path, Path | str] | None = None,
) -> tuple[list[Path], list[str]]:
    """Draw every figure the results allow; returns the files written and the reasons for
    the figures skipped. The collision table lists ``policies`` first, in that order.

    ``sweep`` maps the swept fields of the rows (in the order of their CSV columns) to their
    values in the study's order (which the figures and tables follow; others after them).
    ``drawn`` holds the series figures already drawn from these results
    (:attr:`EarlyFigures.drawn`: the file, or why it was skipped); they are not drawn again.
    """
    import matplotlib

    matplotlib.use("Agg")

    sweep = dict(sweep or {})
    drawn = drawn or {}
    folder.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    skipped: list[str] = []
    everything = store.groups()
    points = {g[3] for g in everything} | {results.row_point(r, list(sweep)) for r in rows}
    points = points or {()}  # nothing stored: the figures say why they are skipped
    ranks = results.point_ranks(points, sweep)
    for point in sorted(points, key=lambda p: ranks[p]):
        view = _PointView(store, point)
        groups = [g[:3] for g in everything if g[3] == point]
        where = series_folder(folder, point)
        where.mkdir(parents=True, exist_ok=True)
        for name, _, _ in SERIES_FIGURES:
            path = where / name
            figure = drawn[path] if path in drawn else draw_series_figure(path, groups, view)
            if isinstance(figure, str):
                skipped.append(f"{where.name}/{name}: {figure}" if point else f"{name}: {figure}")
            else:
                written.append(figure)
    collisions = folder / "collisions.md"
    collisions.write_text(collision_table(rows, policies, sweep) + "\n")
    written.append(collisions)
    for field in sweep:
        figure = folder / f"sensitivity_{field}.png"
        drawn_figure = sensitivity_figure(figure, rows, field, policies, sweep)
        if isinstance(drawn_figure, str):
            skipped.append(f"{figure.name}: {drawn_figure}")
        else:
            written.append(figure)
        table = folder / f"sensitivity_{field}.md"
        table.write_text(sensitivity_table(rows, field, policies, sweep) + "\n")
        written.append(table)
    return written, skipped


def series_folder(folder: Path, point: results.Point) -> Path:
    """Where the series figures of one sweep point go (``folder`` itself without a sweep)."""
    return folder / results.point_slug(point) if point else folder


class EarlyFigures:
    """The series figures of a study, each drawn while the trials still run, as soon as the
    groups it reads (:func:`figure_inputs`) have all their trials: the figures then share the
    cores with the trials instead of running alone, on one core, after the last trial.

    ``groups``: every (policy, n_agents, sigma, point) the store will hold when the study
    ends (what :func:`make_figures` then finds: the stored groups and those still to run);
    ``pending``: the trials each of them still waits for. A figure is drawn from exactly the
    series it would be drawn from at the end, so it is the same file.
    """

    def __init__(
        self,
        folder: Path,
        store: results.SeriesStore,
        groups: Iterable[results.Group],
        pending: Mapping[results.Group, int],
    ) -> None:
        self.store = store
        self.pending = {g: n for g, n in pending.items() if n > 0}
        every = sorted(set(groups) | set(self.pending))
        #: The figures drawn so far: the file, or why it was skipped.
        self.drawn: dict[Path, Path | str] = {}
        self._todo: list[tuple[Path, results.Point, Groups, set[results.Group]]] = []
        for point in dict.fromkeys(g[3] for g in every):
            at_point = [g[:3] for g in every if g[3] == point]
            where = series_folder(folder, point)
            for name, _, _ in SERIES_FIGURES:
                inputs = {(*g, point) for g in figure_inputs(name, at_point)}
                self._todo.append((where / name, point, at_point, inputs))

    def finished(self, group: results.Group, trials: int) -> bool:
        """Count ``trials`` more finished trials of ``group``; returns whether it has them all
        now (then the figures that were waiting for it can be drawn: :meth:`draw_ready`)."""
        if group not in self.pending:
            return False
        self.pending[group] -= trials
        if self.pending[group] > 0:
            return False
        del self.pending[group]
        return True

    def draw_ready(self) -> list[Path]:
        """Draw every figure whose groups have all their trials; returns the files drawn."""
        ready = [job for job in self._todo if not job[3] & self.pending.keys()]
        if not ready:
            return []
        import matplotlib

        matplotlib.use("Agg")
        self._todo = [job for job in self._todo if job[3] & self.pending.keys()]
        files = []
        for path, point, groups, _ in ready:
            self.drawn[path] = draw_series_figure(path, groups, _PointView(self.store, point))
            if not isinstance(self.drawn[path], str):
                files.append(path)
        return files


class _PointView:
    """The series of one sweep point, read like a store without sweeps."""

    def __init__(self, store: results.SeriesStore, point: results.Point) -> None:
        self.store, self.point = store, point

    def stacked(self, policy: str, n: int, sigma: float, name: str) -> np.ndarray | None:
        return self.store.stacked(policy, n, sigma, name, point=self.point)

    def time(self, policy: str, n: int, sigma: float) -> np.ndarray | None:
        return self.store.time(policy, n, sigma, point=self.point)


def draw_series_figure(path: Path, groups: Groups, store: _PointView) -> Path | str:
    """Draw the series figure named ``path.name`` (one of :data:`SERIES_FIGURES`) of one sweep
    point (or of a study without) into ``path``; returns it, or why the figure is skipped."""
    import matplotlib.pyplot as plt

    draw = next(d for name, d, _ in SERIES_FIGURES if name == path.name)
    figure = draw(groups, store)
    if isinstance(figure, str):
        return figure
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


Groups = Sequence[tuple[str, int, float]]


#: How a line that coincides with one drawn before it is drawn over it: dashed, so that both
#: show (a hybrid that always plans draws exactly IDC's line).
SAME_STYLE: dict[str, Any] = {"linestyle": (0, (4, 3)), "linewidth": 1.6}


def _band(
    ax: Any,
    time: np.ndarray,
    values: np.ndarray,
    label: str,
    note: str = "",
    band: bool = True,
    **style: Any,
) -> None:
    """Mean line and 95% CI band (``band=False``: the line alone) of ``values`` (trials,
    steps); ``note`` ends the label."""
    mean = values.mean(axis=0)
    n = len(values)
    half = np.zeros_like(mean)
    if n > 1:
        half = results.t975(n - 1) * values.std(axis=0, ddof=1) / math.sqrt(n)
    (line,) = ax.plot(time, mean, label=f"{label} ({n} trials{note})", **style)
    if band:
        ax.fill_between(time, mean - half, mean + half, color=line.get_color(), alpha=0.2)


def _same_as(drawn: Sequence[tuple[str, Any]], values: Any) -> str | None:
    """The first label in ``drawn`` (``(label, values)`` pairs) whose values equal
    ``values`` exactly, if any."""
    for label, other in drawn:
        if np.shape(other) == np.shape(values) and np.array_equal(other, values):
            return label
    return None


def _curve(
    ax: Any,
    store: _PointView,
    key: tuple[str, int, float],
    name: str,
    label: str,
    **style: Any,
) -> None:
    """Draw series ``name`` of one (policy, n, sigma) if it was stored."""
    values = store.stacked(*key, name)
    time = store.time(*key)
    if values is not None and time is not None:
        _band(ax, time, values, label, **style)


def _sigmas(groups: Groups, policy: str, n: int) -> list[float]:
    return sorted(s for p, m, s in groups if p == policy and m == n)


def _teams(groups: Groups, policy: str) -> list[int]:
    return sorted({n for p, n, _ in groups if p == policy})


def _uncertainty_by_team(groups: Groups, store: _PointView) -> Any:
    import matplotlib.pyplot as plt

    teams = _teams(groups, FOCUS)
    if not teams:
        return f"no {FOCUS!r} results"
    figure, ax = plt.subplots(figsize=(6.4, 4.2))
    for n in teams:
        sigma = _sigmas(groups, FOCUS, n)[0]
        label = f"n = {n}, sigma = {sigma:g}"
        _curve(ax, store, (FOCUS, n, sigma), "mean_uncertainty", label)
    ax.set(xlabel="time (s)", ylabel="mean cell uncertainty", title="IDC: mean uncertainty")
    ax.grid(alpha=0.3)
    ax.legend()
    return figure


def _target_strength(groups: Groups, store: _PointView) -> Any:
    import matplotlib.pyplot as plt

    teams = _teams(groups, FOCUS)
    if not teams:
        return f"no {FOCUS!r} results"
    figure, ax = plt.subplots(figsize=(6.4, 4.2))
    for n in sorted({teams[0], teams[-1]}):
        sigma = _sigmas(groups, FOCUS, n)[0]
        label = f"n = {n}, sigma = {sigma:g}"
        _curve(ax, store, (FOCUS, n, sigma), "total_target_strength", label)
    ax.set(xlabel="time (s)", ylabel="total target strength T(t)")
    ax.set_title("IDC: total target strength")
    ax.grid(alpha=0.3)
    ax.legend()
    return figure


def _idc_against_random(groups: Groups, store: _PointView) -> Any:
    import matplotlib.pyplot as plt

    teams = sorted(set(_teams(groups, FOCUS)) & set(_teams(groups, "random")))
    if not teams:
        return "needs 'idc' and 'random' results for the same team size"
    policies = [FOCUS, "random", *sorted({p for p, _, _ in groups} - {FOCUS, "random"})]
    figure, axes = plt.subplots(1, len(teams), figsize=(5.2 * len(teams), 4.2), squeeze=False)
    for ax, n in zip(axes[0], teams, strict=True):
        sigma = _sigmas(groups, FOCUS, n)[0]
        drawn: list[tuple[str, np.ndarray]] = []
        for policy in policies:
            values = store.stacked(policy, n, sigma, "mean_uncertainty")
            time = store.time(policy, n, sigma)
            if values is None or time is None:
                continue
            style: dict[str, Any] = {"linewidth": 2.0 if policy in (FOCUS, "random") else 1.0}
            twin = _same_as(drawn, values.mean(axis=0))
            note = ""
            if twin is not None:  # dashed over the line it coincides with (and its band)
                style.update(SAME_STYLE)
                note = f"; the same curve as {twin}"
            _band(ax, time, values, policy, note, band=twin is None, **style)
            drawn.append((policy, values.mean(axis=0)))
        ax.set(xlabel="time (s)", ylabel="mean cell uncertainty")
        ax.set_title(f"n = {n}, sigma = {sigma:g}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return figure


def _per_sigma(groups: Groups, store: _PointView, name: str, label: str) -> Any:
    import matplotlib.pyplot as plt

    teams = _teams(groups, FOCUS)
    if not teams:
        return f"no {FOCUS!r} results"
    figure, axes = plt.subplots(1, len(teams), figsize=(4.2 * len(teams), 4.0), squeeze=False)
    for ax, n in zip(axes[0], teams, strict=True):
        sigmas, cells = [], []
        for sigma in _sigmas(groups, FOCUS, n):
            values = store.stacked(FOCUS, n, sigma, name)
            if values is not None:
                sigmas.append(sigma)
                cells.append(values.mean(axis=0))  # each cell's value, averaged over trials
        ax.boxplot(cells, showmeans=True)
        ax.set_xticks(range(1, len(sigmas) + 1), [f"{s:g}" for s in sigmas])
        ax.set(xlabel="sigma (m)", ylabel=label, title=f"IDC, n = {n}")
        ax.grid(alpha=0.3, axis="y")
    return figure


def _focus_inputs(groups: Groups) -> set[tuple[str, int, float]]:
    """What the IDC-only figures read: every (n, sigma) of IDC."""
    return {g for g in groups if g[0] == FOCUS}


def _against_inputs(groups: Groups) -> set[tuple[str, int, float]]:
    """What ``idc_vs_random.png`` reads: every policy at IDC's lowest sigma of each team
    size that both IDC and random ran."""
    teams = set(_teams(groups, FOCUS)) & set(_teams(groups, "random"))
    lowest = {n: _sigmas(groups, FOCUS, n)[0] for n in teams}
    return {g for g in groups if g[1] in lowest and g[2] == lowest[g[1]]}


#: The series figures drawn per sweep point, in order: file name, drawer (``(groups, store)
#: -> figure``, or why it is skipped) and the groups the drawer reads (``groups -> subset``),
#: which :class:`EarlyFigures` waits for.
SERIES_FIGURES: tuple[tuple[str, Any, Any], ...] = (
    ("mean_uncertainty_idc.png", _uncertainty_by_team, _focus_inputs),
    ("target_strength_idc.png", _target_strength, _focus_inputs),
    ("idc_vs_random.png", _idc_against_random, _against_inputs),
    (
        "cell_mean_uncertainty_sigma.png",
        lambda g, s: _per_sigma(g, s, "cell_mean_uncertainty", "M[eta] of a cell"),
        _focus_inputs,
    ),
    (
        "cell_variance_sigma.png",
        lambda g, s: _per_sigma(g, s, "cell_uncertainty_variance", "Var[eta] of a cell"),
        _focus_inputs,
    ),
)


def figure_inputs(name: str, groups: Groups) -> set[tuple[str, int, float]]:
    """The (policy, n, sigma) of ``groups`` whose series the figure ``name`` reads."""
    return next(reads for n, _, reads in SERIES_FIGURES if n == name)(groups)


def collision_table(
    rows: Sequence[Mapping[str, Any]],
    order: Sequence[str] = (),
    sweep: Mapping[str, Sequence[Any]] | None = None,
) -> str:
    """Markdown: mean agent-agent collisions per trial, per policy and setting (and values of
    the swept fields of ``sweep``, see :func:`make_figures`)."""
    fields = list(sweep or {})

    def setting(r: Mapping[str, Any]) -> tuple[int, float, results.Point]:
        return (r["n_agents"], r["sigma"], results.row_point(r, fields))

    ranks = results.point_ranks((setting(r)[2] for r in rows), sweep)
    settings = sorted({setting(r) for r in rows}, key=lambda k: (k[0], k[1], ranks[k[2]]))
    policies = _policies(rows, order)
    header = ["policy"]
    for n, s, point in settings:
        header.append(
            ", ".join([f"n={n}", f"sigma={s:g}", *filter(None, [results.point_label(point)])])
        )
    header.append("all")
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    by_policy: dict[str, list[float]] = {}
    by_cell: dict[tuple[str, tuple[int, float, results.Point]], list[float]] = {}
    for r in rows:  # one pass: a study has tens of thousands of rows
        by_policy.setdefault(r["policy"], []).append(r["agent_collisions"])
        by_cell.setdefault((r["policy"], setting(r)), []).append(r["agent_collisions"])
    for policy in policies:
        cells = [policy]
        for key in settings:
            cells.append(_mean_ci(by_cell.get((policy, key), [])))
        cells.append(_mean_ci(by_policy[policy]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _policies(rows: Sequence[Mapping[str, Any]], order: Sequence[str]) -> list[str]:
    present = {r["policy"] for r in rows}
    return [p for p in dict.fromkeys([*order, *(r["policy"] for r in rows)]) if p in present]


def _mean_ci(values: Sequence[float], digits: int = 2) -> str:
    stat = results.mean_ci(values)
    if stat["mean"] is None:
        return "-"
    return f"{stat['mean']:.{digits}f} ± {stat['ci95']:.{digits}f}"


# ------------------------------------------------------------------------------- sensitivity
#: What the sensitivity figure plots: the metric and its axis label.
SENSITIVITY_METRIC = ("mean_uncertainty", "M'[eta]")
#: The tables of ``sensitivity_<field>.md``: metric, title, decimals.
SENSITIVITY_TABLES = (
    ("mean_uncertainty", "M'[eta]", 3),
    ("agent_collisions", "agent-agent collisions per trial", 2),
)

Cell = tuple[str, int, float, results.Point]  # policy, n, sigma, the other swept fields


def _by_value(
    rows: Sequence[Mapping[str, Any]], field: str, sweep: Mapping[str, Sequence[Any]]
) -> tuple[list[str], dict[Cell, dict[str, list[Mapping[str, Any]]]]]:
    """The field's values (CSV texts) in order, and the rows per (policy, n, sigma, other
    swept values) and value of ``field``."""
    fields = list(sweep)
    others = [f for f in fields if f != field]
    values = results.value_order((results.sweep_cell(r[field]) for r in rows), sweep[field])
    cells: dict[Cell, dict[str, list[Mapping[str, Any]]]] = {}
    for r in rows:
        key = (r["policy"], r["n_agents"], r["sigma"], results.row_point(r, others))
        cells.setdefault(key, {}).setdefault(results.sweep_cell(r[field]), []).append(r)
    return values, cells


def _panels(
    cells: Mapping[Cell, Any], sweep: Mapping[str, Sequence[Any]], field: str
) -> tuple[list[int], list[tuple[float, results.Point]]]:
    """Panel columns (team sizes) and rows (sigma and the other swept values), in order."""
    ranks = results.point_ranks(
        (k[3] for k in cells), {f: v for f, v in sweep.items() if f != field}
    )
    teams = sorted({k[1] for k in cells})
    lines = sorted({(k[2], k[3]) for k in cells}, key=lambda x: (x[0], ranks[x[1]]))
    return teams, lines


def sensitivity_figure(
    path: Path,
    rows: Sequence[Mapping[str, Any]],
    field: str,
    order: Sequence[str],
    sweep: Mapping[str, Sequence[Any]],
) -> Path | str:
    """``sensitivity_<field>.png``: M'[eta] ± 95% CI against the field's value, one line per
    policy, one panel per team size (and row per sigma and other swept values)."""
    import matplotlib.pyplot as plt

    metric, label = SENSITIVITY_METRIC
    values, cells = _by_value(rows, field, sweep)
    if not values:
        return f"no rows with {field!r}"
    parsed = [results.sweep_value(t) for t in values]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in parsed)
    where = [float(v) for v in parsed] if numeric else list(range(len(values)))
    span = (max(where) - min(where)) or 1.0
    teams, lines = _panels(cells, sweep, field)
    policies = _policies(rows, order)
    figure, axes = plt.subplots(
        len(lines),
        len(teams),
        figsize=(max(6.4, 5.0 * len(teams)), 3.8 * len(lines)),
        squeeze=False,
    )
    for i, (sigma, point) in enumerate(lines):
        for j, n in enumerate(teams):
            ax = axes[i][j]
            drawn: list[tuple[str, list[float]]] = []
            for k, policy in enumerate(policies):
                by_value = cells.get((policy, n, sigma, point), {})
                xs, means, halves = [], [], []
                for x, text in zip(where, values, strict=True):
                    stat = results.mean_ci(r.get(metric, math.nan) for r in by_value.get(text, ()))
                    if stat["mean"] is not None:
                        # policies side by side around each value, so that their bars do not hide
                        xs.append(x + (k - (len(policies) - 1) / 2) * 0.012 * span)
                        means.append(stat["mean"])
                        halves.append(stat["ci95"])
                if xs:
                    style: dict[str, Any] = {}
                    twin = _same_as(drawn, means)
                    if twin is not None:  # dashed over the line it coincides with
                        style = {**SAME_STYLE, "marker": "s", "markersize": 4}
                    label = policy if twin is None else f"{policy} (the same as {twin})"
                    style = {"marker": "o", **style}
                    ax.errorbar(xs, means, yerr=halves, capsize=3, label=label, **style)
                    drawn.append((policy, means))
            title = ", ".join(
                filter(None, [f"n = {n}", f"sigma = {sigma:g}", results.point_label(point)])
            )
            ax.set_title(title)
            ax.set(xlabel=field, ylabel=label)
            if not numeric:
                ax.set_xticks(where, [results.show_value(v) for v in parsed])
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    figure.suptitle(f"{label} (mean ± 95% CI over trials) against {field}")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def sensitivity_table(
    rows: Sequence[Mapping[str, Any]],
    field: str,
    order: Sequence[str],
    sweep: Mapping[str, Sequence[Any]],
) -> str:
    """Markdown: M'[eta] and collisions (mean ± 95% CI) per policy and setting, one column
    per value of ``field``."""
    values, cells = _by_value(rows, field, sweep)
    teams, lines = _panels(cells, sweep, field)
    policies = _policies(rows, order)
    others = [f for f in sweep if f != field]
    shown = [results.show_value(results.sweep_value(t)) for t in values]
    header = ["policy", "n", "sigma", *others, "trials", *(f"{field}={v}" for v in shown)]
    out = []
    for metric, title, digits in SENSITIVITY_TABLES:
        out += [f"{title} (mean ± 95% CI over trials) against {field}", ""]
        out += ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
        for n in teams:
            for sigma, point in lines:
                for policy in policies:
                    by_value = cells.get((policy, n, sigma, point))
                    if not by_value:
                        continue
                    counts = sorted({len(by_value.get(t, ())) for t in values})
                    trials = str(counts[0]) if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
                    row = [policy, str(n), f"{sigma:g}"]
                    row += [results.show_value(v) for v in results.point_values(point).values()]
                    row.append(trials)
                    for text in values:
                        metrics = [r.get(metric, math.nan) for r in by_value.get(text, ())]
                        row.append(_mean_ci(metrics, digits))
                    out.append("| " + " | ".join(row) + " |")
        out.append("")
    return "\n".join(out).rstrip("\n")
