"""Closed collision and render geometry of the hand.

Every finger and thumb segment is a tapered capsule (the convex hull of two spheres) from its
proximal joint to the next joint, radii from :data:`~graspmatch.hand.model.SEGMENT_THICKNESS`.
The palm is the convex hull of spheres over the metacarpal heads, the mid palm, the heel, the
hypothenar and the wrist (:func:`palm_spheres`).  All meshes are watertight.

Geometry is built once per hand in segment frames and moved by forward kinematics, so posing the
hand costs one matrix product per segment.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
import trimesh

from graspmatch.hand.anatomy import (
    FINGERS,
    HAND_PROPORTIONS,
    RAY_BASE_X,
    SEGMENT_NAMES,
    FloatArray,
)

if TYPE_CHECKING:
    from graspmatch.hand.model import HandModel


def palm_spheres(hand: HandModel) -> tuple[FloatArray, FloatArray]:
    """Centres (n, 3) [m, hand frame, right hand] and radii (n,) [m] whose hull is the palm."""
    HL, HB = hand.params.length_m, hand.params.breadth_m
    centres: list[tuple[float, float, float]] = []
    radii: list[float] = []
    segs = {s.name: s for s in hand.segments}
    for f in FINGERS:
        p = HAND_PROPORTIONS[f]
        r_pp = segs[f"{f}_proximal"].radius[0]
        mcp = (p["mcp_x"] * HL, 0.0, p["mcp_z"] * HB)
        centres.append(mcp)
        radii.append(1.08 * r_pp)
        # distal palm pad, just proximal of the MCP head, slightly palmar
        centres.append((mcp[0] - 0.045 * HL, 0.018 * HB, mcp[2] * 0.97))
        radii.append(1.08 * r_pp)
        # mid palm along the ray
        t = 0.55
        bx = RAY_BASE_X * HL
        centres.append((bx + t * (mcp[0] - bx), 0.02 * HB, p["base_z"] * HB + t * (mcp[2] - p["base_z"] * HB)))
        radii.append(0.145 * HB)
    # heel of the palm (thenar side, centre, hypothenar) and the wrist
    centres += [
        (0.06 * HL, 0.02 * HB, 0.13 * HB),
        (0.05 * HL, 0.03 * HB, 0.0),
        (0.08 * HL, 0.03 * HB, -0.29 * HB),
        (0.22 * HL, 0.02 * HB, -0.36 * HB),
        (-0.02 * HL, 0.0, 0.17 * HB),
        (-0.02 * HL, 0.0, -0.22 * HB),
    ]
    radii += [0.165 * HB, 0.165 * HB, 0.16 * HB, 0.135 * HB, 0.15 * HB, 0.15 * HB]
    return np.array(centres), np.array(radii)


def _sphere_hull(centres: FloatArray, radii: FloatArray, subdivisions: int = 2) -> trimesh.Trimesh:
    ico = trimesh.creation.icosphere(subdivisions=subdivisions)
    pts = np.concatenate([c + r * ico.vertices for c, r in zip(centres, radii, strict=True)])
    return trimesh.convex.convex_hull(pts)


def _right(hand: HandModel) -> HandModel:
    """The right hand of the same size (segment geometry is built for it; hashable cache key)."""
    return type(hand)(replace(hand.params, side="right"))


@lru_cache(maxsize=8)
def _local_meshes_cached(hand: HandModel) -> tuple[trimesh.Trimesh, ...]:
    out = []
    for seg in hand.segments:
        if seg.name == "palm":
            c, r = palm_spheres(hand)
            out.append(_sphere_hull(c, r, 2))
        else:
            c = np.array([[0.0, 0.0, 0.0], [seg.length, 0.0, 0.0]])
            out.append(_sphere_hull(c, np.array(seg.radius), 2))
    return tuple(out)


def local_meshes(hand: HandModel) -> tuple[trimesh.Trimesh, ...]:
    """One closed mesh per segment, in that segment's (right-hand) frame [m]."""
    return _local_meshes_cached(_right(hand))


def posed_meshes(hand: HandModel, q: FloatArray, T_object_hand: FloatArray | None = None) -> dict[str, trimesh.Trimesh]:
    """Closed meshes of every segment posed by joint angles ``q`` (21,) [rad].

    Args:
        hand: the hand model.
        q: joint angles.
        T_object_hand: (4, 4) pose of the hand in the object frame; identity if None.

    Returns:
        ``{"hand_palm": mesh, "hand_index_proximal": mesh, ...}`` in the object frame [m].
    """
    kin = hand.forward(q)
    T_oh = np.eye(4) if T_object_hand is None else np.asarray(T_object_hand, dtype=float)
    S4 = np.eye(4)
    S4[:3, :3] = hand.mirror
    out: dict[str, trimesh.Trimesh] = {}
    for i, mesh in enumerate(local_meshes(hand)):
        m = mesh.copy()
        # local geometry is right-handed; mirror it first for a left hand (then fix winding)
        M = T_oh @ kin.T_hand_segment[i] @ S4
        m.apply_transform(M)
        out[f"hand_{SEGMENT_NAMES[i]}"] = m
    return out


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on the hand's skin, fixed to segments, for collision tests.

    Attributes:
        segment: (n,) segment index of each point.
        local: (n, 3) right-hand segment-frame coordinates [m].
    """

    segment: np.ndarray
    local: FloatArray


@lru_cache(maxsize=8)
def _surface_samples_cached(hand: HandModel, spacing: float) -> SurfaceSamples:
    segs, locs = [], []
    for i, seg in enumerate(hand.segments):
        if seg.name == "palm":
            mesh = local_meshes(hand)[0]
            # the palmar half of the palm and its borders (the dorsum never meets an object)
            n = max(int(mesh.area / spacing**2), 50)
            pts, _ = trimesh.sample.sample_surface_even(mesh, n, seed=7)
            pts = pts[pts[:, 1] > -0.004]
        else:
            r0, r1 = seg.radius
            n_ax = max(int(np.ceil(seg.length / spacing)) + 1, 3)
            n_rg = max(int(np.ceil(2 * np.pi * max(r0, r1) / spacing)), 8)
            xs = np.linspace(0.0, seg.length, n_ax)
            ang = np.linspace(0.0, 2 * np.pi, n_rg, endpoint=False)
            rr = r0 + (r1 - r0) * xs / max(seg.length, 1e-9)
            X, A = np.meshgrid(xs, ang, indexing="ij")
            R = np.broadcast_to(rr[:, None], X.shape)
            pts = np.stack([X, R * np.cos(A), R * np.sin(A)], axis=-1).reshape(-1, 3)
            if seg.name.endswith("distal"):
                # a ring of points over the rounded tip
                for phi in (0.5, 1.0, 1.5):
                    rt = r1 * np.cos(phi * np.pi / 4)
                    xt = seg.length + r1 * np.sin(phi * np.pi / 4)
                    ring = np.stack([np.full(n_rg, xt), rt * np.cos(ang), rt * np.sin(ang)], axis=-1)
                    pts = np.concatenate([pts, ring])
        segs.append(np.full(len(pts), i, dtype=np.int64))
        locs.append(pts)
    return SurfaceSamples(np.concatenate(segs), np.concatenate(locs))


def surface_samples(hand: HandModel, spacing_m: float = 0.006) -> SurfaceSamples:
    """Points over the whole hand surface about ``spacing_m`` apart (default 6 mm)."""
    return _surface_samples_cached(_right(hand), spacing_m)
