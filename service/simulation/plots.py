"""PNG figures in the style of the paper's Figs. 5-9 (matplotlib, Agg backend, no display needed)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; must precede pyplot so a headless machine never looks for a display

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from service.simulation.experiment import GalleryRow
from service.simulation.paper import PAPER_SCORES

__all__ = ["plot_choice_scores", "plot_gallery", "plot_iterations"]

_LEVELS = (("ga1", "a) Ga1 level"), ("ga2", "b) Ga2 level"), ("both", "c) both levels"))


def plot_choice_scores(entries: Sequence[Mapping[str, Any]], ccs: bool, path: Path) -> Path:
    """Figs. 6 / 7: category choice score of every run after the first iteration, per set size.

    ``entries`` are :func:`~service.simulation.experiment.aggregate` entries; those of the
    ARTgrid model with the given CCS setting are drawn.
    """
    rows = [e for e in entries if e["model"] == "artgrid" and e["ccs"] == ccs]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), sharey=True)
    for ax, (level, title) in zip(axes, _LEVELS, strict=True):
        for e in rows:
            runs = [r["run"] + 1 for r in e["per_run"]]
            vals = [100.0 * r["score"][level] for r in e["per_run"]]
            ax.plot(runs, vals, marker="o", label=f"{e['inputs']} inputs")
        ax.set_title(title)
        ax.set_xlabel("simulation run")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylim(50, 101)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("category choice score [%]")
    axes[-1].legend(loc="lower right", fontsize=8)
    applied = "applied" if ccs else "not applied"
    fig.suptitle(f"Category choice score after the first learning iteration (CCS {applied})")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_iterations(iterations: Mapping[int, Mapping[str, Sequence[float]]], path: Path) -> Path:
    """Fig. 9: mean category choice score (both levels) after each learning iteration, per set size."""
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for inputs, levels in sorted(iterations.items()):
        vals = [100.0 * v for v in levels["both"]]
        ax.plot(np.arange(1, len(vals) + 1), vals, marker="o", label=f"{inputs} inputs")
    its = sorted(PAPER_SCORES)
    ax.plot(its, [100.0 * PAPER_SCORES[k] for k in its], "k--", marker="x", label="paper (quoted)")
    ax.set_xlabel("learning iteration")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("category choice score, both levels [%]")
    ax.set_ylim(80, 101)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Multiple iteration learning (CCS not applied)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _window(rows: Sequence[GalleryRow]) -> tuple[slice, slice]:
    # One crop for every picture, so that sizes stay comparable across the gallery.
    protos = [r.prototype for r in rows] + [p for r in rows for _, _, p in r.children]
    if not protos:
        return slice(None), slice(None)
    active = np.max(np.stack(protos), axis=0) > 0.05
    if not active.any():
        return slice(None), slice(None)
    ys, xs = np.nonzero(active)
    pad = 4
    h, w = active.shape
    rows_ = slice(max(0, int(ys.min()) - pad), min(h, int(ys.max()) + pad + 1))
    cols_ = slice(max(0, int(xs.min()) - pad), min(w, int(xs.max()) + pad + 1))
    return rows_, cols_


def plot_gallery(rows: Sequence[GalleryRow], path: Path, title: str = "") -> Path:
    """Figs. 5 / 8: each Ga1 prototype in the first column, its Ga2 prototypes to the right."""
    win = _window(rows)
    n_rows = max(1, len(rows))
    n_cols = 1 + max((len(r.children) for r in rows), default=0)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(1.6 * n_cols, 1.7 * n_rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for i, row in enumerate(rows):
        ax = axes[i, 0]
        ax.imshow(row.prototype[win], cmap="gray_r", vmin=0.0, vmax=1.0)
        ax.set_title(f"Ga1 #{row.ga1} (n={row.count})", fontsize=7, color="darkred")
        for j, (cid, count, proto) in enumerate(row.children, start=1):
            axes[i, j].imshow(proto[win], cmap="gray_r", vmin=0.0, vmax=1.0)
            axes[i, j].set_title(f"Ga2 #{cid} (n={count})", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    # tight_layout measures every one of the many axes; a fixed spacing is as good here and far faster.
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=1.0 - 0.5 / n_rows, wspace=0.05, hspace=0.3)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
