"""A grasp database is a folder: records, meshes, and a cache of features and weights.

Layout::

    DB/
      database.json        {"format": "graspmatch.database", "version": 1, "name": ...}
      records/NAME.json    one GraspRecord per grasp
      meshes/...           the grasped objects (paths in records are relative to DB/)
      cache/match-<hash>.npz   derived: hand features, isMatch thresholds and weights (Eq. 5)

The cache key is a SHA-256 over every record's JSON, every mesh file's bytes and the matching
parameters, so editing a record, a mesh or a parameter rebuilds it.  It is written atomically
(temporary file, then rename).  A read-only database (the built-in one inside an installed
package) keeps its cache under ``~/.cache/graspmatch`` instead.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from graspmatch._io import database_error, read_json_file
from graspmatch.database.record import GraspRecord, load_record
from graspmatch.errors import DatabaseError
from graspmatch.features import FeatureSet, hand_features, object_features
from graspmatch.objects import GraspObject, load_object
from graspmatch.params import Params
from graspmatch.sampling import sample_oriented_points

DB_FORMAT = "graspmatch.database"
CACHE_VERSION = 2
#: The ``database.json`` version this graspmatch reads and writes.
DB_VERSION = 1


@dataclass(frozen=True)
class PoseFeatures:
    """Matching data of one database pose.

    Attributes:
        values: (k, 3) hand features (d [m], theta1, theta2 [rad]).
        weights: (k,) w_ik of Eq. 5.
        epsilon: isMatch threshold of Eq. 8 for this pose [m].
    """

    values: np.ndarray
    weights: np.ndarray
    epsilon: float


def builtin_database_path() -> Path:
    """Folder of the database shipped with the package."""
    return Path(__file__).resolve().parent.parent / "data" / "builtin_db"


#: Databases users build locally (never shipped), by the name ``--database`` accepts.
NAMED_DATABASES = ("ycb-affordance",)


def named_database_path(name: str) -> Path:
    """Where the locally built database ``name`` lives: ``<user data dir>/graspmatch/databases/NAME``
    (platformdirs; on Linux ``$XDG_DATA_HOME/graspmatch/...``, default ``~/.local/share``)."""
    from platformdirs import user_data_path

    return user_data_path("graspmatch", appauthor=False) / "databases" / name


def resolve_database_path(path: str | Path | None) -> Path:
    """The folder of a ``--database`` value: ``None``/``"builtin"``, a named database (when no
    folder of that name exists here), or a folder."""
    if path in (None, "builtin"):
        return builtin_database_path()
    if str(path) in NAMED_DATABASES and not Path(path).exists():
        return named_database_path(str(path))
    return Path(path).expanduser()


class Database:
    """A loaded grasp database (records in name order)."""

    def __init__(self, root: str | Path, records: list[GraspRecord], name: str = "database") -> None:
        self.root = Path(root)
        self.records = records
        self.name = name
        self._objects: dict[str, GraspObject] = {}

    def __len__(self) -> int:
        return len(self.records)

    @property
    def names(self) -> list[str]:
        return [r.name for r in self.records]

    def record(self, name: str) -> GraspRecord:
        for r in self.records:
            if r.name == name:
                return r
        raise DatabaseError(f"{self.root}: no record named {name!r}; records: {', '.join(self.names)}")

    def hand_params(self):
        """The hand the records were recorded with (:class:`graspmatch.hand.anatomy.HandParams`):
        their shared size, or the default hand when they have none in common.  Synthesis poses
        this hand, since the records' joint angles and wrist poses hold for it (an imported human
        database is retargeted to a hand of the source hand's proportions, not the default's)."""
        from graspmatch.hand.anatomy import HandParams

        sizes = {r.hand.params() for r in self.records}
        return sizes.pop() if len(sizes) == 1 else HandParams()

    def mesh_path(self, record: GraspRecord) -> Path:
        return (self.root / record.object.mesh).resolve()

    def object(self, record: GraspRecord) -> GraspObject:
        """The record's object, loaded once (records of the same mesh, units and up axis share it)."""
        if record.name not in self._objects:
            p = self.mesh_path(record)
            if not p.exists():
                raise DatabaseError(
                    f"{self.root / 'records' / (record.name + '.json')}: mesh {record.object.mesh} not found"
                )
            key = f"{p}|{record.object.units}|{record.object.up}"
            if key not in self._objects:
                self._objects[key] = load_object(p, units=record.object.units, up=record.object.up, name=p.stem)
            self._objects[record.name] = self._objects[key]
        return self._objects[record.name]

    def region_mask(self, record: GraspRecord) -> np.ndarray | None:
        """(F,) faces whose centroid lies in the record's region (None for the whole object)."""
        if record.region is None:
            return None
        from graspmatch.region import Region

        return Region.model_validate(record.region).face_mask(self.object(record), base_dir=self.root)

    def region_points(self, record: GraspRecord, params: Params = Params()):
        """Oriented points of the record's grasped region (whole object if it has none); the
        whole-surface sample is drawn once per object (records of one object share it)."""
        from graspmatch.region import Region

        region = None if record.region is None else Region.model_validate(record.region)
        obj = self.object(record)
        key = (id(obj), params.points_per_m2, params.seed)
        cache = self.__dict__.setdefault("_surface_samples", {})
        if key not in cache:
            cache[key] = sample_oriented_points(obj, params.points_per_m2, seed=params.seed)
        return restrict_points(obj, cache[key], region, self.root)

    # ------------------------------------------------------------------ cache
    def content_hash(self, params: Params) -> str:
        h = hashlib.sha256()
        h.update(f"cache-v{CACHE_VERSION}".encode())
        keys = (
            params.points_per_m2,
            params.features_per_m2,
            params.alpha_m_per_rad,
            params.match_epsilon_fraction,
            params.weight_smoothing,
            params.seed,
        )
        h.update(repr(keys).encode())
        # each mesh file is read once per version (many records share one; a query hashes again)
        digests = self.__dict__.setdefault("_mesh_digests", {})
        for r in self.records:
            h.update(r.model_dump_json().encode())
            mesh = self.mesh_path(r)
            if not mesh.is_file():
                raise DatabaseError(f"{self.root / 'records' / (r.name + '.json')}: mesh {r.object.mesh} not found")
            st = mesh.stat()
            key = (mesh, st.st_mtime_ns, st.st_size)
            if key not in digests:
                digests[key] = hashlib.sha256(mesh.read_bytes()).digest()
            h.update(digests[key])
            part = (r.region or {}).get("mesh")
            if isinstance(part, dict) and isinstance(part.get("path"), str):
                part_path = self.root / part["path"]
                if part_path.is_file():  # a region's part mesh is an input too
                    h.update(part_path.read_bytes())
        return h.hexdigest()[:16]

    def _cache_dir(self) -> Path:
        d = self.root / "cache"
        try:
            d.mkdir(exist_ok=True)
            fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=d)  # its own name: processes share d
            os.close(fd)
            os.unlink(probe)
            return d
        except OSError:
            alt = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "graspmatch"
            alt.mkdir(parents=True, exist_ok=True)
            return alt

    def cache_path(self, params: Params | None = None) -> Path:
        """Where the cache for these records, meshes and parameters is (it may not exist yet)."""
        return self._cache_dir() / f"match-{self.content_hash(params or Params())}.npz"

    def pose_features(
        self, params: Params = Params(), progress: Callable[[str], None] | None = None
    ) -> list[PoseFeatures]:
        """Hand features, thresholds and weights of every pose, from the cache or rebuilt.

        ``progress`` is called with each record's name while a rebuild computes its weights.
        """
        cache = self.cache_path(params)
        if cache.exists():
            try:
                feats, packed = _read_pose_features(cache, len(self.records))
                if not packed:  # a cache of the one-array-per-pose layout: rewrite it packed
                    with contextlib.suppress(OSError):
                        _write_pose_features(cache, feats)
                return feats
            except (OSError, KeyError, ValueError):
                pass  # corrupt or stale: rebuild
        feats = compute_pose_features(self, params, progress=progress)
        _write_pose_features(cache, feats)
        return feats


