"""Retargeting GraspIt!'s ManoHand grasps to our hand, and ``db import ycb-affordance``."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest

from graspmatch.errors import GraspmatchError, InputFileError, MeshError
from graspmatch.hand.model import N_DOF, HandModel, HandParams
from graspmatch.retarget.contactmap import contact_map, iou, surface_points
from graspmatch.retarget.fit import fit_pose
from graspmatch.retarget.graspit import HandFolderError, dh_matrix, load_graspit_hand, rot_axis
from graspmatch.retarget.keypoints import hand_keypoints
from graspmatch.retarget.vrml import read_indexed_face_sets
from graspmatch.retarget.ycb_affordance import GraspPickleError, list_grasp_files, read_grasp_pickle
from graspmatch.transforms import exp_so3
from helpers import DATA, invoke

MANO = DATA / "graspit_manohand"
AFF = DATA / "ycb_affordance" / "grasps"
YCB = DATA / "ycb"
needs_mano = pytest.mark.skipif(
    not (MANO / "raw" / "ManoHand.xml").is_file(), reason="../shared/data/graspit_manohand is absent"
)
needs_aff = pytest.mark.skipif(
    not (AFF.is_dir() and YCB.is_dir() and MANO.is_dir()),
    reason="../shared/data (ycb_affordance, ycb, graspit_manohand) is absent",
)


# ------------------------------------------------------------------------------------ VRML


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_vrml_quads_are_fanned_and_comments_ignored(tmp_path):
    p = _write(
        tmp_path / "q.wrl",
        "#VRML V2.0 utf8\n# a comment\nShape { geometry IndexedFaceSet {\n"
        "coord Coordinate { point [0 0 0, 1 0 0, 1 1 0, 0 1 0] } # more\n"
        "coordIndex [0, 1, 2, 3, -1, 0, 2, 1] } }\n",
    )
    V, F = read_indexed_face_sets(p)
    assert V.shape == (4, 3)
    assert F.tolist() == [[0, 1, 2], [0, 2, 3], [0, 2, 1]]


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("solid x\n", "not a VRML 2.0 file"),
        ("#VRML V2.0 utf8\nShape { }\n", "no IndexedFaceSet"),
        (
            "#VRML V2.0 utf8\nIndexedFaceSet { coord Coordinate { point [0 0 0, 1 0 0, 0 1 0] } "
            "coordIndex [0, 1, 7, -1] }",
            "out of range",
        ),
        (
            "#VRML V2.0 utf8\nIndexedFaceSet { coord Coordinate { point [0 0 x] } coordIndex [0, 1, 2, -1] }",
            "not a number",
        ),
        (
            "#VRML V2.0 utf8\nTransform { scale 2 2 2 children [ IndexedFaceSet { coord Coordinate { point "
            "[0 0 0, 1 0 0, 0 1 0] } coordIndex [0, 1, 2, -1] } ] }",
            "not supported",
        ),
    ],
)
def test_vrml_bad_files_name_the_file(tmp_path, text, problem):
    p = _write(tmp_path / "bad.wrl", text)
    with pytest.raises(MeshError, match=problem) as e:
        read_indexed_face_sets(p)
    assert str(p) in str(e.value)


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    V, F = [], []
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            V.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            F.append([int(x.split("/")[0]) - 1 for x in line.split()[1:]])
    return np.array(V), np.array(F)


@needs_mano
def test_vrml_link_meshes_match_the_obj_conversions():
    for wrl in sorted((MANO / "raw" / "iv").glob("*.wrl")):
        V, F = read_indexed_face_sets(wrl)
        Vo, Fo = _read_obj(MANO / "obj_mm" / f"{wrl.stem}.obj")
        assert V.shape == Vo.shape, wrl.name
        np.testing.assert_allclose(V, Vo, atol=1e-5)
        assert sorted(map(tuple, np.sort(F, axis=1))) == sorted(map(tuple, np.sort(Fo, axis=1))), wrl.name


# ------------------------------------------------------------------------------------ kinematics


@needs_mano
def test_manohand_xml_agrees_with_its_kinematics_json():
    """Chain rotations (column-major rotationMatrix), DH parameters and couplings as the
    ManoHand's own kinematics.json (metres, radians) gives them."""
    hand = load_graspit_hand(MANO)
    kin = json.loads((MANO / "raw" / "kinematics.json").read_text())
    prefix = {"index": "index", "middle": "mid", "ring": "ring", "little": "pinky", "thumb": "thumb"}
    assert hand.n_dofs == 16
    for chain in hand.chains:
        p = prefix[chain.digit]
        np.testing.assert_allclose(chain.T_palm_base[:3, :3], np.array(kin[f"{p}_graspit_origin"]), atol=2e-3)
        for k, j in enumerate(chain.joints):
            d, theta, a, alpha = kin[f"{p}_{k}_dh"]
            assert j.d_m == pytest.approx(d, abs=1e-9)
            assert j.offset_rad == pytest.approx(theta, abs=1e-9)
            assert j.a_m == pytest.approx(a, abs=1e-9)
            assert j.alpha_rad == pytest.approx(alpha, abs=1e-9)
            assert j.ratio == pytest.approx(kin[f"{p}_{k}_dof_coeff"])
            assert j.dof == kin[f"{p}_{k}_dof_index"]


