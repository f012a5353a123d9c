"""Which database grasps fit this object?  Matching scores E (Eq. 1) and E^w (Eq. 3).

For a query object (optionally a region of it), the object's oriented points and random pair
features are computed at the paper's densities; every database pose's hand features are looked
up in a KD-tree over the object features (scaled so that Euclidean distance is Dist, Eq. 2), and

* ``E``  = mean over the pose's features of the distance to the nearest object feature;
* ``Ew`` = the same mean weighted by w_ik (Eq. 5, from the database cache).

Lower is a better match.
"""

from __future__ import annotations

from dataclasses import dataclass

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


def match_scores(db: Database, query: QueryFeatures, params: Params = Params()) -> list[PoseScore]:
    """E and E^w of every database pose against the query, best (lowest E^w) first."""
    out = []
    for rec, pf in zip(db.records, db.pose_features(params), strict=True):
        d, _ = query.tree.query(scaled(pf.values, params.alpha_m_per_rad), k=1)
        E = float(d.mean())
        wsum = float(pf.weights.sum())
        Ew = float((pf.weights * d).sum() / wsum) if wsum > 0 else E
        out.append(PoseScore(rec.name, E, Ew))
    out.sort(key=lambda s: (s.Ew, s.pose))
    return out
