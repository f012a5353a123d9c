"""Similarity matrices of the paper's Fig. 17-20: E and E^w of every database pose against objects.

A :class:`MatchMatrix` has one row per query object (the paper's y-axis) and one column per
database pose (its x-axis); cell (r, c) is the score of pose c against object r [m] (Dist, Eq. 2).
Lower is a closer match.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from graspmatch.database.store import Database
from graspmatch.match import match_scores, query_features
from graspmatch.objects import GraspObject
from graspmatch.params import Params
from graspmatch.region import Region, region_from_dict

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class MatrixQuery:
    """One row of a matrix: an object, the part of it to match, and which poses are its own.

    Attributes:
        label: row label (e.g. ``"4-SauceJar"`` or ``"ycb/025_mug"``).
        object: the object [m].
        region: the part to match (None: the whole object).
        own: poses of the matching kind (the diagonal for database objects); empty if none.
    """

    label: str
    object: GraspObject
    region: Region | None
    own: tuple[str, ...] = ()


@dataclass(frozen=True)
class MatchMatrix:
    """Scores of every pose against every query object.

    Attributes:
        rows: (n,) row labels (objects).
        cols: (m,) pose names (database order).
        E: (n, m) unweighted score (Eq. 1) [m].
        Ew: (n, m) weighted score (Eq. 3) [m].
        own: (n,) poses counted as each row's own / matching kind.
    """

    rows: tuple[str, ...]
    cols: tuple[str, ...]
    E: FloatArray
    Ew: FloatArray
    own: tuple[tuple[str, ...], ...]

    def values(self, key: str) -> FloatArray:
        """The ``"E"`` or ``"Ew"`` matrix."""
        if key not in ("E", "Ew"):
            raise ValueError(f"key must be 'E' or 'Ew', not {key!r}")
        return self.E if key == "E" else self.Ew

    def own_ranks(self, key: str) -> NDArray[np.int64]:
        """(n,) 1-based rank of the best own pose in each row (0 for rows without one).

        Rank = 1 + the number of poses scoring strictly lower than the best own pose.
        """
        M = self.values(key)
        out = np.zeros(len(self.rows), dtype=np.int64)
        for r, own in enumerate(self.own):
            idx = [self.cols.index(p) for p in own if p in self.cols]
            if idx:
                best = M[r, idx].min()
                out[r] = 1 + int((M[r] < best).sum())
        return out

    def top_k(self, key: str, k: int) -> int:
        """Rows whose own pose ranks within the best ``k``."""
        r = self.own_ranks(key)
        return int(((r >= 1) & (r <= k)).sum())

    def best(self, key: str, r: int, n: int = 3) -> list[str]:
        """The ``n`` best poses of row ``r`` (lowest score first; ties by name)."""
        M = self.values(key)
        order = sorted(range(len(self.cols)), key=lambda c: (M[r, c], self.cols[c]))
        return [self.cols[c] for c in order[:n]]

    def row_shade(self, key: str, white_ratio: float = 3.0) -> FloatArray:
        """Heatmap shade in [0, 1]: log(score / the row's best score) / log(white_ratio), clipped.

        0 (black) is the row's best pose; 1 (white) a pose scoring ``white_ratio`` times the best
        or worse, so a perfect discriminator is black on the diagonal and white elsewhere.
        """
        M = self.values(key)
        lo = np.maximum(M.min(axis=1, keepdims=True), 1e-300)
        return np.clip(np.log(np.maximum(M, lo) / lo) / np.log(white_ratio), 0.0, 1.0)

    def write_csv(self, path: str | Path, key: str) -> Path:
        """The matrix in millimetres: a header of pose names, one row per object."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        M = self.values(key) * 1000.0
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([f"object \\ pose ({key}, mm)", *self.cols])
            for label, row in zip(self.rows, M, strict=True):
                w.writerow([label, *(f"{v:.6g}" for v in row)])
        return path

    def as_dict(self) -> dict[str, object]:
        return {
            "rows": list(self.rows), "cols": list(self.cols), "own": [list(o) for o in self.own],
            "E_m": self.E.tolist(), "Ew_m": self.Ew.tolist(),
            "ranks": {k: self.own_ranks(k).tolist() for k in ("E", "Ew")},
        }


def read_csv(path: str | Path) -> tuple[list[str], list[str], FloatArray]:
    """(rows, cols, values in mm) of a file written by :meth:`MatchMatrix.write_csv`."""
    with Path(path).open(newline="") as fh:
        data = list(csv.reader(fh))
    cols = data[0][1:]
    rows = [d[0] for d in data[1:]]
    return rows, cols, np.array([[float(v) for v in d[1:]] for d in data[1:]])


def score_matrix(
    db: Database,
    queries: Sequence[MatrixQuery],
    params: Params | None = None,
    progress: Callable[[str], None] | None = None,
) -> MatchMatrix:
    """E and E^w of every pose of ``db`` against every query (one row each)."""
    params = params or Params()
    n, m = len(queries), len(db)
    E = np.zeros((n, m))
    Ew = np.zeros((n, m))
    names = db.names
    for r, q in enumerate(queries):
        if progress:
            progress(q.label)
        for s in match_scores(db, query_features(q.object, q.region, params), params):
            c = names.index(s.pose)
            E[r, c], Ew[r, c] = s.E, s.Ew
    return MatchMatrix(tuple(q.label for q in queries), tuple(names), E, Ew, tuple(q.own for q in queries))


def database_queries(db: Database, names: Sequence[str] | None = None) -> list[MatrixQuery]:
    """The database's own objects, each with its recorded grasped region (Fig. 17, 18).

    Rows are labelled ``"<paper number>-<paper label>"`` and ordered as the paper's (1..17).
    """
    from graspmatch.database.shapes import SHAPES

    out = []
    for rec in db.records:
        if names is not None and rec.name not in names:
            continue
        region = None if rec.region is None else region_from_dict(rec.region, f"region of {rec.name}", base_dir=db.root)
        shape = SHAPES.get(rec.name)
        label = f"{shape.index}-{shape.label}" if shape is not None else rec.name
        out.append(MatrixQuery(label, db.object(rec), region, (rec.name,)))
    return sorted(out, key=lambda q: _paper_index(q.own[0]))


def _paper_index(name: str) -> int:
    from graspmatch.database.shapes import SHAPES

    s = SHAPES.get(name)
    return s.index if s is not None and s.index > 0 else 1000


def pose_order(db: Database) -> list[str]:
    """Pose names in the paper's order (1 Softball .. 17 Mouse), others after by name."""
    return sorted(db.names, key=lambda n: (_paper_index(n), n))


def reorder(M: MatchMatrix, cols: Sequence[str]) -> MatchMatrix:
    """The same matrix with its columns in the given order."""
    idx = [M.cols.index(c) for c in cols]
    return MatchMatrix(M.rows, tuple(cols), M.E[:, idx], M.Ew[:, idx], M.own)


@dataclass(frozen=True)
class GroupStats:
    """How strongly a group of similar objects confuse each other's poses (Sec. VI-A).

    Attributes:
        members: pose / object names of the group.
        labels: their paper labels.
        in_group_best: rows of the group whose best *other* pose (own excluded) is in the group.
        mean_rank_in_group: mean rank (1 = best, own excluded) of the other group poses in the
            group's rows.
        ratio: mean score of other-group-member cells / mean score of all non-own cells in the
            group's rows (< 1: the group's poses are closer to each other than to the rest).
    """

    members: tuple[str, ...]
    labels: tuple[str, ...]
    in_group_best: int
    mean_rank_in_group: float
    ratio: float


def group_stats(M: MatchMatrix, key: str, members: Sequence[str], labels: Sequence[str] = ()) -> GroupStats:
    """:class:`GroupStats` of the rows and columns named by ``members`` (rows by their own pose)."""
    V = M.values(key)
    rows = [r for r, own in enumerate(M.own) if own and own[0] in members]
    best_in = 0
    ranks: list[float] = []
    ins: list[float] = []
    alls: list[float] = []
    for r in rows:
        own = M.own[r][0]
        others = [c for c, p in enumerate(M.cols) if p != own]
        order = sorted(others, key=lambda c: (V[r, c], M.cols[c]))
        if M.cols[order[0]] in members:
            best_in += 1
        for k, c in enumerate(order, 1):
            if M.cols[c] in members:
                ranks.append(k)
                ins.append(V[r, c])
            alls.append(V[r, c])
    ratio = float(np.mean(ins) / np.mean(alls)) if ins and alls else float("nan")
    return GroupStats(tuple(members), tuple(labels), best_in, float(np.mean(ranks)) if ranks else float("nan"), ratio)