def _T(R=None, t=None):
    M = np.eye(4)
    if R is not None:
        M[:3, :3] = R
    if t is not None:
        M[:3, 3] = t
    return M


@needs_mano
def test_dh_posing_matches_a_chain_computed_by_hand():
    """The index chain of ManoHand.xml written out by hand (translation mm -> m, Rx(-90), then
    Rz(theta) Tz(d) Tx(a) Rx(alpha) per joint, theta = dof * ratio + offset): link poses and the
    posed link meshes (from the OBJ conversions) agree."""
    hand = load_graspit_hand(MANO)
    dofs = np.zeros(16)
    dofs[[0, 1, 2]] = [0.15, 0.6, 0.9]
    base = _T(t=np.array([7.57268428388, 1.18307178906, 26.8722943172]) * 1e-3) @ _T(rot_axis("x", np.radians(-90)))

    def joint(theta_deg, d_mm, a_mm, alpha_deg):
        return (
            _T(rot_axis("z", np.radians(theta_deg)))
            @ _T(t=[0, 0, d_mm * 1e-3])
            @ _T(t=[a_mm * 1e-3, 0, 0])
            @ _T(rot_axis("x", np.radians(alpha_deg)))
        )

    deg = np.degrees(dofs)
    F1 = base @ joint(deg[0], 0, 0, 90) @ joint(deg[1] - 6.15184417882, -4.97160968264, -32.6218355376, 0)
    F2 = F1 @ joint(deg[2] + 10.5075190962, -4.94209809876, -21.6369831415, 0)
    F3 = F2 @ joint(deg[2] * 0.6, 0, 0, 0)
    names = [lk.name for lk in hand.links]
    Ts = hand.link_transforms(dofs)
    posed = hand.posed_vertices(dofs)
    for name, F in (("index1", F1), ("index2", F2), ("index3", F3)):
        i = names.index(name)
        np.testing.assert_allclose(Ts[i], F, atol=1e-12)
        Vo, _ = _read_obj(MANO / "obj_mm" / f"{name}.obj")
        np.testing.assert_allclose(posed[i], Vo * 1e-3 @ F[:3, :3].T + F[:3, 3], atol=1e-8)
    # the PIP lies one proximal phalanx (|a| = 32.6 mm, d = 5.0 mm) from the MCP
    assert np.linalg.norm(F1[:3, 3] - base[:3, 3]) == pytest.approx(np.hypot(32.6218355376, 4.97160968264) * 1e-3)
    np.testing.assert_allclose(
        dh_matrix(0.3, 0.01, 0.02, 0.4),
        _T(rot_axis("z", 0.3)) @ _T(t=[0, 0, 0.01]) @ _T(t=[0.02, 0, 0]) @ _T(rot_axis("x", 0.4)),
    )


