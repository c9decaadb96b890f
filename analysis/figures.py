"""The study's figures, like the paper's, from the same tidy frames as analysis.tables.

Figures are built on `matplotlib.figure.Figure` with the Agg canvas (no pyplot, no global
backend switch), and saved as PNG and PDF. Rankings are drawn with 1 (best) at the top, so up is
better in every panel (head-movement ratings: 5, least movement, at the top). Each method keeps
one colour throughout (Okabe-Ito palette, readable in colour-blind vision and in greyscale).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from analysis import tables
from analysis.paper_reference import PROPERTIES, PaperReference, load_paper_reference
from analysis.tables import CATEGORIES, CATEGORY_LABELS, FAILURE_MODES, METHOD_LABELS, OUTCOME_LABELS, PROPERTY_LABELS


@dataclass(frozen=True)
class FigureStyle:
    """Sizes, resolution and colours of every figure."""

    width_in: float = 7.0  # a two-column paper's text width
    panel_height_in: float = 2.2
    dpi: int = 200  # PNG only; the PDF is vector
    font_size: float = 8.0
    method_colors: tuple[tuple[str, str], ...] = (
        ("fixed_pose", "#E69F00"), ("more_reactive", "#D55E00"), ("less_reactive", "#56B4E9"),
        ("ours", "#009E73"), ("human_oracle", "#7F7F7F"))
    outcome_colors: tuple[tuple[str, str], ...] = (
        ("success", "#009E73"), ("bite_failure", "#D55E00"), ("drop", "#E69F00"), ("imprecise", "#56B4E9"),
        ("safety_stop", "#CC79A7"), ("aborted", "#000000"))

    def __post_init__(self) -> None:
        for name in ("width_in", "panel_height_in", "dpi", "font_size"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FigureStyle.{name} must be positive, got {getattr(self, name)!r}")

    def color(self, method: str) -> str:
        return dict(self.method_colors).get(method, "#333333")


Trajectory = tuple[np.ndarray, np.ndarray, np.ndarray]  # t (N,) s; planned (N, 3) m; actual (N, 3) m


def figure_grid(style: FigureStyle, rows: int, cols: int, height_in: float | None = None, **kwargs):
    """A constrained-layout Figure on the Agg canvas with rows x cols axes (always 2-D), ticks in the style's font size."""
    fig = Figure(figsize=(style.width_in, height_in or style.panel_height_in * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, **kwargs)
    for ax in axes.flat:
        ax.tick_params(labelsize=style.font_size)
    return fig, axes


def save_figure(fig: Figure, out_dir: Path | str, name: str, style: FigureStyle = FigureStyle()) -> tuple[Path, Path]:
    """Write `fig` as <name>.png and <name>.pdf in out_dir; returns both paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    png, pdf = out_dir / f"{name}.png", out_dir / f"{name}.pdf"
    fig.savefig(png, dpi=style.dpi)
    fig.savefig(pdf, metadata={"CreationDate": None})  # no timestamp: same data, same bytes
    return png, pdf


# ------------------------------------------------------------------------- median/IQR marks
def _median_iqr_marks(ax, x: np.ndarray, summary: pd.DataFrame, color: str, width: float) -> None:
    """A box from q1 to q3 and a bold median line at each x (summary rows aligned with x)."""
    keep = summary["median"].notna().to_numpy()
    x, s = x[keep], summary[keep]
    ax.bar(x, (s["q3"] - s["q1"]).to_numpy(), bottom=s["q1"].to_numpy(), width=width,
           color=color, alpha=0.35, edgecolor=color, linewidth=0.8)
    ax.hlines(s["median"].to_numpy(), x - width / 2, x + width / 2, colors=color, linewidth=2.2)


def _grouped_marks(ax, summary: pd.DataFrame, group_col: str, groups: Sequence, group_labels: Sequence[str],
                   style: FigureStyle, methods: Sequence[str]) -> None:
    """For each group on x, one median/IQR mark per method, side by side."""
    slot = 0.84 / len(methods)
    for j, method in enumerate(methods):
        sub = summary[summary["method"] == method].set_index(group_col).reindex(list(groups))
        x = np.arange(len(groups)) + (j - (len(methods) - 1) / 2) * slot
        _median_iqr_marks(ax, x, sub.reset_index(), style.color(method), slot * 0.8)
    ax.set_xticks(np.arange(len(groups)), group_labels, fontsize=style.font_size)
    ax.set_xlim(-0.5, len(groups) - 0.5)


def _rank_axis(ax, style: FigureStyle, label: bool = True) -> None:
    ax.set_ylim(5.5, 0.5)  # 1 (best) at the top
    ax.set_yticks(range(1, 6))
    ax.grid(axis="y", linewidth=0.4, alpha=0.5)
    if label:
        ax.set_ylabel("rank (1 = best)", fontsize=style.font_size)


def _method_legend(fig: Figure, methods: Sequence[str], style: FigureStyle) -> None:
    handles = [Patch(facecolor=style.color(m), alpha=0.6, edgecolor=style.color(m), label=METHOD_LABELS[m]) for m in methods]
    fig.legend(handles=handles, loc="outside upper center", ncols=len(methods), fontsize=style.font_size, frameon=False)


def _methods_marks(ax, summary: pd.DataFrame, style: FigureStyle) -> list[str]:
    """One median/IQR mark per method along x."""
    methods = tables.method_order(summary["method"])
    for i, method in enumerate(methods):
        _median_iqr_marks(ax, np.array([float(i)]), summary[summary["method"] == method], style.color(method), 0.6)
    ax.set_xticks(range(len(methods)), [METHOD_LABELS[m] for m in methods], fontsize=style.font_size)
    return methods


# ---------------------------------------------------------------------------------- figures
def overall_rankings_figure(rankings: pd.DataFrame, scope: str = "final", category: str = "overall",
                            style: FigureStyle = FigureStyle()) -> Figure:
    """Median and IQR of the overall rankings per method (the paper's overall-rankings figure)."""
    summary = tables.overall_rankings_table(rankings, scope).data
    summary = summary[summary["category"] == category]
    if summary.empty:
        raise ValueError(f"rankings: no {category!r} rankings with scope {scope!r}")
    fig, axes = figure_grid(style, 1, 1, height_in=2.6)
    ax = axes[0, 0]
    _methods_marks(ax, summary, style)
    _rank_axis(ax, style)
    ax.set_title(f"{CATEGORY_LABELS[category]} user rankings ({'final' if scope == 'final' else 'per food'})",
                 fontsize=style.font_size + 1)
    return fig


def property_rankings_figure(rankings: pd.DataFrame, food_classes: pd.DataFrame | None = None,
                             style: FigureStyle = FigureStyle()) -> Figure:
    """Rankings by food property: rows safety, comfort, overall; columns shape, size, deformability."""
    summary = tables.property_rankings_table(rankings, food_classes).data
    classes = food_classes if food_classes is not None else tables.food_class_table()
    methods = tables.method_order(summary["method"])
    fig, axes = figure_grid(style, len(CATEGORIES), len(PROPERTIES), sharey=True)
    for r, category in enumerate(CATEGORIES):
        for c, prop in enumerate(PROPERTIES):
            ax = axes[r, c]
            order = classes[classes["property"] == prop].drop_duplicates("class").sort_values("class_order")
            sub = summary[(summary["category"] == category) & (summary["property"] == prop)]
            _grouped_marks(ax, sub, "class", list(order["class"]), list(order["class_label"]), style, methods)
            _rank_axis(ax, style, label=c == 0)
            if r == 0:
                ax.set_title(PROPERTY_LABELS[prop], fontsize=style.font_size + 1)
            if c == 0:
                ax.set_ylabel(f"{CATEGORY_LABELS[category]}\nrank (1 = best)", fontsize=style.font_size)
    _method_legend(fig, methods, style)
    return fig


def per_food_rankings_figure(rankings: pd.DataFrame, category: str = "overall", style: FigureStyle = FigureStyle(),
                             reference: PaperReference | None = None) -> Figure:
    """Median and IQR of one category's per-food rankings, per food and method."""
    reference = reference if reference is not None else load_paper_reference()
    summary = tables.per_food_rankings_table(rankings, category, reference=reference).data
    foods = list(dict.fromkeys(summary["food"]))
    methods = tables.method_order(summary["method"])
    fig, axes = figure_grid(style, 1, 1, height_in=2.8)
    ax = axes[0, 0]
    _grouped_marks(ax, summary, "food", foods, [tables.food_label(f, reference) for f in foods], style, methods)
    _rank_axis(ax, style)
    ax.set_title(f"Per-food user rankings ({CATEGORY_LABELS[category].lower()})", fontsize=style.font_size + 1)
    _method_legend(fig, methods, style)
    return fig


def head_movement_figure(ratings: pd.DataFrame, style: FigureStyle = FigureStyle()) -> Figure:
    """Median and IQR of the head-movement ratings per method (5: least head movement needed)."""
    summary = tables.head_movement_table(ratings).data
    fig, axes = figure_grid(style, 1, 1, height_in=2.6)
    ax = axes[0, 0]
    _methods_marks(ax, summary, style)
    low, high = tables.HEAD_MOVEMENT_SCALE
    ax.set_ylim(low - 0.5, high + 0.5)
    ax.set_yticks(range(low, high + 1))
    ax.grid(axis="y", linewidth=0.4, alpha=0.5)
    ax.set_ylabel("rating (5 = least head movement)", fontsize=style.font_size)
    ax.set_title("Head movement needed to take the bite", fontsize=style.font_size + 1)
    return fig


def success_figure(trials: pd.DataFrame, style: FigureStyle = FigureStyle()) -> Figure:
    """Counted trials per method as stacked bars: successes, then each failure mode."""
    data = tables.success_table(trials).data
    colors = dict(style.outcome_colors)
    fig, axes = figure_grid(style, 1, 1, height_in=2.4)
    ax = axes[0, 0]
    y = np.arange(len(data))[::-1]
    left = np.zeros(len(data))
    for outcome in ("success", *FAILURE_MODES):
        counts = data[outcome].to_numpy(dtype=float)
        if outcome != "success" and not counts.any():
            continue
        ax.barh(y, counts, left=left, color=colors.get(outcome, "#333333"), label=OUTCOME_LABELS[outcome], height=0.6)
        left += counts
    for yi, s, n in zip(y, data["success"], data["n_trials"]):
        ax.text(n, yi, f" {s}/{n}", va="center", fontsize=style.font_size)
    ax.set_yticks(y, data["label"], fontsize=style.font_size)
    ax.set_xlim(0, max(1, data["n_trials"].max()) * 1.15)
    ax.set_xlabel("counted trials (extra trials excluded)", fontsize=style.font_size)
    ax.legend(loc="lower left", fontsize=style.font_size, frameon=False, ncols=3, bbox_to_anchor=(0, 1.0))
    return fig


def _check_trajectory(method: str, trajectory) -> Trajectory:
    try:
        t, planned, actual = (np.asarray(a, dtype=float) for a in trajectory)
    except (TypeError, ValueError):
        raise ValueError(f"trajectories[{method!r}] must be (t, planned xyz, actual xyz) arrays") from None
    n = t.shape[0] if t.ndim == 1 else -1
    if n < 2 or planned.shape != (n, 3) or actual.shape != (n, 3):
        raise ValueError(f"trajectories[{method!r}]: need t (N,) with N >= 2 and planned, actual (N, 3); "
                         f"got t {t.shape}, planned {planned.shape}, actual {actual.shape}")
    if not (np.isfinite(t).all() and np.isfinite(planned).all() and np.isfinite(actual).all()):
        raise ValueError(f"trajectories[{method!r}]: values must be finite")
    return t, planned, actual


def trajectories_figure(trajectories: Mapping[str, Trajectory], style: FigureStyle = FigureStyle()) -> Figure:
    """Planned (dashed) vs actual (solid) end-effector position over a feeding run, one column per method.

    trajectories: method -> (t (N,) s, planned (N, 3) m, actual (N, 3) m), world frame.
    """
    if not trajectories:
        raise ValueError("trajectories: need at least one method")
    checked = {m: _check_trajectory(m, tr) for m, tr in trajectories.items()}
    fig, axes = figure_grid(style, 3, len(checked), height_in=style.panel_height_in * 2.2, sharex="col", sharey="row")
    for c, (method, (t, planned, actual)) in enumerate(checked.items()):
        for r, axis in enumerate("xyz"):
            ax = axes[r, c]
            ax.plot(t, planned[:, r], "--", color="black", linewidth=1.0, label="planned")
            ax.plot(t, actual[:, r], "-", color=style.color(method), linewidth=1.2, label="actual")
            if c == 0:
                ax.set_ylabel(f"{axis} (m)", fontsize=style.font_size)
            if r == 2:
                ax.set_xlabel("time (s)", fontsize=style.font_size)
        axes[0, c].set_title(METHOD_LABELS.get(method, method), fontsize=style.font_size + 1)
    axes[0, 0].legend(fontsize=style.font_size, frameon=False)
    return fig


def write_figures(study: tables.StudyData, out_dir: Path | str, trajectories: Mapping[str, Trajectory] | None = None,
                  style: FigureStyle = FigureStyle(), reference: PaperReference | None = None) -> dict[str, tuple[Path, Path]]:
    """Draw and save every figure of the study; returns {figure name: (png, pdf)}."""
    reference = reference if reference is not None else load_paper_reference()
    classes = tables.food_class_table(study.foods, reference)
    figures = {
        "rankings_overall": overall_rankings_figure(study.rankings, study.options.overall_scope, style=style),
        "rankings_by_property": property_rankings_figure(study.rankings, classes, style),
        "rankings_per_food_overall": per_food_rankings_figure(study.rankings, "overall", style, reference),
        "success_rate": success_figure(study.trials, style),
    }
    if study.ratings is not None:
        figures["head_movement"] = head_movement_figure(study.ratings, style)
    if trajectories:
        figures["trajectories"] = trajectories_figure(trajectories, style)
    return {name: save_figure(fig, out_dir, name, style) for name, fig in figures.items()}