def _read_pose_features(cache: Path, n: int) -> tuple[list[PoseFeatures], bool]:
    """The poses' features from a cache file, and whether it was in the packed layout (a few
    arrays for all poses; reading 3 arrays per pose of a 289-pose database took 0.29 s, most of a
    match query) rather than one array per pose and field (still read)."""
    with np.load(cache) as z:
        if "offsets" in z.files:
            off = z["offsets"]
            if len(off) != n + 1:
                raise ValueError(f"{cache}: {len(off) - 1} poses, expected {n}")
            V, W, E = z["values"], z["weights"], z["epsilon"]
            return [PoseFeatures(V[off[i] : off[i + 1]], W[off[i] : off[i + 1]], float(E[i])) for i in range(n)], True
        return [PoseFeatures(z[f"v{i}"], z[f"w{i}"], float(z[f"e{i}"])) for i in range(n)], False


def _write_pose_features(cache: Path, feats: list[PoseFeatures]) -> None:
    """Write the packed layout (:func:`_read_pose_features`) atomically (a temporary file, then
    a rename: a reader never sees half a cache)."""
    arrays = {  # a leading empty block each, so that a database of no poses writes too
        "values": np.concatenate([np.zeros((0, 3)), *(np.reshape(f.values, (-1, 3)) for f in feats)]),
        "weights": np.concatenate([np.zeros(0), *(np.reshape(f.weights, -1) for f in feats)]),
        "epsilon": np.array([f.epsilon for f in feats], dtype=np.float64),
        "offsets": np.cumsum([0, *(len(f.values) for f in feats)]).astype(np.int64),
    }
    fd, tmp = tempfile.mkstemp(dir=cache.parent, suffix=".npz.tmp")
    os.close(fd)
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, cache)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def record_features(record: GraspRecord) -> FeatureSet:
    """All-pairs hand features of a record's contacts (Sec. III-A)."""
    return hand_features(record.contact_positions, record.contact_normals)


