"""Catalogues: ``graspmatch batch`` synthesises grasps for many objects, resumably, on Dask.

Inputs are mesh files, folders (searched for mesh files) and CSV manifests with the columns
``path[,units,up,mass_kg,region]`` (a header row naming them is optional; relative paths are
relative to the manifest).  Every :func:`graspmatch.pipeline.synthesize` option applies to all
objects; a manifest's cells override ``units``, ``up``, ``mass_kg`` and ``region`` per object.

Output folder ``DIR``::

    DIR/<object>/            exactly what ``synthesize --out`` writes (grasps.json, object.ply, GLBs)
    DIR/summary.csv, .json   one row per object (see :data:`SUMMARY_COLUMNS`)
    DIR/index.html           thumbnails of each object's best grasp, linking to its viewer page
    DIR/_batch/records/      one JSON record per object: its resume key and its summary row
    DIR/_batch/thumbs/       the thumbnails (PNG, :mod:`graspmatch.render`)
    DIR/_batch/view/         each object's viewer page (``graspmatch view --export``)
    DIR/_batch/tmp/          folders being written (removed at the start of every run)

Resumption: an object is skipped when its record holds the same *key* (a SHA-256 of the input
file's bytes, the options, the files the options name, the database's content hash and the
graspmatch version) and, for a success, its folder exists.  Each object's folder is written
under ``_batch/tmp`` and renamed into place after its record is written; the old record and
folder are removed first.  So a run killed at any moment (``kill -9`` included) leaves only
complete folders, and an object counts as done only when both its record and its folder are in
place.

Parallelism: one Dask task per object.  By default a ``distributed.LocalCluster`` of
``workers`` single-threaded worker processes, each running synthesis with ``jobs=1`` (a worker
is a daemon process and cannot start synthesize's pose processes; and ``--workers 1`` then uses
one core, so that N workers use N); ``scheduler="tcp://HOST:PORT"`` uses an existing
cluster instead (its workers must import graspmatch and see ``DIR`` and the inputs at the same
paths).  The database's feature cache is built (or read) once, here, before any task starts, and
broadcast to every worker inside a :class:`PreloadedDatabase`: no worker computes it.
"""

from __future__ import annotations

import csv
import hashlib
import html
import inspect
import json
import os
import re
import shutil
import time
import uuid
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from graspmatch._version import __version__
from graspmatch.database.store import Database, PoseFeatures
from graspmatch.errors import GraspmatchError, InputFileError, OptionError
from graspmatch.params import Params

#: Mesh file suffixes a folder input is searched for (what :func:`graspmatch.objects.load_object` reads).
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")

#: Manifest columns, in order (``path`` required, the others may be empty or absent).
MANIFEST_COLUMNS = ("path", "units", "up", "mass_kg", "region")

#: Columns of summary.csv (summary.json rows hold these and a few more, see :func:`run_object`).
SUMMARY_COLUMNS = (
    "object",
    "status",
    "reason",
    "warnings",
    "pose",
    "Q",
    "contacts_achieved",
    "contacts_desired",
    "max_penetration_m",
    "grasps",
    "seconds",
    "folder",
    "input",
    "resumed",
)

#: The folder of the batch's own files inside DIR (never an object name).
BATCH_DIR = "_batch"

#: Options of synthesize that batch sets itself (never passed through).
_RESERVED = ("mesh_or_path", "progress")

#: Record format tag.
RECORD_FORMAT = "graspmatch.batch.record"


# ----------------------------------------------------------------------------- the database


class PreloadedDatabase(Database):
    """A database whose match features are held in memory (built or read once by the client).

    Pickled to every Dask worker; :meth:`pose_features` returns the held features when the
    parameters give the same cache key, and only otherwise falls back to the on-disk cache
    (counted in :attr:`misses`, which the summary reports per object).

    Attributes:
        features: cache key (``Database.content_hash``) -> the features of every pose.
        misses: how many calls in this process needed the fallback.
    """

    def __init__(self, db: Database, params: Sequence[Params]) -> None:
        super().__init__(db.root, list(db.records), name=db.name)
        self.features: dict[str, list[PoseFeatures]] = {}
        for p in params:
            self.features[db.content_hash(p)] = db.pose_features(p)
        self.misses = 0

    def pose_features(self, params: Params = Params(), progress: Callable[[str], None] | None = None) -> list:
        key = self.content_hash(params)
        if key in self.features:
            return list(self.features[key])
        self.misses += 1
        return super().pose_features(params, progress=progress)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_objects"] = {}  # loaded lazily from the record meshes where needed
        state["misses"] = 0
        return state


