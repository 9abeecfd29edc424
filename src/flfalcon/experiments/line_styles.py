"""Line colours and dash patterns shared by every figure of an experiment.

A module of its own so that the learning-curve figures (:mod:`flfalcon.experiments.plotting`)
and the performance profiles (:mod:`flfalcon.experiments.profiles`) draw each system alike
without importing each other.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LINE_STYLES", "line_colors", "line_styles"]

#: Dash patterns, cycled with the colours: no two neighbours in a legend share one.
LINE_STYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)))


def line_colors(n: int) -> list:
    """``n`` colours, no two alike: the default cycle up to 10, tab20 up to 20, then ``n``
    evenly spaced points of the ``turbo`` colour map (distinct, if ever harder to tell apart)."""
    if n <= 10:
        return [f"C{i}" for i in range(n)]
    from matplotlib import colormaps

    if n <= 20:
        return [colormaps["tab20"](i) for i in range(n)]
    return [tuple(c) for c in colormaps["turbo"].resampled(n)(np.arange(n))]


def line_styles(n: int) -> list:
    """``n`` line styles: :data:`LINE_STYLES` in turn, so that with :func:`line_colors` no two of
    up to ten systems look alike in colour or in dash pattern (five patterns, cycled)."""
    return [LINE_STYLES[i % len(LINE_STYLES)] for i in range(n)]