def pose_epsilon(values: np.ndarray, params: Params) -> float:
    """isMatch threshold of Eq. 8 (our reading): a fraction of the largest Dist between two
    features of the pose's own feature set."""
    from graspmatch.features import scaled

    S = scaled(values, params.alpha_m_per_rad)
    if len(S) < 2:
        return float(params.match_epsilon_fraction * np.linalg.norm(S, axis=1).max(initial=0.0))
    diff = S[:, None, :] - S[None, :, :]
    return float(params.match_epsilon_fraction * np.sqrt((diff**2).sum(-1)).max())


def compute_pose_features(
    db: Database,
    params: Params = Params(),
    progress: Callable[[str], None] | None = None,
    jobs: int | None = None,
) -> list[PoseFeatures]:
    """Eq. 5: w_ik = matchCount(Q_i, P_ik) / (sum_{l != i} matchCount(P_l, P_ik) + smoothing).

    The numerator counts features of pose i's own object *region* (the grasped part, Fig. 16)
    within epsilon_i of P_ik; the denominator counts features of the other poses.  The
    smoothing term (``params.weight_smoothing``, one pseudo-match) keeps a feature found in no
    other pose finite.

    The numerator is a Monte-Carlo count over random pairs of the region's points at the paper's
    density (1000 per cm^2).  Above :data:`MAX_REGION_FEATURES` pairs it is counted on that many
    pairs and scaled up by ``pairs / MAX_REGION_FEATURES`` (:func:`region_match_counts`): the
    same expected count, at a bounded cost per pose.  The records are grouped by object (one mesh
    load and one surface sample per object) and the objects shared out over ``jobs`` forked
    processes (None: every core); every record's counts depend only on the record, so the result
    is the same for any number of jobs.
    """
    from graspmatch.features import scaled

    alpha = params.alpha_m_per_rad
    hand_vals = [record_features(r).values for r in db.records]
    eps = [pose_epsilon(v, params) for v in hand_vals]
    nums = _numerators(db, params, hand_vals, eps, progress, jobs)
    # every pose's hand features in one tree (the same counts as one tree per pose, in one query
    # per pose instead of one per pair of poses), less the pose's own features
    all_hand = cKDTree(np.concatenate([scaled(v, alpha) for v in hand_vals]))
    out = []
    for i in range(len(db.records)):
        P = scaled(hand_vals[i], alpha)
        den = all_hand.query_ball_point(P, eps[i], return_length=True) - cKDTree(P).query_ball_point(
            P, eps[i], return_length=True
        )
        w = nums[i] / (den.astype(float) + params.weight_smoothing)
        out.append(PoseFeatures(hand_vals[i], w, eps[i]))
    return out


