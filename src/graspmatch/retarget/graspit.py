"""A GraspIt! hand (robot XML + link meshes) and its forward kinematics, in SI units.

What is read (GraspIt!'s own conventions, checked against the files of ``graspit_manohand``):

* ``<robot>`` XML (e.g. ``ManoHand.xml``): ``<palm>`` names the palm's link file; each
  ``<chain>`` has a ``<transform>`` (base of the chain in the palm frame), ``<joint
  type="Revolute">`` entries with DH parameters, and ``<link dynamicJointType=...>`` entries.
* ``<transform>``: its children in order, ``<translation>`` (mm), ``<rotation>angle axis
  </rotation>`` (degrees about x, y or z) and ``<rotationMatrix>`` (9 numbers, **column-major**:
  the first three are the first column; read row-major, the ManoHand's thumb points away from
  every object).  Composed in the listed order, each in the frame of the previous one:
  ``T = T_1 @ T_2 @ ...`` (a translation then a rotation places a rotated frame at the
  translation).
* Joints: GraspIt!'s DH convention ``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` (lengths in mm, angles in
  degrees), ``theta`` written as ``d<k>[*ratio][+offset]``: DOF ``k`` times the coupling ratio
  plus the offset.  Only revolute joints (theta moved by a DOF) are supported.
* Links: a link's frame is the frame after its last joint; ``dynamicJointType`` says how many of
  the chain's joints a link takes (``Revolute`` 1, ``Universal`` 2, ``Ball`` 3).  Each link's
  XML (``<geometryFile>``) names its mesh, a VRML 2.0 IndexedFaceSet in mm
  (:mod:`graspmatch.retarget.vrml`), looked up beside the robot XML, in its ``iv/`` folder, or in
  the folder's ``iv/``.

Everything is converted once: metres and radians inside.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from graspmatch.errors import InputFileError
from graspmatch.retarget.vrml import read_indexed_face_sets

FloatArray = NDArray[np.float64]
MM = 1e-3

#: Joints a link takes, by its ``dynamicJointType``.
LINK_JOINTS = {"Revolute": 1, "Universal": 2, "Ball": 3}

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_THETA = re.compile(rf"^\s*d(\d+)\s*(?:\*\s*({_NUM}))?\s*(?:\+\s*({_NUM}))?\s*$")


class HandFolderError(InputFileError):
    """A GraspIt! hand folder or one of its files is missing or malformed."""


def rot_axis(axis: str, angle_rad: float) -> FloatArray:
    """Rotation matrix (3, 3) about ``x``, ``y`` or ``z``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    if axis == "x":
        return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])
    if axis == "z":
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    raise ValueError(f"rotation axis must be x, y or z, not {axis!r}")