def _database_params(options: dict[str, Any]) -> list[Params]:
    """The parameter sets synthesize will ask the database's features for (mode and seed)."""
    return [Params(mode=options.get("mode", "fast"), seed=int(options.get("seed", 0)))]  # type: ignore[arg-type]


def prepare_database(options: dict[str, Any]) -> PreloadedDatabase:
    """Load the database named by ``options["database"]`` and build or read its feature cache."""
    from graspmatch.database.store import load_database

    database = options.get("database", "builtin")
    if isinstance(database, PreloadedDatabase):
        return database
    db = (
        database
        if isinstance(database, Database)
        else load_database(None if database in (None, "builtin") else database)
    )
    return PreloadedDatabase(db, _database_params(options))


# ----------------------------------------------------------------------------- inputs


@dataclass(frozen=True)
class BatchItem:
    """One object of a batch.

    Attributes:
        name: its output folder's name (unique in the batch).
        source: the mesh path (absolute) or ``builtin:NAME``.
        overrides: per-object options from a manifest row (units, up, mass_kg, region).
    """

    name: str
    source: str
    overrides: dict[str, Any] = field(default_factory=dict)


def _safe_name(stem: str) -> str:
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._") or "object"
    return s


def _manifest_rows(path: Path) -> list[tuple[str, dict[str, Any]]]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise InputFileError(path, f"cannot be read as a CSV manifest ({e})") from None
    rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
    if rows and rows[0][0].strip().lower() == "path":
        header = [c.strip().lower() for c in rows[0]]
        unknown = [c for c in header if c not in MANIFEST_COLUMNS]
        if unknown:
            raise InputFileError(
                path, f"unknown column(s) {', '.join(unknown)}; columns are {', '.join(MANIFEST_COLUMNS)}"
            )
        rows = rows[1:]
    else:
        header = list(MANIFEST_COLUMNS)
    out = []
    for i, r in enumerate(rows, 1):
        if len(r) > len(header):
            raise InputFileError(path, f"row {i} has {len(r)} cells; columns are {', '.join(header)}")
        cells = {k: v.strip() for k, v in zip(header, r, strict=False) if v.strip()}
        if "path" not in cells:
            raise InputFileError(path, f"row {i} has no path")
        over: dict[str, Any] = {}
        for k in ("units", "up"):
            if k in cells:
                over[k] = cells[k]
        if "mass_kg" in cells:
            try:
                over["mass_kg"] = float(cells["mass_kg"])
            except ValueError:
                raise InputFileError(path, f"row {i}: mass_kg {cells['mass_kg']!r} is not a number") from None
        if "region" in cells:
            reg = cells["region"]
            over["region"] = reg if reg.lstrip().startswith("{") else str((path.parent / reg).resolve())
        src = cells["path"]
        if not src.startswith("builtin:"):
            src = str((path.parent / src).resolve())
        out.append((src, over))
    return out


def collect_inputs(inputs: Iterable[str | Path]) -> list[BatchItem]:
    """The objects named by ``inputs`` (files, folders, manifests, ``builtin:NAME``), in order.

    Names are the file stems made safe for a folder name and unique (``mug``, ``mug-2``, ...).

    Raises:
        InputFileError: an input that does not exist, or an unreadable manifest.
        OptionError: no object at all.
    """
    sources: list[tuple[str, dict[str, Any]]] = []
    for inp in inputs:
        s = str(inp)
        if s.startswith("builtin:"):
            sources.append((s, {}))
            continue
        p = Path(s)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.is_file() and q.suffix.lower() in MESH_SUFFIXES)
            if not found:
                raise InputFileError(p, f"folder holds no mesh file ({', '.join(MESH_SUFFIXES)})")
            sources.extend((str(q.resolve()), {}) for q in found)
        elif p.suffix.lower() == ".csv":
            if not p.is_file():
                raise InputFileError(p, "no such manifest")
            sources.extend(_manifest_rows(p))
        elif p.is_file():
            sources.append((str(p.resolve()), {}))
        else:
            raise InputFileError(p, "no such file or folder")
    if not sources:
        raise OptionError("no input objects: give mesh files, folders or CSV manifests")
    used = {BATCH_DIR}
    items = []
    for src, over in sources:
        stem = src.split(":", 1)[1] if src.startswith("builtin:") else Path(src).stem
        base = _safe_name(stem)
        name, k = base, 1
        while name.lower() in used:
            k += 1
            name = f"{base}-{k}"
        used.add(name.lower())
        items.append(BatchItem(name, src, over))
    return items


