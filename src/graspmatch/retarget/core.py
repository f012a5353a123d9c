"""Retarget a grasp of a GraspIt! hand (ManoHand) to our hand.

Steps for one grasp (the source hand's palm pose ``T_object_palm`` and its DOF values):

1. **Keypoints** of the posed source hand (:mod:`graspmatch.retarget.keypoints`): joint centres,
   fingertips, pads, plus three palm-fixed anchor points (our wrist origin and points 3 cm along
   our hand's x and z axes, placed in the source palm by the rest-pose size fit), so the palm's
   frame is matched too.
2. **Fit** (:func:`graspmatch.retarget.fit.fit_pose`): our wrist ``T_object_hand`` and 21 joint
   angles by bounded least squares on the keypoints (fingertips weigh 2, pads and the thumb's CMC
   0.5, anchors 0.5, the other joint centres 1), starting from the rest correspondence.
3. **Source contact set**: points on the posed source hand's surface (3 mm apart) within 5 mm of
   the object (signed distance, so penetrating points count); a digit (or the palm) touched the
   object when any of its points is in the set.
4. **Closing** (:func:`graspmatch.refine.refine_grasp`, the pipeline's refinement IK): the
   desired contacts are our potential contact points on a touched digit (or the palm) whose
   nearest source contact point of the same digit is within 15 mm after the fit (at least the
   nearest one per touched digit).  When the source thumb does not touch (it lies off the surface
   in about 3 % of YCB-Affordance's grasps), our thumb's contact point nearest the surface is
   closed too if it is within 3 cm (a record needs a thumb contact); the figures flag it.  The
   refinement moves them onto the surface and pushes penetrating skin out, with a small wrist
   correction (at most 1.5 cm).  When that leaves no thumb contact or more than 2 mm of
   penetration, up to four more passes hold the contacts made and: for a missing thumb contact,
   close the thumb's pulp points with the skin rows weighted less (our thumb's side meets the
   surface first), from the third pass on after moving the whole
   hand to bring the thumb's point nearest the surface within 2 mm of it (our thumb reaches less
   far than the ManoHand's); for penetration, push the skin out with the skin rows weighted more,
   moving the joints only.  A pose the passes leave invalid is finally nudged: the best of 27 wrist
   translations (1.5 mm grid, joints kept) by how far it is from valid.
5. **Contacts** are then recorded exactly as ``graspmatch db add`` records them
   (:func:`graspmatch.database.add.find_contacts`: the potential contact points within 5 mm).

A grasp is kept when it has at least 3 contacts, one of them on the thumb, and its deepest skin
point lies at most 2 mm inside the object; otherwise :class:`RetargetError` says why.

Figures per grasp (:class:`RetargetResult`): keypoint RMS of the fit, fingertip error (mean over
the five digits of the distance between our final fingertip and the source's), contacts kept (our
contacts within 10 mm of the source contact set), maximum penetration, and the contact-map IoU of
our final hand against the source hand (:mod:`graspmatch.retarget.contactmap`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from graspmatch.errors import GraspmatchError
from graspmatch.hand.model import DIGITS, SEGMENT_NAMES, HandModel, HandParams
from graspmatch.objects import GraspObject
from graspmatch.params import Params
from graspmatch.retarget import contactmap
from graspmatch.retarget.fit import SizeFit, fit_hand_size, fit_pose
from graspmatch.retarget.graspit import GraspItHand, load_graspit_hand
from graspmatch.retarget.keypoints import HandKeypoints, SourceKeypoints, hand_keypoints, source_keypoints

FloatArray = NDArray[np.float64]

#: Source hand points within this signed distance of the object are its contact set [m].
SOURCE_CONTACT_M = 0.005
#: Our contact point is desired when a source contact point of its digit is this close [m].
DESIRED_RADIUS_M = 0.015
#: A recorded contact is "kept" when it lies this close to the source contact set [m].
KEPT_RADIUS_M = 0.010
#: Largest penetration a retargeted grasp may keep [m].
MAX_PENETRATION_M = 0.002
#: Desired contacts up to this far outside the surface are closed onto it (the pipeline's
#: refinement leaves contacts beyond 1 cm alone; a retargeted finger can start farther) [m].
CLOSING_MAX_GAP_M = 0.01
#: Closing passes at most: when the first leaves no thumb contact or too deep a penetration, the
#: next moves the hand to bring the thumb's point nearest the surface within 2 mm of it and closes
#: again with the contacts made and that thumb point as the desired contacts.
CLOSING_PASSES = 5
#: Step of the last-resort wrist translation grid [m].
NUDGE_STEP_M = 0.0015
#: Weight of penetrating skin rows in a pass that closes the thumb (the first pass uses the
#: refinement's 3; a pass that clears penetration 4): lower, so that the thumb's pulp can reach the
#: surface where the side of our thumb meets it first.
RETRY_SKIN_WEIGHT = 1.0
#: Largest wrist correction of the closing step [m].
MAX_WRIST_SHIFT_M = 0.015
#: Spacing of the skin samples for the closing and the penetration figure [m].
SKIN_SPACING_M = 0.006
#: A potential contact point within this distance of the surface is a contact (as `db add`) [m].
CONTACT_DISTANCE_M = 0.005


class RetargetError(GraspmatchError):
    """One grasp cannot be retargeted (the message says why); an import skips it."""


def _digit_of_segment(name: str) -> str:
    d = name.split("_")[0]
    return d if d in DIGITS else "palm"


@dataclass(frozen=True)
class RetargetResult:
    """A retargeted grasp and its figures (lengths in metres)."""

    T_object_hand: FloatArray
    q: FloatArray
    contact_ids: NDArray[np.int64]
    fit_rms_m: float
    fingertip_error_m: float
    fingertip_errors_m: dict[str, float]
    contacts_kept: int
    source_digits: tuple[str, ...]
    desired_contacts: tuple[str, ...]
    max_penetration_m: float
    iou: float | None
    seconds: float = 0.0
    thumb_closed_without_source_contact: bool = False

    def figures(self) -> dict[str, object]:
        """The per-grasp figures as JSON-ready values (mm, rounded)."""
        return {
            "keypoint_rms_mm": round(self.fit_rms_m * 1000, 3),
            "fingertip_error_mm": round(self.fingertip_error_m * 1000, 3),
            "fingertip_errors_mm": {k: round(v * 1000, 3) for k, v in self.fingertip_errors_m.items()},
            "contacts": len(self.contact_ids),
            "contacts_kept": int(self.contacts_kept),
            "source_digits_touching": list(self.source_digits),
            "max_penetration_mm": round(self.max_penetration_m * 1000, 3),
            "retarget_iou": None if self.iou is None else round(self.iou, 4),
            "thumb_closed_without_source_contact": self.thumb_closed_without_source_contact,
        }


@dataclass(frozen=True)
class Retargeter:
    """Everything fixed for one source hand: its keypoints, our fitted hand size and keypoints,
    and surface samples of both hands."""

    source: GraspItHand
    source_kp: SourceKeypoints
    size: SizeFit

    @cached_property
    def hand(self) -> HandModel:
        return HandModel(self.size.params)

    @cached_property
    def anchors_hand(self) -> dict[str, FloatArray]:
        """Palm-fixed anchor points in our hand frame [m]."""
        return {
            "anchor_wrist": np.zeros(3),
            "anchor_x": np.array([0.03, 0.0, 0.0]),
            "anchor_z": np.array([0.0, 0.0, 0.03]),
        }

    @cached_property
    def keypoints(self) -> HandKeypoints:
        kp = hand_keypoints(self.hand, pads=True, extra=self.anchors_hand)
        assert kp.names[: len(self.source_kp.names)] == self.source_kp.names
        return kp

    @cached_property
    def anchors_palm(self) -> FloatArray:
        """The anchors in the source palm frame (through the rest correspondence)."""
        A = np.array(list(self.anchors_hand.values()))
        T = self.size.T_palm_hand
        return A @ T[:3, :3].T + T[:3, 3]

    @cached_property
    def weights(self) -> FloatArray:
        w = []
        for n in self.keypoints.names:
            if n.endswith("_tip"):
                w.append(2.0)
            elif n.endswith("_pad") or n.endswith("_cmc") or n.startswith("anchor"):
                w.append(0.5)
            else:
                w.append(1.0)
        return np.array(w)

    @cached_property
    def source_digit_of_link(self) -> list[str]:
        return ["palm"] + [c.digit for c in self.source.chains for _ in c.links]

    @cached_property
    def source_contact_surface(self) -> contactmap.LocalSurface:
        return contactmap.surface_points([(lk.vertices, lk.faces) for lk in self.source.links], spacing_m=0.003)

    @cached_property
    def source_map_surface(self) -> contactmap.LocalSurface:
        return contactmap.surface_points([(lk.vertices, lk.faces) for lk in self.source.links])

    @cached_property
    def skin(self):
        from graspmatch.hand.geometry import surface_samples

        return surface_samples(self.hand, SKIN_SPACING_M)

    # ------------------------------------------------------------------ hand surfaces
    def source_surface(
        self, dofs: FloatArray, T_object_palm: FloatArray
    ) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
        """Map points, vertices and faces of the posed source hand (object frame)."""
        Ts = [T_object_palm @ T for T in self.source.link_transforms(dofs)]
        V, F, _ = self.source.posed_mesh(dofs, T_object_palm)
        return self.source_map_surface.posed(Ts), V, F

    def hand_surface(
        self, q: FloatArray, T_object_hand: FloatArray
    ) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
        """Map points, vertices and faces of our posed hand (object frame, right hand)."""
        return posed_hand_surface(self.hand, q, T_object_hand)

    def source_map(self, samples: FloatArray, dofs: FloatArray, T_object_palm: FloatArray) -> NDArray[np.bool_]:
        return contactmap.contact_map(samples, *self.source_surface(dofs, T_object_palm))

    def hand_map(self, samples: FloatArray, q: FloatArray, T_object_hand: FloatArray) -> NDArray[np.bool_]:
        return contactmap.contact_map(samples, *self.hand_surface(q, T_object_hand))

    def _object_tree(self, obj: GraspObject) -> tuple[cKDTree, float]:
        """KD-tree over the object's vertices and face centres, and the largest distance from a
        face centre to its corners: a point farther than ``d + reach`` from every tree point is
        farther than ``d`` from the surface (a quick test before exact distances)."""
        key = id(obj.mesh)
        cache = self.__dict__.setdefault("_trees", {})
        if key not in cache:
            m = obj.mesh
            c = np.asarray(m.triangles_center)
            reach = float(np.linalg.norm(np.asarray(m.triangles) - c[:, None, :], axis=2).max())
            cache.clear()
            cache[key] = (cKDTree(np.concatenate([np.asarray(m.vertices), c])), reach)
        return cache[key]

    @staticmethod
    def _violation(found, pen: float, thumb_ids: NDArray[np.int64]) -> float:
        """How far a closed pose is from a valid record [m]: the thumb's gap beyond 5 mm, the
        penetration beyond 2 mm, and 1 cm per contact missing below 3 (0 when valid)."""
        gap = float(np.abs(found.all_distances[thumb_ids]).min())
        return (
            max(0.0, gap - CONTACT_DISTANCE_M) + max(0.0, pen - MAX_PENETRATION_M) + 0.01 * max(0, 3 - len(found.ids))
        )

    def _penetration(self, obj: GraspObject, q: FloatArray, T: FloatArray, found) -> float:
        kin = self.hand.forward(q)
        skin = self.hand.points_on_segments(kin, self.skin.segment, self.skin.local) @ T[:3, :3].T + T[:3, 3]
        tree, reach = self._object_tree(obj)
        near, _ = tree.query(skin, k=1, distance_upper_bound=reach + 1e-9)
        deep = obj.signed_distance(skin[np.isfinite(near)]).distance
        return float(max(0.0, -deep.min(initial=0.0), -found.all_distances.min()))

    def _nudge(self, obj: GraspObject, q: FloatArray, T: FloatArray, thumb_ids: NDArray[np.int64]):
        """Last resort for a pose the closing passes left just invalid: the best of the wrist
        translations on a 3 x 3 x 3 grid of 1.5 mm steps (joints kept)."""
        from graspmatch.database.add import find_contacts

        best = (np.inf, q, T)
        steps = NUDGE_STEP_M * np.array([-1.0, 0.0, 1.0])
        for dx in steps:
            for dy in steps:
                for dz in steps:
                    Tn = T.copy()
                    Tn[:3, 3] += (dx, dy, dz)
                    found = find_contacts(obj, self.hand, q, Tn, CONTACT_DISTANCE_M)
                    bad = self._violation(found, self._penetration(obj, q, Tn, found), thumb_ids)
                    if bad < best[0]:
                        best = (bad, q, Tn)
        return best[1], best[2]

    # ------------------------------------------------------------------ one grasp
    def fit(self, dofs: FloatArray, T_object_palm: FloatArray):
        """Step 2: the keypoint fit (a :class:`~graspmatch.retarget.fit.PoseFit`) and the targets."""
        tg = np.concatenate(
            [
                self.source_kp.positions(dofs, T_object_palm),
                self.anchors_palm @ T_object_palm[:3, :3].T + T_object_palm[:3, 3],
            ]
        )
        T0 = T_object_palm @ self.size.T_palm_hand
        return fit_pose(self.hand, self.keypoints, tg, T0, self.size.q_rest, self.weights), tg

    def retarget(
        self,
        obj: GraspObject,
        T_object_palm: FloatArray,
        dofs: FloatArray,
        samples: FloatArray | None = None,
    ) -> RetargetResult:
        """Retarget one grasp onto ``obj`` (see the module docstring); ``samples`` (N, 3) object
        samples for the IoU (None: no IoU).  Raises :class:`RetargetError`."""
        import time

        from graspmatch.database.add import find_contacts
        from graspmatch.refine import refine_grasp

        t0 = time.perf_counter()
        dofs = np.asarray(dofs, dtype=np.float64)
        T_op = np.asarray(T_object_palm, dtype=np.float64)
        hand = self.hand
        fit, tg = self.fit(dofs, T_op)

        # source contact set (points certainly farther than 5 mm are not queried)
        Ts = [T_op @ T for T in self.source.link_transforms(dofs)]
        sp = self.source_contact_surface.posed(Ts)
        link_digit = np.array(self.source_digit_of_link)[self.source_contact_surface.part]
        tree, reach = self._object_tree(obj)
        near, _ = tree.query(sp, k=1, distance_upper_bound=SOURCE_CONTACT_M + reach)
        cand = np.flatnonzero(np.isfinite(near))
        sd = obj.signed_distance(sp[cand]).distance
        touch = cand[sd <= SOURCE_CONTACT_M]
        src_pts = sp[touch]
        src_digit = link_digit[touch]
        digits = tuple(d for d in ("palm", *DIGITS) if np.any(src_digit == d))
        if len(src_pts) == 0:
            raise RetargetError("the source hand does not touch the object (no point within 5 mm)")

        # desired contacts: our contact points near the source contacts of the same digit
        cp_pos = hand.contact_positions(fit.q) @ fit.T_object_hand[:3, :3].T + fit.T_object_hand[:3, 3]
        cp_digit = np.array([_digit_of_segment(SEGMENT_NAMES[c.segment]) for c in hand.contact_points])
        desired: list[int] = []
        for d in digits:
            pts = src_pts[src_digit == d]
            mine = np.flatnonzero(cp_digit == d)
            dist, _ = cKDTree(pts).query(cp_pos[mine], k=1)
            near = mine[dist <= DESIRED_RADIUS_M]
            desired.extend(near.tolist() if len(near) else [int(mine[np.argmin(dist)])])
        thumb_added = False
        if "thumb" not in digits:
            # the source thumb lies off the surface (3 % of YCB-Affordance's grasps): close ours
            # too when it is within reach, since a record needs a thumb contact
            mine = np.flatnonzero(cp_digit == "thumb")
            gap = np.abs(obj.signed_distance(cp_pos[mine]).distance)
            if gap.min() <= CLOSING_MAX_GAP_M:
                desired.append(int(mine[np.argmin(gap)]))
                thumb_added = True
        desired_ids = np.array(sorted(set(desired)), dtype=np.int64)

        thumb_ids = np.flatnonzero(cp_digit == "thumb")
        q, T = fit.q, fit.T_object_hand
        skin_weight, move_wrist = 3.0, True
        best: tuple[float, FloatArray, FloatArray] | None = None
        for closing in range(CLOSING_PASSES):
            ref = refine_grasp(
                hand,
                q,
                T,
                desired_ids,
                obj.distance_arrays,
                skin_segment=self.skin.segment,
                skin_local=self.skin.local,
                params=Params().with_(refine_max_gap_m=CLOSING_MAX_GAP_M if closing == 0 else 0.03),
                optimise_wrist=move_wrist,
                max_wrist_shift_m=MAX_WRIST_SHIFT_M,
                skin_weight=skin_weight,
            )
            q, T = ref.q, ref.T_object_hand
            found = find_contacts(obj, hand, q, T, CONTACT_DISTANCE_M)
            ids = np.asarray(found.ids, dtype=np.int64)
            pen = float(max(ref.max_penetration_m, -found.all_distances.min()))
            has_thumb = bool(np.isin(ids, thumb_ids).any())
            bad = self._violation(found, pen, thumb_ids)
            if best is None or bad < best[0]:
                best = (bad, q.copy(), T.copy())
            if bad == 0.0 or closing == CLOSING_PASSES - 1:
                break
            # another pass: hold the contacts made and close the thumb's pulp onto the surface; from
            # the third pass on, first move the whole hand to bring the thumb's point nearest the
            # surface within 2 mm of it (our thumb reaches less far than the ManoHand's)
            extra: list[int] = []
            # a pass for the thumb lowers the skin rows' weight; one for the penetration raises it
            # (with the thumb on, the penetration pass moves the joints only, to keep the thumb there)
            skin_weight, move_wrist = (RETRY_SKIN_WEIGHT, True) if not has_thumb else (4.0, False)
            if not has_thumb:
                gaps = np.abs(found.all_distances[thumb_ids])
                extra = thumb_ids[gaps <= CLOSING_MAX_GAP_M].tolist() or [int(thumb_ids[np.argmin(gaps)])]
                if closing >= 1:
                    k = int(thumb_ids[np.argmin(gaps)])
                    p = hand.contact_positions(q, np.array([k])) @ T[:3, :3].T + T[:3, 3]
                    sdk = obj.signed_distance(p)
                    step = (sdk.closest[0] - p[0]) * max(0.0, 1.0 - 0.002 / max(float(sdk.distance[0]), 1e-9))
                    T = T.copy()
                    T[:3, 3] += step
            desired_ids = np.array(sorted(set(ids.tolist()) | set(extra)), dtype=np.int64)
        if best is not None and best[0] > 0.0:
            q, T = self._nudge(obj, best[1], best[2], thumb_ids)
            found = find_contacts(obj, hand, q, T, CONTACT_DISTANCE_M)
            ids = np.asarray(found.ids, dtype=np.int64)
            pen = self._penetration(obj, q, T, found)
        names = [hand.contact_names[i] for i in ids]
        if len(ids) < 3:
            raise RetargetError(f"only {len(ids)} contact(s) within 5 mm after closing ({', '.join(names) or 'none'})")
        if not any(n.startswith("thumb") for n in names):
            raise RetargetError(f"no thumb contact after closing ({len(ids)} contacts: {', '.join(names)})")
        if pen > MAX_PENETRATION_M:
            raise RetargetError(
                f"the hand penetrates the object by {pen * 1000:.1f} mm after closing "
                f"(at most {MAX_PENETRATION_M * 1000:.0f} mm)"
            )
        kin = hand.forward(q)

        # figures
        kp_final = self.keypoints.positions(hand, kin) @ T[:3, :3].T + T[:3, 3]
        tips = {}
        for d in DIGITS:
            i = self.keypoints.names.index(f"{d}_tip")
            tips[d] = float(np.linalg.norm(kp_final[i] - tg[i]))
        kept_d, _ = cKDTree(src_pts).query(found.hand_positions, k=1)
        result_iou = None
        if samples is not None:
            result_iou = contactmap.iou(self.hand_map(samples, q, T), self.source_map(samples, dofs, T_op))
        return RetargetResult(
            T_object_hand=T,
            q=q,
            contact_ids=ids,
            fit_rms_m=fit.rms_m,
            fingertip_error_m=float(np.mean(list(tips.values()))),
            fingertip_errors_m=tips,
            contacts_kept=int(np.count_nonzero(kept_d <= KEPT_RADIUS_M)),
            source_digits=digits,
            desired_contacts=tuple(hand.contact_names[i] for i in desired_ids),
            max_penetration_m=pen,
            iou=result_iou,
            seconds=time.perf_counter() - t0,
            thumb_closed_without_source_contact=thumb_added,
        )


@lru_cache(maxsize=8)
def _hand_map_surface(length_m: float, breadth_m: float) -> contactmap.LocalSurface:
    from graspmatch.hand.geometry import local_meshes

    hand = HandModel(HandParams(length_m, breadth_m))
    return contactmap.surface_points([(m.vertices, m.faces) for m in local_meshes(hand)])


def posed_hand_surface(
    hand: HandModel, q: FloatArray, T_object_hand: FloatArray
) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    """Contact-map points (:func:`contactmap.surface_points`), vertices and faces of our posed
    hand's closed segment meshes, in the object frame (right hand)."""
    from graspmatch.hand.geometry import local_meshes

    if hand.params.side != "right":
        raise ValueError("contact maps are made for right hands")
    kin = hand.forward(np.asarray(q, dtype=np.float64))
    Ts = [np.asarray(T_object_hand, dtype=np.float64) @ T for T in kin.T_hand_segment]
    Vs, Fs, base = [], [], 0
    for T, m in zip(Ts, local_meshes(hand), strict=True):
        Vs.append(np.asarray(m.vertices) @ T[:3, :3].T + T[:3, 3])
        Fs.append(np.asarray(m.faces, dtype=np.int64) + base)
        base += len(m.vertices)
    surf = _hand_map_surface(hand.params.length_m, hand.params.breadth_m)
    return surf.posed(Ts), np.concatenate(Vs), np.concatenate(Fs)


def make_retargeter(hand_dir: str | Path, name: str = "ManoHand") -> Retargeter:
    """Read a GraspIt! hand folder and fit our hand's size to it once."""
    src = load_graspit_hand(hand_dir, name)
    kp = source_keypoints(src)
    return Retargeter(src, kp, fit_hand_size(kp))
