"""The synthesis pipeline end to end (paper Sec. III-B, III-C, IV).

object -> oriented points and features -> candidate poses (lowest E^w) -> alignment by triangle
matching -> pruning (missing contacts, collisions) -> clustering of rotations (Krzanowski-Lau)
-> refinement of each cluster representative (Jacobian IK) -> task quality Q -> ranked grasps.

Each stage is a function of the previous stage's plain data; :func:`synthesize` only wires them
and times them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import trimesh

from graspmatch import __version__
from graspmatch.database.record import GraspRecord
from graspmatch.database.store import Database, load_database
from graspmatch.errors import NoGraspError, OptionError
from graspmatch.hand.geometry import surface_samples
from graspmatch.hand.model import HandModel
from graspmatch.match import match_scores, query_features
from graspmatch.objects import GraspObject, load_object, object_from_mesh
from graspmatch.params import Params

#: A contact counts as achieved within this distance of the surface after refinement (ours) [m].
CONTACT_ACHIEVED_M = 5e-3

#: Extra candidate poses tried in fast mode when the first ``poses`` give no usable grasp (ours).
EXTRA_POSES = 5

Progress = Callable[[str, float], None]


@dataclass
class SynthesisResult:
    """Everything ``grasps.json`` holds (see :meth:`to_json`)."""

    object: dict[str, Any]
    grasps: list[dict[str, Any]]
    rejected: list[dict[str, Any]]
    candidates: list[dict[str, Any]]
    parameters: dict[str, Any]
    seconds: dict[str, float]
    mesh: trimesh.Trimesh = field(repr=False)
    hand: HandModel = field(repr=False)

    def to_json(self) -> dict[str, Any]:
        return {
            "format": "graspmatch.grasps",
            "version": 1,
            "graspmatch_version": __version__,
            "object": self.object,
            "parameters": self.parameters,
            "candidates": self.candidates,
            "seconds": self.seconds,
            "grasps": self.grasps,
            "rejected": self.rejected,
        }


def resolve_object(mesh_or_path: Any, units: str = "auto", up: str = "auto") -> GraspObject:
    """A GraspObject from a path, ``builtin:NAME``, a trimesh or a GraspObject (None: spray bottle)."""
    from graspmatch.database.shapes import SHAPES

    if mesh_or_path is None:
        mesh_or_path = "builtin:spray_bottle"
    if isinstance(mesh_or_path, GraspObject):
        return mesh_or_path
    if isinstance(mesh_or_path, trimesh.Trimesh):
        return object_from_mesh(mesh_or_path, units="m" if units == "auto" else units, up="+z" if up == "auto" else up)
    s = str(mesh_or_path)
    if s.startswith("builtin:"):
        name = s.split(":", 1)[1]
        if name not in SHAPES:
            raise OptionError(f"unknown built-in object {name!r}; choose from {', '.join(SHAPES)}")
        return object_from_mesh(SHAPES[name].build(), name=name, units="m", up="+z" if up == "auto" else up)
    return load_object(s, units=units, up=up)



def synthesize(
    mesh_or_path: Any = None,
    *,
    units: str = "auto",
    up: str = "auto",
    region: Any = None,
    task: str | Path = "gravity",
    mass_kg: float | None = None,
    database: str | Path | Database | None = "builtin",
    poses: int = 5,
    top: int | None = None,
    seed: int = 0,
    mode: str = "fast",
    mu: float | None = None,
    tendons: str | None = None,
    extra_poses: int | None = None,
    progress: Progress | None = None,
) -> SynthesisResult:
    """Synthesise ranked grasps for an object (see the module docstring).

    Args:
        mesh_or_path: mesh file, ``builtin:NAME``, trimesh, GraspObject; None for the spray bottle.
        units, up: how to read the mesh file.
        region: a :class:`graspmatch.region.Region`, a path or JSON string of one, or None.
        task: ``"gravity"`` or a task JSON file.
        mass_kg: object mass; default volume x the default density.
        database: ``"builtin"``, a folder or a loaded Database.
        poses: candidate poses to align (lowest E^w first; the paper's Table II: 5).
        top: keep at most this many ranked grasps.
        seed: seed of every random step.
        mode: ``"paper"`` (the paper's method as written: joints-only refinement) or ``"fast"``
            (indexed triangle search; refinement may also nudge the wrist by up to 3 cm to clear
            penetration).
        mu: friction coefficient (default ``Params().mu``).
        tendons: tendon table variant, ``"paper"`` (Table III exactly as printed) or
            ``"anatomical"`` (our corrections, ``graspmatch/data/tendons_notes.md`` A2, A7, A8,
            A12).  Default: ``"paper"`` in paper mode, ``"anatomical"`` in fast mode (as printed,
            the FDP's 6 mm MCP adduction arm leaves the middle, ring and little fingers unable to
            push along their pad normals, so most power grasps cannot be held).
        extra_poses: when the first ``poses`` candidates give no grasp with Q > 0, go on down the
            E^w ranking for up to this many more poses, stopping at the first that gives one
            (ours; default :data:`EXTRA_POSES` in fast mode, 0 in paper mode).  Candidates tried
            this way are marked ``"extra": true``.
        progress: callback(stage, fraction) for progress display.

    Raises:
        NoGraspError: when a stage removes every candidate (the message says which).
    """
    from graspmatch.align import align_pose, index_points
    from graspmatch.cluster import cluster_rotations
    from graspmatch.hand.tendons import Variant, load_tendon_model
    from graspmatch.objects import UNIT_SCALES, UP_AXES
    from graspmatch.quality.anatomical import grasp_quality
    from graspmatch.quality.epsilon import ferrari_canny_epsilon, torque_scale_from_vertices
    from graspmatch.quality.task import mass_from_volume, resolve_task
    from graspmatch.refine import refine_grasp
    from graspmatch.region import Region, load_region

    if units != "auto" and units not in UNIT_SCALES:
        raise OptionError(f"--units must be auto, {', '.join(UNIT_SCALES)}; not {units!r}")
    if up != "auto" and up not in UP_AXES:
        raise OptionError(f"--up must be auto or one of {', '.join(UP_AXES)}; not {up!r}")
    if mode not in ("paper", "fast"):
        raise OptionError(f"--mode must be 'paper' or 'fast', not {mode!r}")
    if poses < 1:
        raise OptionError(f"--poses must be at least 1, got {poses}")
    params = Params(mode=mode, seed=seed)  # type: ignore[arg-type]
    tendons = tendons or ("paper" if mode == "paper" else "anatomical")
    if tendons not in ("paper", "anatomical"):
        raise OptionError(f"--tendons must be 'paper' or 'anatomical', not {tendons!r}")
    tendon_model = load_tendon_model(cast(Variant, tendons))  # checked just above
    if mu is not None:
        params = params.with_(mu=mu)
    seconds: dict[str, float] = {}
    note = progress or (lambda stage, frac: None)
    t0 = time.perf_counter()

    obj = resolve_object(mesh_or_path, units, up)
    reg = None
    if region is not None:
        reg = region if isinstance(region, Region) else load_region(region)
    db = (
        database
        if isinstance(database, Database)
        else load_database(None if database in (None, "builtin") else database)
    )
    hand = HandModel()
    mass = float(mass_kg) if mass_kg is not None else mass_from_volume(obj.volume_m3)
    task_obj = resolve_task(task, mass)
    seconds["load"] = time.perf_counter() - t0

    # --- features and candidate poses
    note("features", 0.0)
    t = time.perf_counter()
    query = query_features(obj, reg, params)
    seconds["features"] = time.perf_counter() - t
    t = time.perf_counter()
    scores = match_scores(db, query, params)
    seconds["match"] = time.perf_counter() - t
    if extra_poses is None:
        extra_poses = 0 if mode == "paper" else EXTRA_POSES
    chosen = scores[: poses + extra_poses]

    # --- align, prune, cluster, refine, evaluate
    sdf = obj.distance_arrays
    skin = surface_samples(hand)
    t = time.perf_counter()
    # contacts are checked against the whole object's oriented points, triangles come from the region
    surface = query.surface
    index = index_points(query.points, params, surface=surface)
    seconds["index"] = time.perf_counter() - t
    com = obj.center_mass
    rho = torque_scale_from_vertices(np.asarray(obj.mesh.vertices), com)
    candidates: list[dict[str, Any]] = []
    grasps: list[dict[str, Any]] = []
    t_align = t_cluster = t_refine = t_quality = 0.0
    for pi, score in enumerate(chosen):
        if pi >= poses and any(g["quality"]["Q"] > 0 for g in grasps):
            break  # the extra poses are only tried while no grasp can hold the task
        note(f"align {score.pose}", pi / len(chosen))
        rec: GraspRecord = db.record(score.pose)
        t = time.perf_counter()
        al = align_pose(rec, obj, query.points, query.features, params, hand=hand, surface=surface, index=index)
        t_align += time.perf_counter() - t
        entry = {
            "pose": score.pose,
            "extra": pi >= poses,
            "E": score.E,
            "Ew": score.Ew,
            "triangles_tested": int(al.n_triangles_tested),
            "triangle_matches": int(al.n_triangle_matches),
            "after_contact_check": int(al.n_after_contact_check),
            "alignments": int(al.n_valid),
            "clusters": 0,
            "clustered": False,
        }
        candidates.append(entry)
        if al.n_valid == 0:
            continue
        t = time.perf_counter()
        cl = cluster_rotations(
            al.T_object_hand[:, :3, :3],
            seed=seed,
            max_k=params.max_clusters,
            min_to_cluster=params.min_alignments_to_cluster,
        )
        t_cluster += time.perf_counter() - t
        entry["clusters"] = int(cl.k) if cl.clustered else 0
        entry["clustered"] = bool(cl.clustered)
        for ci, a in enumerate(cl.representatives):
            T0 = al.T_object_hand[a]
            t = time.perf_counter()
            ref = refine_grasp(
                hand,
                rec.q,
                T0,
                rec.contact_ids,
                sdf,
                skin_segment=skin.segment,
                skin_local=skin.local,
                params=params,
                optimise_wrist=(mode == "fast"),
            )
            t_refine += time.perf_counter() - t
            t = time.perf_counter()
            q, T = ref.q, ref.T_object_hand
            P = hand.contact_positions(q, rec.contact_ids) @ T[:3, :3].T + T[:3, 3]
            d, _closest, normal = sdf(P)
            ok = np.abs(d) <= CONTACT_ACHIEVED_M
            ids = rec.contact_ids[ok]
            if ok.sum() >= 1:
                qr = grasp_quality(
                    hand,
                    q,
                    T,
                    ids,
                    normal[ok],
                    task_obj,
                    R_world_object=obj.R_world_object,
                    center_of_mass_object=com,
                    mu=params.mu,
                    contact_positions_object=P[ok],
                    tendons=tendon_model,
                )
                Q, alphas, reason = float(qr.Q), [float(x) for x in qr.alphas], qr.reason
                epsilon = None  # computed below for the ranked grasps only (a 6-D hull each)
                eps_input = (P[ok], normal[ok])
            else:
                Q, alphas, reason, epsilon = 0.0, [0.0] * len(task_obj.wrenches), "no contact achieved", None
                eps_input = None
            t_quality += time.perf_counter() - t
            names = hand.contact_names
            grasps.append(
                {
                    "pose": score.pose,
                    "cluster": int(ci),
                    "cluster_size": int(cl.sizes[ci]) if cl.clustered else 1,
                    "quality": {"Q": Q, "alphas": alphas, "epsilon": epsilon, "reason": reason},
                    "T_object_hand": np.asarray(T).tolist(),
                    "joint_angles": hand.angles_to_dict(q),
                    "contacts": [
                        {
                            "id": int(i),
                            "name": names[int(i)],
                            "position": P[k].tolist(),
                            "normal": normal[k].tolist(),
                            "distance": float(d[k]),
                            "achieved": bool(ok[k]),
                        }
                        for k, i in enumerate(rec.contact_ids)
                    ],
                    "contacts_achieved": int(ok.sum()),
                    "contacts_desired": len(rec.contact_ids),
                    "max_penetration_m": float(ref.max_penetration_m),
                    "_eps_input": eps_input,
                    "match": {"E": score.E, "Ew": score.Ew},
                    "hand": {
                        "length_m": hand.params.length_m,
                        "breadth_m": hand.params.breadth_m,
                        "side": hand.params.side,
                    },
                }
            )
    seconds.update(align=t_align, cluster=t_cluster, refine=t_refine, quality=t_quality)
    seconds["total"] = time.perf_counter() - t0
    note("done", 1.0)

    obj_ref = {
        "path": obj.path,
        "name": obj.name,
        "units": obj.units,
        "up": obj.up,
        "mass_kg": mass,
        "region": None if reg is None else reg.model_dump(exclude_none=True),
    }
    for g in grasps:
        g["object"] = obj_ref
    if not grasps:
        stages = "; ".join(
            f"{c['pose']}: {c['triangle_matches']} triangle matches, {c['after_contact_check']} after "
            f"the contact check, {c['alignments']} after the collision check"
            for c in candidates
        )
        raise NoGraspError(f"no grasp survived alignment and pruning for {obj.name} ({stages})", candidates)
    ranked = sorted([g for g in grasps if g["quality"]["Q"] > 0], key=lambda g: -g["quality"]["Q"])
    rejected = [g for g in grasps if g["quality"]["Q"] <= 0]
    if top is not None:
        ranked = ranked[:top]
    t = time.perf_counter()
    for g in ranked:
        pos, nrm = g["_eps_input"]
        g["quality"]["epsilon"] = float(ferrari_canny_epsilon(pos, nrm, com, torque_scale_m=rho, mu=params.mu).epsilon)
    seconds["quality"] += time.perf_counter() - t
    seconds["total"] = time.perf_counter() - t0
    for g in grasps:
        del g["_eps_input"]
    for r, g in enumerate(ranked, 1):
        g["rank"] = r
    for g in rejected:
        g["rank"] = None
    parameters = {k: v for k, v in params.__dict__.items() if k != "extra"}
    parameters.update(
        poses=poses, task=str(task), tendons=tendons, database=str(db.root), contact_achieved_m=CONTACT_ACHIEVED_M
    )
    return SynthesisResult(obj_ref, ranked, rejected, candidates, parameters, seconds, obj.mesh, hand)


def write_outputs(
    result: SynthesisResult, out: str | Path, *, hand_geometry: str = "skinned", animation: bool = True
) -> list[Path]:
    """Write ``grasps.json`` and ``grasp_NN.glb`` into ``out``; the mesh is copied beside them.

    ``hand_geometry`` (``skinned``/``rigid``) and ``animation`` (the ``reach_and_grasp``
    animation, its summary stored per grasp as ``animation``) are passed to the GLB writer; each
    grasp also gets its OpenXR hand joints (``openxr``, :mod:`graspmatch.export.openxr`).
    """
    import json

    from graspmatch.export.animation import reach_and_grasp
    from graspmatch.export.gltf import write_grasp_glb
    from graspmatch.export.openxr import openxr_joints

    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    mesh_path = d / "object.ply"
    result.mesh.export(mesh_path)
    data = result.to_json()
    for section in ("grasps", "rejected"):
        for g in data[section]:
            g["object"] = {**g["object"], "path": mesh_path.name, "units": "m"}
    data["object"] = {**data["object"], "path": mesh_path.name, "units": "m", "source_path": result.object["path"]}
    written = []
    obj = object_from_mesh(result.mesh, name=str(result.object.get("name") or "object")) if animation else None
    for i, g in enumerate(data["grasps"], 1):
        q = result.hand.angles_from_dict(g["joint_angles"])
        anim = reach_and_grasp(result.hand, q, np.asarray(g["T_object_hand"]), obj) if obj is not None else None
        P = np.array([c["position"] for c in g["contacts"] if c["achieved"]]).reshape(-1, 3)
        names = [c["name"] for c in g["contacts"] if c["achieved"]]
        p = write_grasp_glb(
            d / f"grasp_{i:02d}.glb",
            result.mesh,
            result.hand,
            q,
            np.asarray(g["T_object_hand"]),
            P,
            contact_names=names,
            hand_geometry=hand_geometry,  # type: ignore[arg-type]
            animation=anim,
        )
        g["glb"] = p.name
        g["openxr"] = openxr_joints(result.hand, q, np.asarray(g["T_object_hand"]))
        if anim is not None:
            g["animation"] = anim.summary()
        written.append(p)
    tmp = d / "grasps.json.tmp"
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(d / "grasps.json")
    return [d / "grasps.json", *written]
