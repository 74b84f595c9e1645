"""The report's figures as PNG files (matplotlib, Agg backend, no display needed).

Each function draws one figure from plain data and writes it to `path`; none
reads run directories, so the figures can be redrawn from any source.

Every figure is drawn in one fixed style, whatever a matplotlibrc or an earlier caller set:
matplotlib's own defaults plus STYLE (a font that ships with matplotlib, a fixed dpi), at a fixed
size per figure, and written without the PNG's "Software" note (matplotlib's version). So the
same data gives the same pixels on every machine with the same matplotlib, and nearly the same
with another one: the shipped images in docs/img are compared with what `swarmevo images` draws
today by their pixels (analysis/offline/pictures.py).
"""

from __future__ import annotations

import functools
import textwrap
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import ParamSpec, TypeVar

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DPI = 110
STYLE = {
    "font.family": "DejaVu Sans",  # bundled with matplotlib: the same glyphs on every machine
    "mathtext.fontset": "dejavusans",
    "savefig.dpi": DPI,
    "svg.hashsalt": "swarmevo",  # fixed ids, should a figure ever be written as SVG
}
"""rcParams every figure is drawn with, on top of matplotlib's defaults."""
METADATA = {"Software": None}
"""PNG text chunks: none naming the matplotlib version, so a redraw differs only where pixels do."""

P = ParamSpec("P")
R = TypeVar("R")


def styled(draw: Callable[P, R]) -> Callable[P, R]:
    """`draw` run with matplotlib's defaults and STYLE, the caller's rcParams restored after."""
    @functools.wraps(draw)
    def in_style(*args: P.args, **kwargs: P.kwargs) -> R:
        with matplotlib.rc_context():
            matplotlib.rcdefaults()
            matplotlib.rcParams.update(STYLE)
            return draw(*args, **kwargs)
    return in_style


def _save(fig, path: Path) -> None:
    """Write the figure (fixed dpi, no version note) and free it."""
    fig.savefig(path, dpi=DPI, metadata=METADATA)
    plt.close(fig)


Curve = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _wrap(title: str, width: int) -> str:
    """A long title on several lines, so it is never cut at the figure's edge."""
    return textwrap.fill(title, width, break_on_hyphens=False)


def _finish(fig, ax, title: str, path: Path) -> None:
    """Title, grid and legend of a one-axes figure, then write it and free it."""
    ax.set_title(_wrap(title, 60))
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    _save(fig, path)


