"""Figures: learning curves, scans from above, re-initialization walks, DTW alignments,
attention maps, histograms and bars.

Host-side matplotlib only (Agg when there is no display), so the functions work in scripts, CI
and notebooks alike. Every function draws on an `Axes` it is given, or on a new figure, returns
the figure, and never calls `plt.show()`. One concept per module:

- `training`: `plot_learning_curves` of a run's `metrics.jsonl`;
- `scans`: `plot_scan` (a scan from above, floors told apart, a path, its sub-paths and numbered
  landmarks), `plot_episode` (an episode's prediction over its reference), `plot_reinit` (the
  re-initialization walk of one episode, the paper's Figure 3), `floor_labels`;
- `alignment`: `dtw_alignment` (the reference DTW with its warping path, on the host),
  `alignment_costs`, `plot_dtw_alignment` (the cost matrix, the path, the critical rows);
- `attention`: `plot_attention` (words x steps, the chosen actions marked: the paper's Figure 4);
- `distributions`: `plot_histograms`, `plot_bars`, `plot_spread` (bars with error bars);
- `figure`: `pyplot` (imported on first use), `axes_or_new` and `save_figure` (atomic).
"""

from lrxr.plots.alignment import alignment_costs, dtw_alignment, plot_dtw_alignment
from lrxr.plots.attention import plot_attention
from lrxr.plots.distributions import plot_bars, plot_histograms, plot_spread
from lrxr.plots.figure import axes_or_new, pyplot, save_figure
from lrxr.plots.scans import floor_labels, plot_episode, plot_reinit, plot_scan
from lrxr.plots.training import plot_learning_curves

__all__ = [
    "alignment_costs",
    "axes_or_new",
    "dtw_alignment",
    "floor_labels",
    "plot_attention",
    "plot_bars",
    "plot_dtw_alignment",
    "plot_episode",
    "plot_histograms",
    "plot_learning_curves",
    "plot_reinit",
    "plot_scan",
    "plot_spread",
    "pyplot",
    "save_figure",
]
