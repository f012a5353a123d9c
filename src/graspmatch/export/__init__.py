"""Exchange formats for synthesised grasps (glTF binary)."""

from graspmatch.export.gltf import read_glb_nodes, write_grasp_glb

__all__ = ["read_glb_nodes", "write_grasp_glb"]
