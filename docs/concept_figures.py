"""The user guide's concept figures, drawn from flfalcon's own functions.

``python docs/concept_figures.py OUT_DIR`` writes the PNGs; the Sphinx build runs it (see
``docs/conf.py``), so every figure follows the code it illustrates.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from flfalcon.art import FusionART, decayed_confidence, prunable, reinforced_confidence

#: Where each figure is written, relative to the output directory.
FIGURES = ("vigilance_boxes.png", "confidence_pruning.png")


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def _points(seed: int = 3, n: int = 60) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centres = np.array([[0.25, 0.3], [0.7, 0.7], [0.75, 0.2]])
    return np.clip(centres[rng.integers(3, size=n)] + rng.normal(0, 0.08, (n, 2)), 0, 1)


def vigilance_boxes(path: Path) -> None:
    """Nodes as boxes: one state field of two complement-coded values, at two vigilances."""
    from matplotlib.patches import Rectangle

    points = _points()
    fig = _figure(8, 3.8)
    for k, rho in enumerate((0.95, 0.8)):
        net = FusionART((4,), field_names=("state",), contributions=(1.0,), kernel="numpy")
        for p in points:
            net.learn([np.concatenate([p, 1 - p])], [rho])
        ax = fig.add_subplot(1, 2, k + 1)
        ax.scatter(points[:, 0], points[:, 1], s=10, color="0.2", zorder=3)
        for w in net.templates():
            low, high = w[:2], 1 - w[2:]
            ax.add_patch(
                Rectangle(low, *(high - low), fill=False, linewidth=1.2, edgecolor="C0", zorder=2)
            )
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
        ax.set_title(f"state vigilance ρ¹ = {rho}: {net.n_nodes} nodes", fontsize=10)
        ax.set_xlabel("observation component 1")
        if k == 0:
            ax.set_ylabel("observation component 2")
    fig.text(
        0.01,
        0.01,
        "Each node's state template is a box (fuzzy AND of complement-coded inputs).\n"
        "A lower vigilance lets a box grow larger, so fewer nodes cover the same states.",
        fontsize=7,
        color="0.3",
    )
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path)


def confidence_pruning(path: Path) -> None:
    """A node's confidence over trials, with and without reinforcement (Table I's values)."""
    trials = np.arange(0, 301)
    fig = _figure(8, 3.4)
    ax = fig.add_subplot()
    cases = (
        ("never reinforced", ()),
        ("reinforced at trial 5", (5,)),
        ("reinforced at trials 5 and 120", (5, 120)),
    )
    for (label, reinforced), style in zip(cases, ("-", "--", ":"), strict=True):
        c, curve, gone = 0.5, [], None
        for t in trials:
            if t in reinforced:
                c = reinforced_confidence(c, 0.5)
            curve.append(c)
            if gone is None and prunable(np.array([c]), np.array([t]), 0.65, 50)[0]:
                gone = t
            c = decayed_confidence(c, 0.0005)
        line = ax.plot(trials, curve, linestyle=style, linewidth=1.5, label=label)[0]
        if gone is not None:
            ax.plot([gone], [curve[gone]], "x", color=line.get_color(), markersize=8)
    ax.axhline(0.65, color="0.5", linewidth=0.8)
    ax.axvline(50, color="0.5", linewidth=0.8, linestyle="--")
    ax.text(52, 0.52, "age threshold 50", fontsize=8, color="0.3")
    ax.text(150, 0.63, "confidence threshold 0.65", fontsize=8, color="0.3")
    ax.set_xlabel("Trials since the node was committed")
    ax.set_ylabel("Confidence c")
    ax.set_ylim(0.4, 1.0)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.set_title(
        "Confidence: reinforced on good steps, decayed every trial; × = pruned", fontsize=10
    )
    fig.tight_layout()
    fig.savefig(path)


def draw_all(out: Path) -> list[Path]:
    """Draw every figure into ``out``; return their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / name for name in FIGURES]
    vigilance_boxes(paths[0])
    confidence_pruning(paths[1])
    return paths


if __name__ == "__main__":
    for p in draw_all(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/_generated")):
        print(p)