#: Most random region pairs the Eq. 5 numerator is counted on per pose (more are scaled from
#: these).  At this many pairs a count's relative standard deviation is below 1 % wherever the
#: full-density count is above 10,000 x (pairs / 40,000), i.e. for the features that carry weight.
MAX_REGION_FEATURES = 40_000


def region_match_counts(pts, P: np.ndarray, eps: float, params: Params) -> np.ndarray:
    """Estimated matchCount(Q_i, P_ik) of Eq. 5: the number of the region's pair features (at
    ``params.features_per_m2``) within ``eps`` of each scaled hand feature ``P`` (k, 3)."""
    full = max(round(pts.area_m2 * params.features_per_m2), 1)
    count = min(full, MAX_REGION_FEATURES)
    of = object_features(pts, count, seed=params.seed + 1)
    tree = cKDTree(of.scaled(params.alpha_m_per_rad), balanced_tree=False, compact_nodes=False)
    num = tree.query_ball_point(P, eps, return_length=True).astype(float)
    return num * (full / count)


def _object_numerators(
    db: Database, idx: list[int], params: Params, hand_vals: list[np.ndarray], eps: list[float]
) -> list[np.ndarray]:
    from graspmatch.features import scaled

    return [
        region_match_counts(
            db.region_points(db.records[i], params), scaled(hand_vals[i], params.alpha_m_per_rad), eps[i], params
        )
        for i in idx
    ]


_NUM_CTX: tuple[Any, ...] | None = None  # what the forked numerator workers inherit


def _numerator_work(idx: list[int]) -> list[np.ndarray]:
    assert _NUM_CTX is not None
    return _object_numerators(*_NUM_CTX[:1], idx, *_NUM_CTX[1:])


def _numerators(
    db: Database,
    params: Params,
    hand_vals: list[np.ndarray],
    eps: list[float],
    progress: Callable[[str], None] | None,
    jobs: int | None,
) -> list[np.ndarray]:
    """Eq. 5 numerators of every record, grouped by object, in forked workers when it pays."""
    import multiprocessing as mp

    from graspmatch._parallel import forked_pool

    groups: dict[str, list[int]] = {}
    for i, r in enumerate(db.records):
        groups.setdefault(f"{db.mesh_path(r)}|{r.object.units}|{r.object.up}", []).append(i)
    work = list(groups.values())
    n_jobs = min(_resolve_jobs(jobs), len(work))
    nums: list[np.ndarray | None] = [None] * len(db.records)

    def done(idx: list[int], res: list[np.ndarray]) -> None:
        for i, n in zip(idx, res, strict=True):
            nums[i] = n
            if progress:
                progress(db.records[i].name)

    if n_jobs <= 1 or "fork" not in mp.get_all_start_methods():
        for idx in work:
            done(idx, _object_numerators(db, idx, params, hand_vals, eps))
    else:
        global _NUM_CTX
        _NUM_CTX = (db, params, hand_vals, eps)
        try:
            # largest objects first, so no worker is left with a big one at the end
            order = sorted(range(len(work)), key=lambda k: -len(work[k]))
            with forked_pool(n_jobs) as pool:
                for k, res in zip(order, pool.imap(_numerator_work, [work[k] for k in order]), strict=True):
                    done(work[k], res)
        finally:
            _NUM_CTX = None
    return [n if n is not None else np.zeros(0) for n in nums]