# ----------------------------------------------------------------------------- keys


def _option_value_for_key(value: Any) -> Any:
    """JSON-able form of an option value; a value naming a file contributes the file's hash."""
    if isinstance(value, Database):
        return {"database": str(value.root)}
    if isinstance(value, (str, Path)) and not str(value).lstrip().startswith("{"):
        p = Path(value)
        try:
            if p.is_file():
                return {"file": str(value), "sha256": hashlib.sha256(p.read_bytes()).hexdigest()}
        except OSError:
            pass
        return str(value)
    if isinstance(value, (int, float, bool)) or value is None:
        return value
    try:
        return json.loads(json.dumps(value, default=str))
    except (TypeError, ValueError):
        return repr(value)


def item_key(item: BatchItem, options: dict[str, Any], database_key: str) -> str:
    """The resume key of one object (see the module docstring)."""
    h = hashlib.sha256()
    h.update(f"graspmatch {__version__}\n".encode())
    if item.source.startswith("builtin:"):
        h.update(item.source.encode())
    else:
        try:
            h.update(Path(item.source).read_bytes())
        except OSError as e:
            h.update(f"unreadable: {e}".encode())
    opts = {k: _option_value_for_key(v) for k, v in sorted({**options, **item.overrides}.items()) if k != "database"}
    h.update(json.dumps(opts, sort_keys=True).encode())
    h.update(database_key.encode())
    return h.hexdigest()[:32]


# ----------------------------------------------------------------------------- one object


def _paths(root: Path, name: str) -> dict[str, Path]:
    b = root / BATCH_DIR
    return {
        "folder": root / name,
        "record": b / "records" / f"{name}.json",
        "thumb": b / "thumbs" / f"{name}.png",
        "view": b / "view" / f"{name}.html",
        "tmp": b / "tmp",
    }


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _remove_tree(path: Path, trash: Path) -> None:
    """Remove a folder: renamed out of the way first (atomic), then deleted."""
    if not path.exists():
        return
    trash.mkdir(parents=True, exist_ok=True)
    gone = trash / f"{path.name}.{uuid.uuid4().hex}.old"
    os.replace(path, gone)
    shutil.rmtree(gone, ignore_errors=True)


def _row_from_json(data: dict[str, Any]) -> dict[str, Any]:
    """Summary fields of a grasps.json (best grasp first)."""
    grasps = data.get("grasps") or []
    best = grasps[0] if grasps else {}
    q = best.get("quality") or {}
    return {
        "pose": best.get("pose"),
        "Q": q.get("Q"),
        "contacts_achieved": best.get("contacts_achieved"),
        "contacts_desired": best.get("contacts_desired"),
        "max_penetration_m": best.get("max_penetration_m"),
        "grasps": len(grasps),
        "synthesis_seconds": (data.get("seconds") or {}).get("total"),
    }


