"""Pose alignment and pruning (paper Sec. III-C.1, III-C.2 and footnote 2).

A candidate hand pose (a :class:`~graspmatch.database.record.GraspRecord`, given in the frame of
the database object it was recorded on) is moved onto the query object by matching its
*alignment triangle* (three of its contacts, ``record.triangle()``) to triangles of the query's
oriented points, fitting a rigid transform to each match, and pruning the transforms that lose a
contact or collide.

The package follows those parts:

- :mod:`~graspmatch.align.descriptors`: triangle descriptors (Fig. 9) and the batched rigid fit;
- :mod:`~graspmatch.align.paper_search`: the paper's random test triangles (footnote 2);
- :mod:`~graspmatch.align.fast_search`: our indexed search and its pruning rounds;
- :mod:`~graspmatch.align.index`: the per-query structures shared by all poses;
- :mod:`~graspmatch.align.pruning`: the contact and collision checks (Sec. III-C.2);
- :mod:`~graspmatch.align.pose`: :func:`align_pose`, which runs them for one pose.

The search budgets are the ``align_*`` fields of :class:`graspmatch.params.Params`.
"""

from __future__ import annotations

from graspmatch.align.descriptors import PoseTriangle, fit_triangles, pose_triangle, triangle_descriptors
from graspmatch.align.fast_search import FastSearch, match_fast
from graspmatch.align.index import DistanceBound, PointIndex, index_points
from graspmatch.align.paper_search import match_paper
from graspmatch.align.pose import AlignmentResult, align_pose

__all__ = [
    "AlignmentResult",
    "DistanceBound",
    "FastSearch",
    "PointIndex",
    "PoseTriangle",
    "align_pose",
    "fit_triangles",
    "index_points",
    "match_fast",
    "match_paper",
    "pose_triangle",
    "triangle_descriptors",
]