@needs_aff
def test_posed_manohand_touches_the_objects_with_the_thumb():
    """Posed with the dataset's palm poses and DOFs, the thumb's last link is within 5 mm of the
    object in nearly every grasp (README: 97 %); read row-major, the rotationMatrix would miss."""
    import warnings

    from graspmatch.objects import load_object

    hand = load_graspit_hand(MANO)
    thumb = [lk.name for lk in hand.links].index("thumb3")
    files = list_grasp_files(AFF)[::10]
    hits, n, objs = 0, 0, {}
    for f in files:
        g = read_grasp_pickle(f)
        mesh = YCB / f"{g.object_id}.ply"
        if not mesh.is_file():
            continue
        if g.object_id not in objs:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                objs[g.object_id] = load_object(mesh, units="m", up="+z")
        V = hand.posed_vertices(g.dofs, g.T_object_palm)[thumb]
        hits += bool(np.abs(objs[g.object_id].signed_distance(V).distance).min() <= 0.005)
        n += 1
    assert n >= 25
    assert hits / n >= 0.9


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_recovers_our_own_posed_hand(seed):
    """Our hand posed at random (inside the limits), re-fitted from its keypoints from a perturbed
    start: every keypoint within 1 mm, joints within the limits."""
    hand = HandModel(HandParams(0.17, 0.09))
    kp = hand_keypoints(hand)
    rng = np.random.default_rng(seed)
    lim = hand.joint_limits
    q = lim[:, 0] + (lim[:, 1] - lim[:, 0]) * rng.uniform(0.15, 0.85, N_DOF)
    T = _T(exp_so3(rng.normal(size=3)), rng.normal(size=3) * 0.1)
    targets = kp.positions(hand, hand.forward(q)) @ T[:3, :3].T + T[:3, 3]
    T0 = _T(exp_so3(rng.normal(size=3) * 0.15) @ T[:3, :3], T[:3, 3] + rng.normal(size=3) * 0.01)
    fit = fit_pose(hand, kp, targets, T0, np.zeros(N_DOF))
    assert fit.errors.max() < 1e-3
    assert np.all(fit.q >= lim[:, 0] - 1e-12) and np.all(fit.q <= lim[:, 1] + 1e-12)
    np.testing.assert_allclose(fit.T_object_hand[:3, 3], T[:3, 3], atol=1e-3)


def test_fit_keeps_joint_limits_for_unreachable_targets():
    hand = HandModel()
    kp = hand_keypoints(hand)
    q = np.zeros(N_DOF)
    q[hand.angles_from_dict({"index_pip_flex": 1.0}).astype(bool)] = np.radians(150)  # beyond 105 deg
    targets = kp.positions(hand, hand.forward(q))
    fit = fit_pose(hand, kp, targets, np.eye(4), np.zeros(N_DOF))
    lim = hand.joint_limits
    assert np.all(fit.q <= lim[:, 1] + 1e-12) and np.all(fit.q >= lim[:, 0] - 1e-12)


# ------------------------------------------------------------------------------------ contact maps


def test_contact_map_threshold_and_iou():
    import trimesh

    from graspmatch.retarget.contactmap import object_samples

    box = trimesh.creation.box([0.1, 0.1, 0.1])
    S = object_samples(box, 20000, seed=0)
    plate = trimesh.creation.box([0.04, 0.04, 0.002])
    surf = surface_points([(plate.vertices, plate.faces)])
    for gap, expect_any in ((0.003, True), (0.009, False)):
        T = _T(t=[0.0, 0.0, 0.05 + 0.001 + gap])  # plate's lower face `gap` above the box's top face
        pts = surf.posed([T])
        V = np.asarray(plate.vertices) @ T[:3, :3].T + T[:3, 3]
        m = contact_map(S, pts, V, np.asarray(plate.faces))
        assert m.any() == expect_any
        if expect_any:
            # the top-face points within 5 mm of the plate's lower face 3 mm above: the 40 mm square
            # grown by 4 mm (3-4-5 triangle), area 40^2 + 4 * 40 * 4 + pi 4^2 mm^2, of the box's 0.06 m^2
            assert np.all(np.abs(S[m][:, 2] - 0.05) < 1e-9)
            assert m.mean() == pytest.approx((1600 + 640 + np.pi * 16) * 1e-6 / 0.06, rel=0.06)
    a = np.zeros(10, bool)
    a[:4] = True
    b = np.zeros(10, bool)
    b[2:6] = True
    assert iou(a, b) == pytest.approx(2 / 6)
    assert iou(a, a) == 1.0
    assert iou(np.zeros(3, bool), np.zeros(3, bool)) == 0.0