def _thumbnail(folder: Path, out: Path) -> None:
    """The best grasp of a result folder as a PNG (the existing renderer)."""
    from graspmatch.commands.render import render_grasps_file

    tmp = out.parent / f".{out.stem}.{uuid.uuid4().hex}"
    try:
        data = json.loads((folder / "grasps.json").read_text())
        best = {**data, "grasps": data["grasps"][:1]}
        gj = folder / f".thumb-{uuid.uuid4().hex}.json"
        gj.write_text(json.dumps(best))
        try:
            (png,) = render_grasps_file(gj, tmp, size=(320, 240))
        finally:
            gj.unlink()
        out.parent.mkdir(parents=True, exist_ok=True)
        os.replace(png, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run_object(job: dict[str, Any], database: Database | None = None) -> dict[str, Any]:
    """Synthesise one object of a batch and put its outputs in place (a Dask task).

    Args:
        job: ``{"root", "name", "source", "options", "key"}`` (see :func:`batch`).
        database: the database (a :class:`PreloadedDatabase` broadcast by the client).

    Returns:
        The object's summary row.  Never raises for a problem with the object: a
        :class:`GraspmatchError` (bad mesh, no grasp) or any other exception becomes
        ``status = "error"`` with the message as ``reason``.
    """
    from graspmatch.pipeline import synthesize, write_outputs

    t0 = time.perf_counter()
    root = Path(job["root"])
    name = job["name"]
    paths = _paths(root, name)
    options = dict(job["options"])
    output_options = {k: options.pop(k) for k in OUTPUT_OPTIONS if k in options}
    if database is not None:
        options["database"] = database
    misses0 = getattr(database, "misses", 0)
    row: dict[str, Any] = {
        "object": name,
        "input": job["source"],
        "status": "ok",
        "reason": "",
        "folder": name,
        "resumed": False,
    }
    tmp = paths["tmp"] / f"{name}.{uuid.uuid4().hex}"
    notes = []
    try:
        try:
            with warnings.catch_warnings(record=True) as caught:  # into the summary, not the worker's stderr
                warnings.simplefilter("always")
                res = synthesize(job["source"], **options)
                write_outputs(res, tmp, **output_options)
            del res
            data = json.loads((tmp / "grasps.json").read_text())
            row.update(_row_from_json(data))
        except GraspmatchError as e:
            row.update(status="error", reason=str(e), folder="")
        except Exception as e:  # any failure of one object is a row, never the end of the batch
            row.update(status="error", reason=f"{type(e).__name__}: {e}", folder="")
        row["warnings"] = "; ".join(dict.fromkeys(str(w.message) for w in caught))
        if row["status"] == "ok":
            try:
                _thumbnail(tmp, paths["thumb"])
                row["thumbnail"] = paths["thumb"].relative_to(root).as_posix()
            except Exception as e:
                notes.append(f"no thumbnail ({type(e).__name__}: {e})")
            try:
                from graspmatch.viewer import export_html

                export_html(tmp, paths["view"])
                row["view"] = paths["view"].relative_to(root).as_posix()
            except Exception as e:
                notes.append(f"no viewer page ({type(e).__name__}: {e})")
        row["reason"] = "; ".join([r for r in [row["reason"], *notes] if r])
        row["features"] = "preloaded" if getattr(database, "misses", 0) == misses0 else "recomputed"
        row["seconds"] = time.perf_counter() - t0
        # commit: old record and folder out, new record in, then the folder renamed into place
        paths["record"].unlink(missing_ok=True)
        _remove_tree(paths["folder"], paths["tmp"])
        record = {"format": RECORD_FORMAT, "key": job["key"], "row": row}
        _write_atomic(paths["record"], (json.dumps(record, indent=1) + "\n").encode())
        if row["status"] == "ok":
            os.replace(tmp, paths["folder"])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return row


def _done_row(root: Path, name: str, key: str, retry_failed: bool) -> dict[str, Any] | None:
    """The recorded row of a finished object with this key, or None if it must be (re)done."""
    paths = _paths(root, name)
    try:
        rec = json.loads(paths["record"].read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("format") != RECORD_FORMAT or rec.get("key") != key:
        return None
    row = rec.get("row")
    if not isinstance(row, dict):
        return None
    if row.get("status") == "ok" and not (paths["folder"] / "grasps.json").is_file():
        return None
    if row.get("status") != "ok" and retry_failed:
        return None
    return {**row, "resumed": True}


# ----------------------------------------------------------------------------- summary


def write_summary(root: Path, rows: list[dict[str, Any]]) -> None:
    """``summary.csv``, ``summary.json`` and ``index.html`` of the batch in ``root``."""
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(SUMMARY_COLUMNS), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in SUMMARY_COLUMNS})
    _write_atomic(root / "summary.csv", buf.getvalue().encode())
    n_ok = sum(r["status"] == "ok" for r in rows)
    summary = {
        "format": "graspmatch.batch.summary",
        "graspmatch_version": __version__,
        "objects": len(rows),
        "ok": n_ok,
        "failed": len(rows) - n_ok,
        "rows": rows,
    }
    _write_atomic(root / "summary.json", (json.dumps(summary, indent=1) + "\n").encode())
    _write_atomic(root / "index.html", index_html(rows).encode())


