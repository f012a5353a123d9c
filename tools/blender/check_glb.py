"""Import a GLB in Blender (PyPI ``bpy``, headless) and report what Blender sees.

Run with a Python that has ``bpy`` (see requirements.txt; bpy pins numpy < 2, so it lives in its
own virtual environment):  python check_glb.py FILE.glb OUT.npz

Writes OUT.npz with: ``armatures`` (number of armature objects), ``bones`` (bone names of the
first), ``skinned`` (names of mesh objects deformed by an armature), ``actions`` (action names),
``action_seconds`` (length of each action), ``last_vertices`` (the first skinned mesh's evaluated
vertices at the last frame of the first action, in the GLB's own coordinates, metres) and
``faces``.
"""

import sys

import bpy
import numpy as np


def main(path: str, out: str) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=path)
    scene = bpy.context.scene
    arms = [o for o in scene.objects if o.type == "ARMATURE"]
    skinned = [o for o in scene.objects if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)]
    actions = list(bpy.data.actions)
    fps = scene.render.fps / scene.render.fps_base
    seconds = [(a.frame_range[1] - a.frame_range[0]) / fps for a in actions]
    verts = np.zeros((0, 3))
    faces = np.zeros((0, 3), dtype=np.int64)
    if skinned and actions:
        last = round(actions[0].frame_range[1])
        scene.frame_set(last)
        dg = bpy.context.evaluated_depsgraph_get()
        ob = skinned[0].evaluated_get(dg)
        me = ob.to_mesh()
        M = np.array(ob.matrix_world)
        co = np.array([v.co[:] for v in me.vertices])
        co = co @ M[:3, :3].T + M[:3, 3]
        me.calc_loop_triangles()
        faces = np.array([t.vertices[:] for t in me.loop_triangles], dtype=np.int64)
        ob.to_mesh_clear()
        # Blender is z-up: glTF (x, y, z) was imported as (x, -z, y)
        verts = np.column_stack([co[:, 0], co[:, 2], -co[:, 1]])
    np.savez(
        out,
        armatures=len(arms),
        bones=np.array([b.name for b in arms[0].data.bones] if arms else []),
        skinned=np.array([o.name for o in skinned]),
        actions=np.array([a.name for a in actions]),
        action_seconds=np.array(seconds),
        fps=fps,
        last_vertices=verts,
        faces=faces,
    )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
