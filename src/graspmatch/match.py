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
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from graspmatch.database.store import Database, restrict_points
from graspmatch.features import FeatureSet, object_features, scaled
from graspmatch.objects import GraspObject
from graspmatch.params import Params
from graspmatch.sampling import OrientedPoints, sample_oriented_points

#: The features' KD-tree holds the pairs no longer than this [m] (ours): a hand's pair features
#: are all shorter (the built-in database's longest: 15.5 cm), so on a large object the longer
#: pairs are seldom a hand feature's neighbours; :meth:`QueryFeatures.nearest` asks a second
#: tree for them wherever they could be (lossless).  A 60 x 40 x 40 cm box: 26 % of its 12.8M
#: pairs are this short, and its tree took 1.6 s to build against 5.4 s for all of them.
NEAR_FEATURE_M = 0.3


@dataclass(frozen=True)
class QueryFeatures:
    """A query object's oriented points, features and their KD-tree."""

    points: OrientedPoints
    features: FeatureSet
    #: KD-tree over the scaled features (:meth:`FeatureSet.scaled`) no longer than ``near_m``
    tree: cKDTree
    #: the whole object's oriented points (``points`` is the region's part of them)
    surface: OrientedPoints
    #: the longest feature distance ``tree`` holds [m] (inf: every feature)
    near_m: float = math.inf
    #: alpha [m/rad] of the trees' scaled features
    alpha_m_per_rad: float = Params().alpha_m_per_rad

    @cached_property
    def far_tree(self) -> cKDTree | None:
        """KD-tree over the scaled features longer than ``near_m`` (None if there are none),
        built when first needed."""
        far = self.features.values[:, 0] > self.near_m
        return _feature_tree(self.features.scaled(self.alpha_m_per_rad)[far]) if far.any() else None

    def nearest(self, x: np.ndarray, k: int = 1) -> np.ndarray:
        """(n, k) distances (Dist, Eq. 2) of scaled hand features ``x`` (n, 3) to their ``k``
        nearest object features, ascending (inf where there are fewer than ``k``): the same as
        one tree over every feature.  A feature longer than ``near_m`` is farther than
        ``near_m - d`` from a hand feature of length ``d``, so it can be among the ``k``
        nearest only where the near tree's k-th lies beyond that; only those rows ask the far
        tree, and the two lists are merged."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        d, _ = self.tree.query(x, k=int(k))
        d = np.asarray(d, dtype=np.float64).reshape(len(x), int(k))
        if self.near_m == math.inf:
            return d
        # margin 1e-9 m for the rounding of the trees' distances
        open_ = np.flatnonzero(~(d[:, -1] + x[:, 0] < self.near_m - 1e-9))
        far = self.far_tree if len(open_) else None  # built only when a row needs it
        if far is not None:
            e, _ = far.query(x[open_], k=int(k))
            e = np.asarray(e, dtype=np.float64).reshape(len(open_), int(k))
            d[open_] = np.sort(np.concatenate([d[open_], e], axis=1), axis=1)[:, : int(k)]
        return d


def _feature_tree(X: np.ndarray) -> cKDTree:
    # an unbalanced, non-compact tree builds ~2x faster and queries as fast (measured, 557k features)
    return cKDTree(X, balanced_tree=False, compact_nodes=False)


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
    alpha = params.alpha_m_per_rad
    near = feats.values[:, 0] <= NEAR_FEATURE_M
    every = bool(near.all())  # an object within 30 cm: one tree, as the paper's
    X = scaled(feats.values if every else feats.values[near], alpha)
    return QueryFeatures(pts, feats, _feature_tree(X), surface, math.inf if every else NEAR_FEATURE_M, alpha)


def neighbour_scale(k: int, dim: int = 3) -> float:
    """The constant that turns the mean of the k nearest-neighbour distances of a Poisson process
    in ``dim`` dimensions into the nearest's expected value (module docstring)."""
    g = [math.exp(math.lgamma(j + 1.0 / dim) - math.lgamma(j)) for j in range(1, k + 1)]
    return g[0] / (sum(g) / k)


def nearest_distances(tree: cKDTree | QueryFeatures, x: np.ndarray, k: int = 1) -> np.ndarray:
    """Each row's distance to the nearest object feature (k = 1, Eq. 1) or the rescaled mean of
    its k nearest (module docstring); ``tree``: a KD-tree over scaled features, or a query's."""
    if isinstance(tree, QueryFeatures):
        d = tree.nearest(x, max(int(k), 1))
    else:
        d, _ = tree.query(x, k=max(int(k), 1))
        d = np.asarray(d, dtype=np.float64).reshape(len(x), -1)
    if k <= 1:
        return d[:, 0]
    d = np.where(np.isfinite(d), d, np.nan)  # fewer than k object features: the ones there are
    return np.nanmean(d, axis=1) * neighbour_scale(int(k))


def match_scores(db: Database, query: QueryFeatures, params: Params = Params()) -> list[PoseScore]:
    """E and E^w of every database pose against the query, best (lowest E^w) first."""
    out = []
    k = int(params.match_neighbours or 1)
    for rec, pf in zip(db.records, db.pose_features(params), strict=True):
        d = nearest_distances(query, scaled(pf.values, params.alpha_m_per_rad), k)
        E = float(d.mean())
        wsum = float(pf.weights.sum())
        Ew = float((pf.weights * d).sum() / wsum) if wsum > 0 else E
        out.append(PoseScore(rec.name, E, Ew))
    out.sort(key=lambda s: (s.Ew, s.pose))
    return out
