"""Reproduce the paper's results section (Sec. VI) on our data: ``graspmatch experiments``.

* :mod:`~graspmatch.experiments.matrices`: the E / E^w similarity matrices (Fig. 17-20, real meshes).
* :mod:`~graspmatch.experiments.synthesis`: timed synthesis runs (Table II, Fig. 21) and
  re-evaluations of grasps (palm up / down, contacts removed) for Sec. VI-D.
* :mod:`~graspmatch.experiments.figures`: heatmaps, grasp renders, montages.
* :mod:`~graspmatch.experiments.paper`: the paper's own numbers, for comparison.
* :mod:`~graspmatch.experiments.report` / :mod:`~graspmatch.experiments.writeup`: ``report.md`` and
  ``report.html``.
* :mod:`~graspmatch.experiments.runner`: :func:`run_experiments`, which does all of it.
"""

from graspmatch.experiments.matrices import MatchMatrix, MatrixQuery, read_csv, score_matrix
from graspmatch.experiments.runner import (
    REAL_OBJECTS,
    ExperimentConfig,
    ExperimentResults,
    find_data_dir,
    run_experiments,
)

__all__ = [
    "REAL_OBJECTS",
    "ExperimentConfig",
    "ExperimentResults",
    "MatchMatrix",
    "MatrixQuery",
    "find_data_dir",
    "read_csv",
    "run_experiments",
    "score_matrix",
]