def _resolve_jobs(jobs: int | None) -> int:
    if jobs is not None and jobs > 0:
        return int(jobs)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def region_points(obj: GraspObject, region, params: Params = Params(), base_dir: Path | None = None):
    """Oriented points of ``obj`` restricted to ``region`` (a Region or None).

    Points are sampled over the whole surface at the paper's density and kept where the region
    selects them (by position, so a coarse mesh with large faces is cut exactly); the sampled
    area is scaled by the kept fraction.
    """
    return restrict_points(obj, sample_oriented_points(obj, params.points_per_m2, seed=params.seed), region, base_dir)


def restrict_points(obj: GraspObject, pts, region, base_dir: Path | None = None):
    """The oriented points ``pts`` of ``obj`` that ``region`` keeps (all of them for None)."""
    if region is None:
        return pts
    keep = region.point_mask(obj, pts, base_dir=base_dir)
    if keep.sum() < 2:
        from graspmatch.errors import InputFileError

        raise InputFileError(region.source, "the region keeps fewer than 2 sample points of the object")
    return pts.subset(keep)


def load_database(path: str | Path | None = None) -> Database:
    """Load a database folder (``None`` or ``"builtin"`` for the shipped one, a name of
    :data:`NAMED_DATABASES` for a locally built one)."""
    root = resolve_database_path(path)
    meta_path = root / "database.json"
    if not meta_path.exists():
        if str(path) in NAMED_DATABASES:
            raise DatabaseError(
                f"{root}: the {path} database is not built yet; build it with 'graspmatch db import {path}'"
            )
        raise DatabaseError(
            f"{root}: not a graspmatch database (no database.json); build one with 'graspmatch db build'"
        )
    meta = read_json_file(meta_path, "the database file", database_error)
    if not isinstance(meta, dict) or meta.get("format") != DB_FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise DatabaseError(f"{meta_path}: format is {found!r}, expected {DB_FORMAT!r}")
    problem = database_meta_problem(meta, root)
    if problem:
        raise DatabaseError(f"{meta_path}: {problem}")
    files = sorted((root / "records").glob("*.json"))
    if not files:
        raise DatabaseError(f"{root}: the database has no records")
    records = [load_record(f) for f in files]
    order = meta.get("order")
    if order:
        rank = {n: i for i, n in enumerate(order)}
        records.sort(key=lambda r: (rank.get(r.name, len(rank)), r.name))
    return Database(root, records, meta.get("name", root.name))


def database_meta_problem(meta: dict[str, Any], root: Path) -> str | None:
    """What is wrong with a parsed ``database.json`` of the database at ``root`` beyond its
    format (a version this graspmatch cannot read, an ``order`` that is not a list of the
    record names, a name that is not a string), or None."""
    from graspmatch._checks import check_version

    try:
        check_version(meta, DB_VERSION, "database", ValueError)
    except ValueError as e:
        return str(e)
    if "name" in meta and not isinstance(meta["name"], str):
        return f"name must be a string, got {meta['name']!r}"
    order = meta.get("order")
    if order is None:
        return None
    if not isinstance(order, list) or not all(isinstance(n, str) for n in order):
        return "order must be a list of record names"
    stems = {f.stem for f in (root / "records").glob("*.json")}
    missing = [n for n in order if n not in stems]
    if missing:
        return f"order lists {missing[0]!r}, but there is no records/{missing[0]}.json" + (
            f" (and {len(missing) - 1} more missing)" if len(missing) > 1 else ""
        )
    return None


def write_database_meta(root: Path, name: str, order: list[str]) -> None:
    root.mkdir(parents=True, exist_ok=True)
    (root / "records").mkdir(exist_ok=True)
    (root / "meshes").mkdir(exist_ok=True)
    meta = {"format": DB_FORMAT, "version": DB_VERSION, "name": name, "order": order}
    (root / "database.json").write_text(json.dumps(meta, indent=1) + "\n")
