"""Which database grasps fit this object?  Matching scores E (Eq. 1) and E^w (Eq. 3).

For a query object (optionally a region of it), the object's oriented points and random pair
features are computed at the paper's densities; every database pose's hand features are looked
up in a KD-tree over the object features (scaled so that Euclidean distance is Dist, Eq. 2), and

* ``E``  = mean over the pose's features of the distance to the nearest object feature;
* ``Ew`` = the same mean weighted by w_ik (Eq. 5, from the database cache).

Lower is a better match.

Neighbours (ours; ``Params.match_neighbours``, fast mode 8, paper mode 1).  The distance from a
hand feature to the nearest of N random object features is mostly the sampling's doing: the
features fill (distance, angle, angle) space at the paper's density, so a well-matched feature
still lies a sampling step away, and that step varies by +-36 % from draw to draw (the nearest
neighbour of a Poisson process in 3-D).  On the YCB scans E^w varied 4-8 % (s.d.) from seed to seed,
enough to swap the 5th and 6th candidate poses.  With ``k`` neighbours each hand feature's
distance is the mean of its ``k`` nearest, times the constant that gives it the nearest's
expected value (for a 3-D Poisson process ``E[r_j] / E[r_1] = Gamma(j + 1/3) / (Gamma(j)
Gamma(4/3))``): the same quantity on the same scale, with less spread.  Measured over seeds 0-4
on the YCB mustard bottle and tomato soup can, the 9 best poses each: s.d. 1-8 % of E^w with k = 1,
0.5-3 % with k = 8.  The built-in database's own-pose discrimination (Fig. 17/18) is unchanged at
k = 8 (E^w: 12/17 first, 16/17 in the top 3, mean rank 1.59) and slips at k = 16 (15/17 top 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from graspmatch.database.store import Database, restrict_points
from graspmatch.features import FeatureSet, object_features, scaled
from graspmatch.objects import GraspObject
from graspmatch.params import Params
from graspmatch.sampling import OrientedPoints, sample_oriented_points


@dataclass(frozen=True)
class QueryFeatures:
    """A query object's oriented points, features and their KD-tree."""

    points: OrientedPoints
    features: FeatureSet
    tree: cKDTree
    #: the whole object's oriented points (``points`` is the region's part of them)
    surface: OrientedPoints


@dataclass(frozen=True)
class PoseScore:
    """Match score of one database pose against a query."""

    pose: str
    E: float
    Ew: float

    def as_dict(self) -> dict[str, float | str]:
        return {"pose": self.pose, "E": self.E, "Ew": self.Ew}


def query_features(obj: GraspObject, region=None, params: Params = Params()) -> QueryFeatures:
    """Oriented points and pair features of an object, or of the part a Region selects."""
    surface = sample_oriented_points(obj, params.points_per_m2, seed=params.seed)
    pts = restrict_points(obj, surface, region)
    feats = object_features(pts, density_per_m2=params.features_per_m2, seed=params.seed + 1)
    # an unbalanced, non-compact tree builds ~2x faster and queries as fast (measured, 557k features)
    tree = cKDTree(feats.scaled(params.alpha_m_per_rad), balanced_tree=False, compact_nodes=False)
    return QueryFeatures(pts, feats, tree, surface)


def neighbour_scale(k: int, dim: int = 3) -> float:
    """The constant that turns the mean of the k nearest-neighbour distances of a Poisson process
    in ``dim`` dimensions into the nearest's expected value (module docstring)."""
    g = [math.exp(math.lgamma(j + 1.0 / dim) - math.lgamma(j)) for j in range(1, k + 1)]
    return g[0] / (sum(g) / k)


def nearest_distances(tree: cKDTree, x: np.ndarray, k: int = 1) -> np.ndarray:
    """Each row's distance to the nearest tree point (k = 1, Eq. 1) or the rescaled mean of its
    k nearest (module docstring)."""
    if k <= 1:
        d, _ = tree.query(x, k=1)
        return np.asarray(d, dtype=np.float64)
    d, _ = tree.query(x, k=int(k))
    d = np.where(np.isfinite(d), d, np.nan)  # fewer than k object features: the ones there are
    return np.nanmean(d, axis=1) * neighbour_scale(int(k))


def match_scores(db: Database, query: QueryFeatures, params: Params = Params()) -> list[PoseScore]:
    """E and E^w of every database pose against the query, best (lowest E^w) first."""
    out = []
    k = int(params.match_neighbours or 1)
    for rec, pf in zip(db.records, db.pose_features(params), strict=True):
        d = nearest_distances(query.tree, scaled(pf.values, params.alpha_m_per_rad), k)
        E = float(d.mean())
        wsum = float(pf.weights.sum())
        Ew = float((pf.weights * d).sum() / wsum) if wsum > 0 else E
        out.append(PoseScore(rec.name, E, Ew))
    out.sort(key=lambda s: (s.Ew, s.pose))
    return out
