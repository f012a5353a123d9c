"""graspmatch: data-driven whole-hand grasp synthesis (Li, Fu & Pollard 2007, and beyond).

The main entry point is :func:`synthesize`::

    import graspmatch
    result = graspmatch.synthesize("bottle.ply", units="auto", mode="fast")
    best = result.grasps[0]          # same content as grasps.json

and for many objects, :func:`batch` (Dask, resumable)::

    rows = graspmatch.batch(["meshes/", "more.csv"], "out", mode="fast", top=5)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from graspmatch._version import __version__

if TYPE_CHECKING:
    from graspmatch.pipeline import SynthesisResult


def synthesize(mesh_or_path: Any = None, **options: Any) -> SynthesisResult:
    """Synthesise ranked grasps for an object; see :func:`graspmatch.pipeline.synthesize`."""
    from graspmatch.pipeline import synthesize as _synthesize

    return _synthesize(mesh_or_path, **options)


def batch(inputs: Any, out: Any, **options: Any) -> list[dict[str, Any]]:
    """Synthesise grasps for many objects into ``out``, resumably, on Dask; the summary rows.

    See :func:`graspmatch.catalogue.batch` (``workers``, ``scheduler`` and every synthesize option).
    """
    from graspmatch.catalogue import batch as _batch

    return _batch(inputs, out, **options)


__all__ = ["__version__", "batch", "synthesize"]