# ------------------------------------------------------------------------------------ pickles and folders


def _good_pickle(path: Path, object_id: str = "007_tuna_fish_can") -> Path:
    data = {
        "body": f"/x/{object_id}/google_16k/nontextured_transformed.wrl",
        "pose": [0, 0, 0.1, 0, 0, 0, 1],
        "dofs": tuple([0.0] * 16),
        "taxonomy": 3,
        "quality": np.float64(0.2),
        "pca_poses": np.zeros((1, 45)),
    }
    path.write_bytes(pickle.dumps(data, protocol=2))
    return path


def test_grasp_pickle_reads_numpy_fields_and_refuses_code(tmp_path):
    g = read_grasp_pickle(_good_pickle(tmp_path / "obj_5_grasp_0.pickle"))
    assert g.object_id == "007_tuna_fish_can" and g.taxonomy == 3
    assert g.record_name == "007_tuna_fish_can__obj_5_grasp_0"
    np.testing.assert_allclose(g.T_object_palm, _T(t=[0, 0, 0.1]))

    class Evil:
        def __reduce__(self):
            return (print, ("this must never run",))

    bad = tmp_path / "evil.pickle"
    bad.write_bytes(pickle.dumps({"body": "a/b/c/d", "x": Evil()}))
    with pytest.raises(GraspPickleError, match="not a readable grasp pickle"):
        read_grasp_pickle(bad)
    trunc = tmp_path / "trunc.pickle"
    trunc.write_bytes((tmp_path / "obj_5_grasp_0.pickle").read_bytes()[:40])
    with pytest.raises(GraspPickleError, match=str(trunc)):
        read_grasp_pickle(trunc)
    nodofs = tmp_path / "nodofs.pickle"
    nodofs.write_bytes(pickle.dumps({"body": "/x/y/google_16k/z", "pose": [0] * 7}))
    with pytest.raises(GraspPickleError, match="no 'dofs'"):
        read_grasp_pickle(nodofs)


def test_not_a_manohand_folder(tmp_path):
    with pytest.raises(HandFolderError, match="not a ManoHand folder") as e:
        load_graspit_hand(tmp_path)
    assert str(tmp_path) in str(e.value)


# ------------------------------------------------------------------------------------ the import


def _import_cli(*args):
    from graspmatch.commands import db

    return invoke([db], "db", "import", "ycb-affordance", *args)


@needs_mano
def test_import_wrong_folders_end_with_one_line_errors(tmp_path):
    grasps = tmp_path / "grasps"
    grasps.mkdir()
    models = tmp_path / "models"
    models.mkdir()
    (models / "007_tuna_fish_can.ply").write_text("ply\n")
    code, res = _import_cli("--grasps", grasps, "--models", models, "--hand", MANO, "--out", tmp_path / "db")
    assert code == 2 and "no YCB-Affordance grasp pickles" in str(res.exception) and str(grasps) in str(res.exception)
    _good_pickle(grasps / "obj_5_grasp_0.pickle")
    empty = tmp_path / "empty"
    empty.mkdir()
    code, res = _import_cli("--grasps", grasps, "--models", empty, "--hand", MANO, "--out", tmp_path / "db")
    assert code == 2 and "holds no YCB meshes" in str(res.exception) and str(empty) in str(res.exception)
    code, res = _import_cli("--grasps", grasps, "--models", models, "--hand", empty, "--out", tmp_path / "db")
    assert code == 2 and "not a ManoHand folder" in str(res.exception)
    assert isinstance(res.exception, GraspmatchError) and "\n" not in str(res.exception)


