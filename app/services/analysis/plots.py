"""Plots of trials and sessions as SVG strings (matplotlib, Agg backend, no pyplot state).

Every function returns a complete SVG document; text is drawn as paths, so no font is needed to
view it. Empty input gives a figure that says so rather than an error.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from functools import cache
from typing import TYPE_CHECKING

import numpy as np

from app.core.gridworld import FREE, GOAL, WALL, WATER, GridMap

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

QUESTION_KINDS: tuple[str, ...] = ("episode_gate", "pair", "justified_pair", "hypothetical", "extra_preference")
MAX_LEGEND_ENTRIES = 12
_CELL_MARKS = {WALL: "#", WATER: "W", GOAL: "G"}


@cache
def _figure_class() -> type[Figure]:
    """matplotlib, imported on the first plot (it adds a second to every app start otherwise)."""
    import matplotlib

    matplotlib.use("Agg")  # never a GUI backend, even if someone reaches for pyplot
    from matplotlib.figure import Figure

    return Figure


def _figure(width: float = 6.4, height: float = 3.6) -> tuple[Figure, Axes]:
    figure = _figure_class()(figsize=(width, height), layout="constrained")
    return figure, figure.add_subplot()


def _svg(figure: Figure) -> str:
    import matplotlib

    buffer = io.StringIO()
    with matplotlib.rc_context({"svg.hashsalt": "jpal", "svg.fonttype": "path"}):  # same data, same bytes
        figure.savefig(buffer, format="svg", metadata={"Date": None})
    return buffer.getvalue()


def _say_empty(axes: Axes, message: str = "no data yet") -> None:
    axes.text(0.5, 0.5, message, ha="center", va="center", transform=axes.transAxes, color="#666666")
    axes.set_xticks([])
    axes.set_yticks([])


def box_plot(samples: Mapping[str, Sequence[float]], title: str, ylabel: str, log_scale: bool = False) -> str:
    """Box plot of each group's values with the individual values strip-plotted over it."""
    figure, axes = _figure()
    axes.set_title(title)
    groups = {name: np.asarray(values, dtype=np.float64) for name, values in samples.items() if len(values)}
    if not groups:
        _say_empty(axes)
        return _svg(figure)
    positions = np.arange(1, len(groups) + 1)
    axes.boxplot(list(groups.values()), positions=positions, widths=0.5, showfliers=False)
    jitter = np.random.default_rng(0)  # fixed: the same data always give the same picture
    for position, values in zip(positions, groups.values(), strict=True):
        xs = position + jitter.uniform(-0.18, 0.18, size=len(values))
        axes.scatter(xs, values, s=16, alpha=0.6, color="#1f4e9c", linewidths=0, zorder=3)
    axes.set_xticks(positions, [f"{name}\n(N={len(v)})" for name, v in groups.items()])
    axes.set_ylabel(ylabel)
    if log_scale and all((v > 0).all() for v in groups.values()):
        axes.set_yscale("log")
    return _svg(figure)


def response_time_plot(times_ms: Mapping[str, Sequence[float]]) -> str:
    """Response times (seconds, log scale) per question kind, in the order of ``QUESTION_KINDS``."""
    ordered = [kind for kind in QUESTION_KINDS if kind in times_ms] + sorted(set(times_ms) - set(QUESTION_KINDS))
    seconds = {kind: [max(t, 1.0) / 1000 for t in times_ms[kind]] for kind in ordered}
    return box_plot(seconds, "Response time per question kind", "seconds (log scale)", log_scale=True)


def query_heat_map(counts: np.ndarray, grid: GridMap, title: str = "Where questions were asked") -> str:
    """How many questions were asked at each cell; walls, water and the goal are marked."""
    figure, axes = _figure(6.4, 5.0)
    axes.set_title(title)
    shown = np.ma.masked_where(grid.terrain != FREE, counts)
    image = axes.imshow(shown, cmap="Oranges", vmin=0, vmax=max(1, int(counts.max(initial=0))))
    figure.colorbar(image, ax=axes, shrink=0.8, label="questions")
    rows, cols = grid.shape
    dark = 0.6 * max(1, int(counts.max(initial=0)))  # white text on the darkest cells
    for r in range(rows):
        for c in range(cols):
            cell = int(grid.terrain[r, c])
            text = _CELL_MARKS.get(cell, str(int(counts[r, c])))
            color = "#3a7bd5" if cell != FREE else ("#ffffff" if counts[r, c] > dark else "#333333")
            axes.text(c, r, text, ha="center", va="center", fontsize=9, color=color)
    axes.set_xticks(range(cols))
    axes.set_yticks(range(rows))
    axes.set_xlabel("column")
    axes.set_ylabel("row")
    return _svg(figure)


def line_plot(
    series: Mapping[str, Sequence[tuple[float, float]]], title: str, xlabel: str, ylabel: str, integer_x: bool = True
) -> str:
    """One line per named series of (x, y) points (e.g. one per participant session); x ticks are
    whole numbers unless ``integer_x`` is off (episodes, steps and questions are counts)."""
    figure, axes = _figure()
    axes.set_title(title)
    drawn = {name: points for name, points in series.items() if points}
    if not drawn:
        _say_empty(axes)
        return _svg(figure)
    for name, points in drawn.items():
        xs, ys = zip(*points, strict=True)
        axes.plot(xs, ys, marker="o" if len(points) < 30 else None, markersize=3, linewidth=1.2, label=name)
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    if integer_x:
        from matplotlib.ticker import MaxNLocator

        axes.xaxis.set_major_locator(MaxNLocator(integer=True))
    if len(drawn) <= MAX_LEGEND_ENTRIES:
        axes.legend(fontsize=8)
    return _svg(figure)


PowerSeries = Mapping[str, Sequence[tuple[float, float, float, float]]]  # name -> (size, power, low, high)


def _power_figure(series: PowerSeries, target: float, title: str) -> Figure:
    figure, axes = _figure()
    axes.set_title(title)
    drawn = {name: points for name, points in series.items() if points}
    if not drawn:
        _say_empty(axes)
        return figure
    for name, points in drawn.items():
        sizes, power, low, high = zip(*sorted(points), strict=True)
        (line,) = axes.plot(sizes, power, marker="o", markersize=3, linewidth=1.2, label=name)
        axes.fill_between(sizes, low, high, color=line.get_color(), alpha=0.15, linewidth=0)
    axes.axhline(target, color="#666666", linestyle="--", linewidth=0.8, label=f"target {target:.0%}")
    axes.set_xscale("log", base=2)
    axes.set_ylim(0, 1)
    axes.set_xlabel("participants (trials) per arm")
    axes.set_ylabel("power")
    if len(drawn) <= MAX_LEGEND_ENTRIES:
        axes.legend(fontsize=8)
    return figure


def power_plot(series: PowerSeries, target: float, title: str = "Power by simulation") -> str:
    """Power against size per arm, one line per comparison with its interval shaded (SVG)."""
    return _svg(_power_figure(series, target, title))


def power_plot_png(series: PowerSeries, target: float, title: str = "Power by simulation") -> bytes:
    """``power_plot`` as a PNG (for a file beside the plan's CSV)."""
    buffer = io.BytesIO()
    _power_figure(series, target, title).savefig(buffer, format="png", dpi=120, metadata={"Software": None})
    return buffer.getvalue()