def _fmt(x: Any, spec: str) -> str:
    return "" if x is None else format(x, spec)


def index_html(rows: list[dict[str, Any]]) -> str:
    """A page of thumbnails of each object's best grasp, each linking to the object's viewer page."""
    cards = []
    for r in rows:
        e = html.escape
        name = e(str(r["object"]))
        if r["status"] == "ok":
            img = (
                f'<img src="{e(r["thumbnail"])}" alt="best grasp of {name}" width="320" height="240">'
                if r.get("thumbnail")
                else '<div class="noimg">no thumbnail</div>'
            )
            body = (
                f"<b>{name}</b><br>{e(str(r.get('pose') or ''))} &middot; Q {_fmt(r.get('Q'), '.3g')} &middot; "
                f"{r.get('contacts_achieved')}/{r.get('contacts_desired')} contacts &middot; "
                f"{r.get('grasps')} grasp(s)"
            )
            target = r.get("view") or f"{r['folder']}/grasps.json"
            cards.append(f'<a class="card" href="{e(target)}">{img}<div>{body}</div></a>')
        else:
            cards.append(
                f'<div class="card error"><div class="noimg">error</div><div><b>{name}</b>'
                f'<div class="reason">{e(str(r.get("reason") or ""))}</div></div></div>'
            )
    n_ok = sum(r["status"] == "ok" for r in rows)
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>graspmatch batch: {len(rows)} objects</title>
<style>
body {{ font: 14px system-ui, sans-serif; margin: 1.5em; background: #f4f5f7; }}
.grid {{ display: flex; flex-wrap: wrap; gap: 12px; }}
.card {{ width: 320px; background: #fff; border-radius: 6px; overflow: hidden; color: inherit;
        text-decoration: none; box-shadow: 0 1px 3px #0002; }}
.card div {{ padding: 6px 8px; }}
.card.error {{ border: 2px solid #c33; }}
.noimg {{ height: 228px; display: flex; align-items: center; justify-content: center; color: #888; }}
.reason {{ max-height: 7.5em; overflow: auto; padding: 0; }}
</style></head><body>
<h1>graspmatch batch</h1>
<p>{n_ok} of {len(rows)} objects with grasps; {len(rows) - n_ok} failed (reasons in summary.csv).
Each picture opens the object's viewer page.</p>
<div class="grid">
{chr(10).join(cards)}
</div></body></html>
"""


# ----------------------------------------------------------------------------- the batch


def synthesize_option_names() -> list[str]:
    """The keyword options :func:`graspmatch.pipeline.synthesize` takes (passed through)."""
    from graspmatch.pipeline import synthesize

    return [
        n
        for n, p in inspect.signature(synthesize).parameters.items()
        if p.kind is inspect.Parameter.KEYWORD_ONLY and n not in _RESERVED
    ] + list(OUTPUT_OPTIONS)


#: Options of :func:`graspmatch.pipeline.write_outputs` (how each object's files are written).
OUTPUT_OPTIONS = ("hand_geometry", "animation")


def _cluster_client(workers: int, scheduler: str | None):
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except OSError as e:
            raise OptionError(f"--scheduler {scheduler}: cannot connect ({e})") from None
    # one thread per worker, also in the libraries that start their own (BLAS, Mesa's llvmpipe renderer)
    single = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "LP_NUM_THREADS")}
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
        env=single,
    )
    return Client(cluster), cluster


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


Listener = Callable[[dict[str, Any], int, int], None]


def batch(
    inputs: str | Path | Iterable[str | Path],
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = False,
    on_result: Listener | None = None,
    on_start: Callable[[int, int], None] | None = None,
    **options: Any,
) -> list[dict[str, Any]]:
    """Synthesise grasps for many objects into ``out`` (see the module docstring).

    Args:
        inputs: mesh files, folders, CSV manifests or ``builtin:NAME`` (one or an iterable).
        out: the output folder (created).
        workers: worker processes of the local Dask cluster (default: the cores); ``0`` runs
            every object in this process, without Dask.
        scheduler: ``tcp://HOST:PORT`` of an existing Dask scheduler (then ``workers`` is unused).
        retry_failed: redo objects whose recorded result is an error (otherwise skipped like
            finished ones when nothing changed).
        on_result: called with (row, done, total) as each object finishes or is skipped.
        on_start: called with (to_run, total) once the work is known.
        **options: :func:`graspmatch.pipeline.synthesize` options for every object
            (``mode``, ``database``, ``top``, ``task``, ``seed``, ...).

    Returns:
        The summary rows, in input order (as in ``summary.json``).

    Raises:
        OptionError: an option synthesize does not take, a bad worker count or scheduler.
        InputFileError: an input that does not exist.
    """
    known = synthesize_option_names()
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise OptionError(f"unknown synthesize option(s) {', '.join(unknown)}; options are {', '.join(known)}")
    if workers is not None and workers < 0:
        raise OptionError(f"--workers must be 0 (this process) or more, got {workers}")
    n_workers = default_workers() if workers is None else workers
    in_dask = bool(scheduler) or n_workers > 0
    jobs = options.pop("jobs", None)
    if in_dask:
        # Dask's worker processes are daemons, which cannot start the processes of synthesize's
        # jobs; each worker runs one object at a time in one process, more cores take more workers.
        if jobs not in (None, 0, 1):  # None, 0: the default (every core), taken as 1 here
            raise OptionError(
                f"--jobs {jobs} cannot be used with Dask workers (a worker runs one object in one process); "
                "use --workers N for N cores, or --workers 0 to run every object here with --jobs"
            )
        jobs = 1
    if isinstance(inputs, (str, Path)):
        inputs = [inputs]
    items = collect_inputs(inputs)
    root = Path(out)
    if root.exists() and not root.is_dir():
        raise InputFileError(root, "exists and is not a folder")
    root.mkdir(parents=True, exist_ok=True)
    paths = _paths(root, "_")
    shutil.rmtree(paths["tmp"], ignore_errors=True)  # leftovers of a killed run
    db = prepare_database(options)
    db_key = "|".join(sorted(db.features))
    options = {k: v for k, v in options.items() if k != "database"}

    rows: dict[str, dict[str, Any]] = {}
    todo = []
    for it in items:
        key = item_key(it, options, db_key)
        done = _done_row(root, it.name, key, retry_failed)
        if done is not None:
            rows[it.name] = done
        else:
            job_opts = {**options, **it.overrides, "jobs": jobs}  # (jobs: not in the key, results do not depend on it)
            todo.append(
                {"root": str(root.resolve()), "name": it.name, "source": it.source, "options": job_opts, "key": key}
            )
    total = len(items)
    if on_start:
        on_start(len(todo), total)
    n_done = 0
    for it in items:
        if it.name in rows:
            n_done += 1
            if on_result:
                on_result(rows[it.name], n_done, total)

    def finished(row: dict[str, Any]) -> None:
        nonlocal n_done
        rows[row["object"]] = row
        n_done += 1
        if on_result:
            on_result(row, n_done, total)

    if todo:
        if not in_dask:
            for job in todo:
                finished(run_object(job, db))
        else:
            from distributed import as_completed

            client, cluster = _cluster_client(n_workers, scheduler)
            try:
                db_future = client.scatter(db, broadcast=True, hash=False)
                futures = {
                    client.submit(
                        run_object, job, db_future, key=f"graspmatch-{job['name']}-{job['key'][:8]}", pure=False
                    ): job
                    for job in todo
                }
                for fut in as_completed(futures):
                    job = futures[fut]
                    try:
                        row = fut.result()
                    except Exception as e:  # the task itself died (a worker killed, a lost connection)
                        row = {
                            "object": job["name"],
                            "input": job["source"],
                            "status": "error",
                            "reason": f"task failed: {type(e).__name__}: {e}",
                            "folder": "",
                            "resumed": False,
                        }
                    finished(row)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    ordered = [rows[it.name] for it in items]
    write_summary(root, ordered)
    return ordered