def median_curve(runs: Sequence[np.ndarray]) -> Curve:
    """(generations, median, Q1, Q3) of F_s over runs, per generation.

    Runs may differ in length: a generation is kept while at least half of
    the runs have it, and its statistics use the runs that have it.
    """
    lengths = np.array([len(r) for r in runs])
    if lengths.size == 0 or lengths.max() == 0:
        empty = np.zeros(0)
        return empty, empty, empty, empty
    kept = int(np.sort(lengths)[::-1][(lengths.size - 1) // 2])  # longest G with >= half the runs
    table = np.full((lengths.size, kept), np.nan)
    for i, run in enumerate(runs):
        n = min(len(run), kept)
        table[i, :n] = run[:n]
    q1, median, q3 = np.nanpercentile(table, [25, 50, 75], axis=0)
    return np.arange(kept), median, q1, q3


@styled
def fitness_curves(series: Mapping[str, Sequence[np.ndarray]], path: Path, title: str) -> None:
    """Median F_s per generation per selection method, with its inter-quartile band."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for selection, runs in series.items():
        generations, median, q1, q3 = median_curve(runs)
        if generations.size == 0:
            continue
        (line,) = ax.plot(generations, median, label=f"{selection} (n={len(runs)})", lw=1.4)
        ax.fill_between(generations, q1, q3, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel("generation")
    ax.set_ylabel("swarm fitness $F_s$ (median, IQR band)")
    _finish(fig, ax, title, path)


@styled
def measure_boxes(
    values: Mapping[str, Mapping[str, Sequence[float]]],
    not_significant: Mapping[str, Sequence[tuple[str, str]]],
    path: Path,
    title: str,
) -> None:
    """Box plots of each measure per selection method, one panel per measure.

    `values[measure][selection]` are the runs' values; `not_significant[measure]`
    lists the pairs of methods whose difference is not significant, drawn as
    brackets labelled "n.s." above the boxes.
    """
    measures = list(values)
    fig, axes = plt.subplots(1, len(measures), figsize=(3.2 * len(measures), 4.2), squeeze=False)
    for ax, measure in zip(axes[0], measures, strict=True):
        selections = list(values[measure])
        data = [np.asarray(values[measure][s], dtype=float) for s in selections]
        ax.boxplot(data, tick_labels=selections)
        ax.set_title(measure)
        ax.tick_params(axis="x", labelrotation=30, labelsize="small")
        _brackets(ax, selections, data, not_significant.get(measure, ()))
    fig.suptitle(_wrap(title, 110))
    fig.tight_layout()
    _save(fig, path)


def _brackets(ax, selections: list[str], data: list[np.ndarray], pairs) -> None:
    """Draw one stacked bracket per pair, above every box."""
    filled = [d for d in data if d.size]
    if not pairs or not filled:
        return
    low = min(float(d.min()) for d in filled)
    top = max(float(d.max()) for d in filled)
    step = (top - low) * 0.08 or 1.0
    for level, (a, b) in enumerate(pairs, start=1):
        x1, x2 = selections.index(a) + 1, selections.index(b) + 1
        y = top + level * step
        ax.plot([x1, x1, x2, x2], [y - step * 0.3, y, y, y - step * 0.3], color="0.3", lw=0.8)
        ax.text((x1 + x2) / 2, y, "n.s.", ha="center", va="bottom", fontsize="x-small")
    ax.set_ylim(top=top + (len(pairs) + 1) * step)


LOG_SPAN = 20
"""Numeric levels spanning more than this factor (burst lengths, periods) are drawn on a
logarithmic axis."""


def _levels_axis(ax, levels: Sequence[object]) -> np.ndarray:
    """x positions of a varied key's levels: numeric levels on a numeric axis (logarithmic when
    they span more than LOG_SPAN), others (names, booleans) evenly in their given order."""
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in levels)
    x = np.array(levels, dtype=float) if numeric else np.arange(len(levels), dtype=float)
    if not numeric:
        ax.set_xticks(x, [str(v).lower() for v in levels])
    elif x.min() > 0 and x.max() / x.min() > LOG_SPAN:
        ax.set_xscale("log")
    return x


@styled
def measures_against(
    points: Mapping[str, Mapping[str, Mapping[object, Sequence[float]]]], path: Path, title: str,
    key: str,
) -> None:
    """Each measure against the levels of one config key, one line per selection method: the
    median over runs with the inter-quartile range as error bars, a panel per measure.

    `points[measure][selection][level]` are the runs' values at that level, placed by
    _levels_axis.
    """
    measures = list(points)
    fig, axes = plt.subplots(1, len(measures), figsize=(3.4 * len(measures), 4.0), squeeze=False)
    for ax, measure in zip(axes[0], measures, strict=True):
        for selection, by_level in points[measure].items():
            levels = list(by_level)
            x = _levels_axis(ax, levels)
            q1, median, q3 = np.array([np.percentile(by_level[v], [25, 50, 75]) for v in levels]).T
            ax.errorbar(x, median, yerr=[median - q1, q3 - median], marker="o", capsize=3,
                        label=selection)
        ax.set_title(measure)
        ax.set_xlabel(key)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("median, IQR")
    axes[0][-1].legend(fontsize="small")
    fig.suptitle(_wrap(title, 110))
    fig.tight_layout()
    _save(fig, path)


@styled
def pressure_by_size(
    sizes: Mapping[str, Sequence[int]], realised: Mapping[str, tuple[np.ndarray, np.ndarray]],
    promised: Mapping[str, np.ndarray], path: Path, title: str,
) -> None:
    """Left: how often each local population size n occurred, per method. Right: the share of
    selections that chose a fittest entry at each n, as the operator's formula promises (line)
    and as the runs realised it (markers, where at least 20 selections had that n).

    `sizes[method]` are the n of every selection; `realised[method]` = (n values, share);
    `promised[method]` = P(best) at the same n values (NaN where the method has no formula).
    """
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.0))
    for method, n in sizes.items():
        n = np.asarray(n)
        top = int(n.max()) if n.size else 1
        values = np.arange(1, top + 1)
        share = np.array([(n == v).mean() for v in values]) if n.size else np.zeros(top)
        (line,) = left.plot(values, share, marker=".", label=method)
        at, got = realised[method]
        right.plot(at, promised[method], color=line.get_color(), lw=1.2)
        right.plot(at, got, color=line.get_color(), marker="o", ls="none", ms=4, label=method)
    left.set_xlabel("local population size n (own genome included)")
    left.set_ylabel("share of selections")
    left.grid(alpha=0.3)
    left.legend(fontsize="small")
    right.set_xlabel("local population size n")
    right.set_ylabel("P(a fittest entry is chosen)")
    right.set_ylim(-0.02, 1.02)
    right.grid(alpha=0.3)
    right.legend(fontsize="small", title="markers: realised; lines: formula",
                 title_fontsize="x-small", loc="center right")
    fig.suptitle(_wrap(title, 110))
    fig.tight_layout()
    _save(fig, path)


def moving_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Centred moving mean over `window` points (odd); at the ends, over the part that exists.
    NaN points are left out of every mean."""
    values = np.asarray(values, dtype=float)
    half = max(window, 1) // 2
    finite = np.isfinite(values)
    total = np.concatenate([[0.0], np.cumsum(np.where(finite, values, 0.0))])
    count = np.concatenate([[0], np.cumsum(finite)])
    at = np.arange(values.size)
    low, high = np.maximum(at - half, 0), np.minimum(at + half + 1, values.size)
    n = count[high] - count[low]
    return np.where(n > 0, (total[high] - total[low]) / np.maximum(n, 1), np.nan)


@styled
def selection_curves(
    series: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]], path: Path, title: str,
    window: int,
) -> None:
    """Selection S (left) and transmission T (right) of fitness per generation, one line per
    selection method: faint per generation, bold a centred moving mean over `window`.

    `series[method]` = (generations, S, T), each the mean over the method's runs.
    """
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.0), sharex=True)
    for method, (generations, *parts) in series.items():
        for ax, values in zip(axes, parts, strict=True):
            (line,) = ax.plot(generations, values, lw=0.6, alpha=0.35)
            ax.plot(generations, moving_mean(values, window), color=line.get_color(), lw=1.5,
                    label=method)
    for ax, name in zip(axes, ("selection S = cov(w, f) / mean(w)",
                               "transmission T = E(w δf) / mean(w)"), strict=True):
        ax.axhline(0.0, color="0.4", lw=0.8)
        ax.set_xlabel("generation (cohort)")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle(_wrap(f"{title} (faint: per generation; bold: moving mean over {window})", 110))
    fig.tight_layout()
    _save(fig, path)


@styled
def pools_against(
    points: Mapping[str, Mapping[str, Mapping[object, float]]], panels: Mapping[str, str],
    path: Path, title: str, key: str,
) -> None:
    """One value per method and level against the levels of one config key, a panel per
    quantity (`points[quantity][selection][level]`, `panels[quantity]` its label), the levels
    placed as in measures_against."""
    shown = [q for q in panels if any(points[q].values())]
    fig, axes = plt.subplots(1, len(shown), figsize=(3.4 * len(shown), 4.0), squeeze=False)
    for ax, quantity in zip(axes[0], shown, strict=True):
        for selection, by_level in points[quantity].items():
            levels = list(by_level)
            if not levels:
                continue
            ax.plot(_levels_axis(ax, levels), [by_level[v] for v in levels], marker="o",
                    label=selection)
        ax.set_title(panels[quantity])
        ax.set_xlabel(key)
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize="small")
    fig.suptitle(_wrap(title, 110))
    fig.tight_layout()
    _save(fig, path)