@needs_aff
def test_import_a_few_real_grasps(tmp_path, monkeypatch):
    """Three tuna-can grasps, a skillet grasp (no mesh in ../shared/data/ycb), a corrupt pickle:
    imported records satisfy the acceptance rules, the others are skipped with their reasons; a
    second run writes the same records; ``--database ycb-affordance`` finds the default folder."""
    from graspmatch.database.store import load_database

    grasps = tmp_path / "grasps"
    grasps.mkdir()
    for name in ("obj_5_grasp_0", "obj_5_grasp_3", "obj_5_grasp_6", "obj_23_grasp_0"):
        shutil.copyfile(AFF / f"{name}.pickle", grasps / f"{name}.pickle")
    (grasps / "obj_9_grasp_9.pickle").write_bytes(b"\x80\x02}q\x00(X\x04")  # truncated
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    args = ["--grasps", grasps, "--models", YCB, "--hand", MANO, "--processes", "1"]
    code, res = _import_cli(*args)
    assert code == 0, res.output
    out = tmp_path / "xdg" / "graspmatch" / "databases" / "ycb-affordance"
    summary = json.loads((out / "import_summary.json").read_text())
    rows = {r["name"]: r for r in summary["grasps"]}
    assert rows["027_skillet__obj_23_grasp_0"]["status"] == "skipped"
    assert "mesh not found" in rows["027_skillet__obj_23_grasp_0"]["reason"]
    assert rows["obj_9_grasp_9"]["status"] == "skipped" and "corrupt" in rows["obj_9_grasp_9"]["reason"]
    assert "imported" in res.output and "skipped: corrupt grasp file" in res.output
    db = load_database("ycb-affordance")
    assert 2 <= len(db) <= 3
    model = HandModel()
    for rec in db.records:
        assert rec.name.startswith("007_tuna_fish_can__obj_5_grasp_")
        names = [c.name for c in rec.contacts]
        assert len(names) >= 3 and any(n.startswith("thumb") for n in names)
        r = rec.provenance["retarget"]
        assert r["max_penetration_mm"] <= 2.0
        assert 0.0 <= r["retarget_iou"] <= 1.0
        assert rec.grasp_type.startswith("feix_") and rec.provenance["feix_taxonomy_index"] is not None
        # contacts recorded as db add records them: at the nearest surface points, within 5 mm
        obj = db.object(rec)
        hand = HandModel(rec.hand.params())
        P = hand.contact_positions(rec.q, rec.contact_ids) @ rec.T[:3, :3].T + rec.T[:3, 3]
        assert np.abs(obj.signed_distance(P).distance).max() <= 0.005 + 1e-9
        np.testing.assert_allclose(obj.signed_distance(rec.contact_positions).distance, 0.0, atol=1e-7)
        # the region: the surface near the hand, a sphere 2 cm beyond the farthest contact
        sph = rec.region["sphere"]
        reach = np.linalg.norm(rec.contact_positions - np.array(sph["center"]), axis=1).max()
        assert sph["radius"] == pytest.approx(reach + 0.02)
        assert db.region_mask(rec).sum() > 0
        assert model.contact_names[rec.contact_ids[0]] == rec.contacts[0].name
    # the mesh is kept as binary PLY and loads as the same mesh as the source's ASCII PLY
    from graspmatch.objects import load_object

    stored = out / "meshes" / "007_tuna_fish_can.ply"
    assert b"format binary_little_endian" in stored.read_bytes()[:200]
    a, b = load_object(stored, units="m", up="+z"), load_object(YCB / "007_tuna_fish_can.ply", units="m", up="+z")
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    before = {f.name: f.read_text() for f in (out / "records").glob("*.json")}
    mesh_before = stored.read_bytes()
    code, _ = _import_cli(*args)
    assert code == 0
    assert {f.name: f.read_text() for f in (out / "records").glob("*.json")} == before
    assert stored.read_bytes() == mesh_before


def test_named_database_not_built_yet(tmp_path, monkeypatch):
    from graspmatch.database.store import load_database, resolve_database_path
    from graspmatch.errors import DatabaseError

    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    assert resolve_database_path("ycb-affordance") == tmp_path / "graspmatch" / "databases" / "ycb-affordance"
    with pytest.raises(DatabaseError, match="graspmatch db import ycb-affordance"):
        load_database("ycb-affordance")
    assert isinstance(DatabaseError("x"), GraspmatchError) and not isinstance(DatabaseError("x"), InputFileError)
