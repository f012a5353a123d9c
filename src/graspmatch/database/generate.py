"""Regenerate the built-in database deterministically: ``graspmatch db build --builtin``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from graspmatch._version import __version__
from graspmatch.database.autograsp import auto_grasp
from graspmatch.database.builtin import BUILTIN_GRASPS
from graspmatch.database.record import (
    GraspRecord,
    RecordContact,
    RecordHand,
    RecordObject,
    as_vec3,
    largest_triangle,
    save_record,
)
from graspmatch.database.shapes import SHAPES
from graspmatch.database.store import write_database_meta
from graspmatch.hand.model import HandModel
from graspmatch.objects import object_from_mesh


def build_builtin_database(out: str | Path, progress: Callable[[str], None] | None = None) -> list[GraspRecord]:
    """Write the 17 built-in records and their meshes (PLY) into ``out``."""
    root = Path(out)
    write_database_meta(root, "builtin", [g.object for g in BUILTIN_GRASPS])
    hand = HandModel()
    records = []
    for g in BUILTIN_GRASPS:
        if progress:
            progress(g.object)
        shape = SHAPES[g.object]
        mesh = shape.build()
        mesh_rel = f"meshes/{g.object}.ply"
        mesh.export(root / mesh_rel)
        obj = object_from_mesh(mesh, name=g.object)

        res = auto_grasp(hand, obj.distance_arrays, g.spec)
        contacts = [
            RecordContact(
                id=int(i), name=hand.contact_names[i], position=as_vec3(p), normal=as_vec3(n)
            )
            for i, p, n in zip(res.contact_ids, res.contact_surface_points, res.contact_normals, strict=True)
        ]
        rec = GraspRecord(
            name=g.object,
            object=RecordObject(mesh=mesh_rel, units="m", up="+z", mass_kg=None),
            region=shape.region,
            hand=RecordHand(),
            T_object_hand=np.round(res.T_object_hand, 12).tolist(),
            joint_angles={k: round(v, 12) for k, v in hand.angles_to_dict(res.q).items()},
            contacts=contacts,
            alignment_triangle=largest_triangle(res.contact_ids, res.contact_positions),
            grasp_type=g.grasp_type,
            provenance={
                "source": "graspmatch built-in database",
                "method": "auto_grasp: authored wrist pose and preshape, fingers closed until touch",
                "paper_object": f"{shape.index}-{shape.label}",
                "max_penetration_m": round(res.max_penetration_m, 6),
                "graspmatch_version": __version__,
            },
        )
        save_record(rec, root / "records" / f"{g.object}.json")
        records.append(rec)
    return records