def dh_matrix(theta: float, d: float, a: float, alpha: float) -> FloatArray:
    """GraspIt!'s DH transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` (4, 4); lengths in metres."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


@dataclass(frozen=True)
class DHJoint:
    """A revolute joint: ``theta = dof * ratio + offset``; DH lengths [m], angles [rad]."""

    dof: int
    ratio: float
    offset_rad: float
    d_m: float
    a_m: float
    alpha_rad: float
    limits_rad: tuple[float, float]

    def matrix(self, dofs: FloatArray) -> FloatArray:
        return dh_matrix(dofs[self.dof] * self.ratio + self.offset_rad, self.d_m, self.a_m, self.alpha_rad)


@dataclass(frozen=True)
class Link:
    """A rigid link: its mesh in its own frame [m] and the chain joint whose frame it rides."""

    name: str
    vertices: FloatArray
    faces: NDArray[np.int64]
    last_joint: int  # index into the chain's joints; -1 for the palm
    source: str


@dataclass(frozen=True)
class Chain:
    """A finger chain: base transform in the palm frame, joints and links."""

    T_palm_base: FloatArray
    joints: tuple[DHJoint, ...]
    links: tuple[Link, ...]

    @property
    def digit(self) -> str:
        """Digit name from the first link's file stem (``index1`` -> ``index``, ``mid`` ->
        ``middle``, ``pinky`` -> ``little``)."""
        stem = re.sub(r"\d+$", "", self.links[0].name).lower()
        return {"mid": "middle", "pinky": "little"}.get(stem, stem)

    def frames(self, dofs: FloatArray) -> FloatArray:
        """(n_joints + 1, 4, 4): the base frame and the frame after each joint, palm frame [m]."""
        out = [self.T_palm_base]
        for j in self.joints:
            out.append(out[-1] @ j.matrix(dofs))
        return np.array(out)


@dataclass(frozen=True)
class GraspItHand:
    """A GraspIt! hand: palm link and chains (see the module docstring)."""

    name: str
    palm: Link
    chains: tuple[Chain, ...]
    source: str

    @cached_property
    def n_dofs(self) -> int:
        return 1 + max(j.dof for c in self.chains for j in c.joints)

    @property
    def links(self) -> list[Link]:
        return [self.palm] + [lk for c in self.chains for lk in c.links]

    def link_transforms(self, dofs: FloatArray) -> list[FloatArray]:
        """(4, 4) pose of every link (palm first, then each chain's links) in the palm frame [m]."""
        q = self._dofs(dofs)
        out = [np.eye(4)]
        for c in self.chains:
            F = c.frames(q)
            out.extend(F[lk.last_joint + 1] for lk in c.links)
        return out

    def _dofs(self, dofs: FloatArray) -> FloatArray:
        q = np.asarray(dofs, dtype=np.float64).reshape(-1)
        if q.shape != (self.n_dofs,):
            raise ValueError(f"{self.name} takes {self.n_dofs} DOF values, got {q.size}")
        return q

    def posed_vertices(self, dofs: FloatArray, T_object_palm: FloatArray | None = None) -> list[FloatArray]:
        """Every link's vertices (n_i, 3) posed, in the object frame [m] (palm frame if None)."""
        T0 = np.eye(4) if T_object_palm is None else np.asarray(T_object_palm, dtype=np.float64)
        out = []
        for lk, T in zip(self.links, self.link_transforms(dofs), strict=True):
            M = T0 @ T
            out.append(lk.vertices @ M[:3, :3].T + M[:3, 3])
        return out

    def posed_mesh(
        self, dofs: FloatArray, T_object_palm: FloatArray | None = None
    ) -> tuple[FloatArray, NDArray[np.int64], NDArray[np.int64]]:
        """All links as one mesh: vertices (n, 3) [m], faces (m, 3), and each face's link index."""
        Vs = self.posed_vertices(dofs, T_object_palm)
        faces, owner, base = [], [], 0
        for i, (lk, V) in enumerate(zip(self.links, Vs, strict=True)):
            faces.append(lk.faces + base)
            owner.append(np.full(len(lk.faces), i, dtype=np.int64))
            base += len(V)
        return np.concatenate(Vs), np.concatenate(faces), np.concatenate(owner)


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------


def _floats(text: str | None, n: int, where: str, what: str) -> list[float]:
    try:
        vals = [float(x) for x in (text or "").split()]
    except ValueError:
        raise HandFolderError(where, f"{what} must be {n} numbers, got {text!r}") from None
    if len(vals) != n:
        raise HandFolderError(where, f"{what} must be {n} numbers, got {len(vals)}")
    return vals


def parse_transform(elem: ET.Element | None, where: str) -> FloatArray:
    """(4, 4) transform of a ``<transform>`` element [m] (see the module docstring)."""
    T = np.eye(4)
    if elem is None:
        return T
    for child in elem:
        M = np.eye(4)
        if child.tag == "translation":
            M[:3, 3] = np.array(_floats(child.text, 3, where, "a translation")) * MM
        elif child.tag == "rotation":
            parts = (child.text or "").split()
            if len(parts) != 2 or parts[1].lower() not in ("x", "y", "z"):
                raise HandFolderError(where, f"a rotation must be 'ANGLE x|y|z', got {child.text!r}")
            try:
                ang = np.deg2rad(float(parts[0]))
            except ValueError:
                raise HandFolderError(where, f"a rotation angle must be a number, got {parts[0]!r}") from None
            M[:3, :3] = rot_axis(parts[1].lower(), ang)
        elif child.tag == "rotationMatrix":
            R = np.array(_floats(child.text, 9, where, "a rotationMatrix")).reshape(3, 3).T  # column-major
            if not np.allclose(R.T @ R, np.eye(3), atol=2e-3) or np.linalg.det(R) < 0:
                raise HandFolderError(where, "a rotationMatrix is not a rotation")
            u, _, vt = np.linalg.svd(R)  # the file's 4 decimals: the nearest rotation
            M[:3, :3] = u @ vt
        else:
            continue
        T = T @ M
    return T


def _text(elem: ET.Element, tag: str, where: str) -> str:
    child = elem.find(tag)
    if child is None or child.text is None:
        raise HandFolderError(where, f"<{elem.tag}> has no <{tag}>")
    return child.text.strip()


def _joint(elem: ET.Element, where: str) -> DHJoint:
    if elem.get("type", "Revolute") != "Revolute":
        raise HandFolderError(where, f"joint type {elem.get('type')!r} is not supported (Revolute only)")
    theta = _text(elem, "theta", where)
    m = _THETA.match(theta)
    if m is None:
        raise HandFolderError(where, f"joint theta {theta!r} is not 'd<k>[*ratio][+offset]'")
    vals = {}
    for tag in ("d", "a", "alpha", "minValue", "maxValue"):
        try:
            vals[tag] = float(_text(elem, tag, where))
        except ValueError:
            raise HandFolderError(where, f"joint <{tag}> is not a number") from None
    return DHJoint(
        dof=int(m.group(1)),
        ratio=float(m.group(2)) if m.group(2) else 1.0,
        offset_rad=float(np.deg2rad(float(m.group(3)))) if m.group(3) else 0.0,
        d_m=vals["d"] * MM,
        a_m=vals["a"] * MM,
        alpha_rad=float(np.deg2rad(vals["alpha"])),
        limits_rad=(float(np.deg2rad(vals["minValue"])), float(np.deg2rad(vals["maxValue"]))),
    )


def _find_file(name: str, dirs: list[Path]) -> Path | None:
    for d in dirs:
        if (d / name).is_file():
            return d / name
    return None


def _link(file_name: str, last_joint: int, dirs: list[Path], where: str) -> Link:
    xml_path = _find_file(file_name, dirs)
    if xml_path is None:
        raise HandFolderError(where, f"link file {file_name} not found (looked in {', '.join(map(str, dirs))})")
    try:
        root = ET.parse(xml_path).getroot()
    except (ET.ParseError, OSError) as e:
        raise HandFolderError(xml_path, f"not a readable link XML ({e})") from None
    geom = root.find("geometryFile")
    if geom is None or not (geom.text or "").strip():
        raise HandFolderError(xml_path, "has no <geometryFile>")
    mesh_path = _find_file(geom.text.strip(), [xml_path.parent, *dirs])
    if mesh_path is None:
        raise HandFolderError(xml_path, f"mesh {geom.text.strip()} not found")
    V, F = read_indexed_face_sets(mesh_path)
    return Link(Path(file_name).stem, V * MM, F, last_joint, str(mesh_path))


def find_robot_xml(folder: str | Path, name: str = "ManoHand") -> Path:
    """``folder/NAME.xml`` or ``folder/raw/NAME.xml``; HandFolderError naming the folder if neither."""
    root = Path(folder).expanduser()
    if not root.is_dir():
        raise HandFolderError(root, "no such folder (expected a GraspIt! hand folder)")
    for cand in (root / f"{name}.xml", root / "raw" / f"{name}.xml"):
        if cand.is_file():
            return cand
    raise HandFolderError(root, f"not a {name} folder: no {name}.xml in it or in its raw/ folder")


def load_graspit_hand(folder: str | Path, name: str = "ManoHand") -> GraspItHand:
    """Read a GraspIt! hand folder (``NAME.xml`` and its link files); errors name the file."""
    xml_path = find_robot_xml(folder, name)
    where = str(xml_path)
    try:
        root = ET.parse(xml_path).getroot()
    except (ET.ParseError, OSError) as e:
        raise HandFolderError(xml_path, f"not a readable robot XML ({e})") from None
    if root.tag != "robot":
        raise HandFolderError(xml_path, f"root element is <{root.tag}>, not <robot>")
    dirs = [xml_path.parent, xml_path.parent / "iv", xml_path.parent.parent / "iv"]
    palm = _link(_text(root, "palm", where), -1, dirs, where)
    chains = []
    for ch in root.findall("chain"):
        T = parse_transform(ch.find("transform"), where)
        joints = tuple(_joint(j, where) for j in ch.findall("joint"))
        links, used = [], 0
        for lk in ch.findall("link"):
            kind = lk.get("dynamicJointType", "Revolute")
            if kind not in LINK_JOINTS:
                raise HandFolderError(where, f"link dynamicJointType {kind!r} is not one of {', '.join(LINK_JOINTS)}")
            used += LINK_JOINTS[kind]
            if used > len(joints):
                raise HandFolderError(where, f"chain {len(chains)} has more link joints than joints ({len(joints)})")
            links.append(_link((lk.text or "").strip(), used - 1, dirs, where))
        if not joints or not links:
            raise HandFolderError(where, f"chain {len(chains)} has no joints or no links")
        chains.append(Chain(T, joints, tuple(links)))
    if not chains:
        raise HandFolderError(where, "has no <chain>")
    return GraspItHand(str(root.get("DBName") or xml_path.stem), palm, tuple(chains), where)
