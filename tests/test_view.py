"""``graspmatch view`` without a browser: folder checks, region faces, server routes, export file, CLI.

The page itself is tested in headless Chromium by ``tests/test_view_browser.py``.
"""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from graspmatch.errors import GraspFileError, InputFileError, OptionError
from graspmatch.export.gltf import read_glb_nodes
from graspmatch.viewer import LAYERS, ResultScene, ViewerServer, export_html, load_result_folder
from graspmatch.viewer._scene import FOV_DEG
from graspmatch.viewer.export import SECONDS_PER_GRASP
from graspmatch.viewer.server import start_viser, stop_viser
from helpers import synthesis_folder
from viewer_helpers import CLIP_S, OFFSET, TURN_DEG, simulated, with_clip

CLI = [sys.executable, "-c", "from graspmatch.cli import main; main()"]


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real ``synthesize --out`` folder with at least two ranked grasps."""
    return synthesis_folder(tmp_path_factory.mktemp("view") / "result")


def _copy(src: Path, dst: Path, **object_fields: object) -> Path:
    shutil.copytree(src, dst)
    if object_fields:
        data = json.loads((dst / "grasps.json").read_text())
        data["object"] = {**data["object"], **object_fields}
        (dst / "grasps.json").write_text(json.dumps(data))
    return dst


def _recording(page: str) -> dict:
    """The scene recording embedded in an exported page (viser's format: zstd + msgpack)."""
    import msgspec
    import zstandard

    m = re.search(r'window.__VISER_EMBED_DATA__="([^"]+)"', page)
    assert m, "no embedded scene in the page"
    raw = base64.b64decode(m.group(1))
    inner = zstandard.ZstdDecompressor().decompress(raw[8:], max_output_size=int.from_bytes(raw[:8], "little"))
    n = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8 : 8 + n])


def _visible_at(rec: dict, t: float) -> dict[str, bool]:
    """Node name -> visibility after every message up to time t."""
    vis: dict[str, bool] = {}
    for tm, msg in rec["messages"]:
        if tm <= t + 1e-9 and msg.get("type") == "SetSceneNodeVisibilityMessage":
            vis[msg["name"]] = bool(msg["visible"])
    return vis


def _get(url: str, timeout: float = 60.0) -> tuple[int, str, bytes]:
    """One GET (a loaded machine may be slow to answer: up to ``timeout`` s)."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as r:
            return r.status, r.headers.get("Content-Type", ""), r.read()
    except urllib.error.HTTPError as e:
        return e.code, "", b""


# ------------------------------------------------------------------ the folder


def test_load_result_folder_lists_exactly_the_synthesize_files(result_dir: Path) -> None:
    res = load_result_folder(result_dir)
    data = json.loads((result_dir / "grasps.json").read_text())
    assert res.files == ("grasps.json", *[g["glb"] for g in data["grasps"]])
    assert res.region is None
    assert res.name == data["object"]["name"]
    assert res.read("grasps.json") == (result_dir / "grasps.json").read_bytes()
    assert res.read("_viewer/region.json") == b"null"
    with pytest.raises(FileNotFoundError):
        res.read("object.ply")  # the page never needs it
    with pytest.raises(FileNotFoundError):
        res.read("../grasps.json")


def test_region_faces_index_the_glb_object_triangles(result_dir: Path, tmp_path: Path) -> None:
    """The faces handed to the page are the GLB object node's triangles whose centroid is in the region."""
    glb = read_glb_nodes(result_dir / "grasp_01.glb")["object"]
    z_mid = float(glb.bounds[:, 2].mean())
    spec = {"name": "top", "halfspace": {"point": [0.0, 0.0, z_mid], "normal": [0.0, 0.0, 1.0]}}
    res = load_result_folder(_copy(result_dir, tmp_path / "r", region=spec))
    reg = res.region
    assert reg is not None and reg["error"] is None and reg["name"] == "top"
    expected = np.nonzero(glb.triangles_center[:, 2] >= z_mid)[0]
    assert reg["n_faces"] == len(glb.faces)
    assert 0 < len(reg["faces"]) < len(glb.faces)
    np.testing.assert_array_equal(reg["faces"], expected)
    assert json.loads(res.read("_viewer/region.json"))["faces"] == reg["faces"]


def test_region_that_selects_nothing_is_reported_not_raised(result_dir: Path, tmp_path: Path) -> None:
    spec = {"sphere": {"center": [5.0, 5.0, 5.0], "radius": 0.01}}
    reg = load_result_folder(_copy(result_dir, tmp_path / "r", region=spec)).region
    assert reg is not None and reg["faces"] == []
    assert "selects no face" in reg["error"]


def test_bad_folders_are_named(result_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match="no such folder"):
        load_result_folder(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputFileError, match=r"grasps\.json: not found"):
        load_result_folder(tmp_path / "empty")
    d = _copy(result_dir, tmp_path / "fmt")
    (d / "grasps.json").write_text(json.dumps({"format": "something.else"}))
    with pytest.raises(GraspFileError, match=r"format is 'something\.else'"):
        load_result_folder(d)
    d = _copy(result_dir, tmp_path / "noglb")
    (d / "grasp_01.glb").unlink()
    with pytest.raises(GraspFileError, match=r"grasp_01\.glb, which is not in"):
        load_result_folder(d)
    d = _copy(result_dir, tmp_path / "escape")
    data = json.loads((d / "grasps.json").read_text())
    data["grasps"][0]["glb"] = "../grasp_01.glb"
    (d / "grasps.json").write_text(json.dumps(data))
    with pytest.raises(GraspFileError, match="must name a GLB file in the folder"):
        load_result_folder(d)


# ------------------------------------------------------------------ scene


def test_scene_shows_one_grasp_at_a_time_and_toggles_layers(result_dir: Path) -> None:
    res = load_result_folder(result_dir)
    server = start_viser(0)
    try:
        scene = ResultScene.build(server, res)
        n = len(res.data["grasps"])
        assert scene.ranks == list(range(1, n + 1))
        get = server.scene.get_handle_by_name
        for layer in ("hand", "contacts", "normals", "labels"):
            assert get(f"/{layer}") is not None
            assert all(get(f"/{layer}/g{r:02d}") is not None for r in scene.ranks), layer
        assert get("/object") is not None and get("/region") is None and not scene.has_region
        assert scene.shown == 1 and get("/hand/g01").visible and not get("/hand/g02").visible
        scene.show(2)
        assert scene.shown == 2
        assert [get(f"/hand/g{r:02d}").visible for r in scene.ranks] == [r == 2 for r in scene.ranks]
        assert get("/contacts/g02").visible and not get("/contacts/g01").visible
        # every desired contact of the grasp has a marker, achieved or missed
        g2 = res.data["grasps"][1]
        for c in g2["contacts"]:
            assert get(f"/contacts/g02/{c['name']}") is not None
        assert not get("/normals").visible  # normals start hidden
        for layer in LAYERS:
            scene.set_layer(layer, False)
        assert not get("/hand").visible and not get("/contacts").visible
        with pytest.raises(KeyError):
            scene.show(n + 1)
        # the camera looks at the grasp from outside it
        cam = scene.camera
        obj = read_glb_nodes(result_dir / "grasp_01.glb")["object"]
        assert np.linalg.norm(cam.look_at - obj.bounds.mean(axis=0)) < np.linalg.norm(obj.extents)
        assert np.linalg.norm(cam.position - cam.look_at) > 0.5 * np.linalg.norm(obj.extents)
        # ... and frames the grasp shown: every point of its hand inside the field of view
        assert cam is scene.cameras[2]
        nodes = read_glb_nodes(result_dir / "grasp_02.glb")
        hand = np.vstack([np.asarray(m.vertices) for k, m in nodes.items() if k.startswith("hand")])
        view = (cam.look_at - cam.position) / np.linalg.norm(cam.look_at - cam.position)
        ray = (hand - cam.position) / np.linalg.norm(hand - cam.position, axis=1)[:, None]
        assert np.degrees(np.arccos(np.clip(ray @ view, -1, 1))).max() < FOV_DEG / 2
    finally:
        stop_viser(server)


def test_region_layer_holds_the_region_faces(result_dir: Path, tmp_path: Path) -> None:
    glb = read_glb_nodes(result_dir / "grasp_01.glb")["object"]
    z_mid = float(glb.bounds[:, 2].mean())
    spec = {"name": "top", "halfspace": {"point": [0.0, 0.0, z_mid], "normal": [0.0, 0.0, 1.0]}}
    res = load_result_folder(_copy(result_dir, tmp_path / "r", region=spec))
    server = start_viser(0)
    try:
        scene = ResultScene.build(server, res)
        handle = server.scene.get_handle_by_name("/region")
        assert scene.has_region and handle is not None
        assert len(handle.faces) == len(res.region["faces"])
        # every region vertex lies on the upper half (lifted 0.3 mm off the surface at most)
        assert handle.vertices[:, 2].min() > glb.bounds[0, 2] - 1e-3
    finally:
        stop_viser(server)


# ------------------------------------------------------------------ server


def test_server_serves_viser_client_on_localhost(result_dir: Path) -> None:
    with ViewerServer(result_dir) as s:
        assert s.url == f"http://127.0.0.1:{s.port}/" and s.port > 0
        status, ctype, body = _get(s.url)
        assert status == 200 and ctype.startswith("text/html")
        assert b"<html" in body.lower() and b"__VISER_EMBED_DATA__" not in body  # live, not a recording
        assert s.shown == 1
        s.show(2)
        assert s.shown == 2 and "Grasp #2" in s.details.content
        assert set(s.buttons) == set(s.scene.ranks)
        s.toggles["hand"].value = False
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(s.url, timeout=2)  # closed: the port is released


def test_busy_port_is_an_option_error(result_dir: Path) -> None:
    with ViewerServer(result_dir) as s, pytest.raises(OptionError, match=f"cannot listen on 127.0.0.1:{s.port}"):
        ViewerServer(result_dir, port=s.port)


# ------------------------------------------------------------------ export


def test_export_is_one_file_with_the_grasps_on_its_timeline(result_dir: Path, tmp_path: Path) -> None:
    out = export_html(result_dir, tmp_path / "sub" / "grasps.html")
    text = out.read_text(encoding="utf-8")
    data = json.loads((result_dir / "grasps.json").read_text())
    n = len(data["grasps"])
    rec = _recording(text)
    assert rec["durationSeconds"] == pytest.approx(n * SECONDS_PER_GRASP)
    names = {m.get("name") for _, m in rec["messages"]}
    assert {"/object", "/hand", "/contacts", "/normals"} <= names
    assert {f"/hand/g{r:02d}" for r in range(1, n + 1)} <= names
    for k in range(n):  # grasp k+1 alone on screen from t = k * SECONDS_PER_GRASP
        vis = _visible_at(rec, k * SECONDS_PER_GRASP)
        assert [vis.get(f"/hand/g{r:02d}") for r in range(1, n + 1)] == [r == k + 1 for r in range(1, n + 1)], k
    # the ranked list panel lists every grasp with its Q
    panel = re.search(r'<div id="graspmatch-panel">.*?</div>', text, re.S).group(0)
    assert panel.count("<tr data-rank=") == n
    assert f"{data['grasps'][0]['quality']['Q']:.3g}" in panel
    # nothing the browser would fetch: no src/href to anything but data: URLs
    assert not re.search(r"""<(?:script|link|img)[^>]+(?:src|href)\s*=\s*["'](?!data:)""", text, re.I)
    assert 0.5e6 < out.stat().st_size < 20e6
    with pytest.raises(InputFileError, match="is a folder"):
        export_html(result_dir, tmp_path)


# ------------------------------------------------------------------ command line


def test_cli_export_and_errors(result_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "v.html"
    r = subprocess.run(
        [*CLI, "view", str(result_dir), "--export", str(out)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert out.is_file() and f"wrote {out}" in r.stdout
    assert "viser" not in r.stdout.splitlines()[0]  # viser's own banner is not printed
    r = subprocess.run([*CLI, "view", str(tmp_path / "nope")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "nope: no such folder" in r.stderr and "Traceback" not in r.stderr


def test_cli_serves_on_a_printed_free_port(result_dir: Path) -> None:
    proc = subprocess.Popen(
        [*CLI, "view", str(result_dir), "--no-browser"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        import threading

        first: list[str] = []  # the first line, read in a thread so that a silent CLI cannot hang the test
        reader = threading.Thread(target=lambda: first.append(proc.stdout.readline()), daemon=True)
        reader.start()
        reader.join(timeout=120)
        assert first, "the CLI printed nothing in 120 s"
        line = first[0]
        m = re.search(r"(http://127\.0\.0\.1:(\d+)/)", line)
        assert m, f"no URL printed: {line!r} {proc.stderr.read() if proc.poll() is not None else ''}"
        status, ctype, _ = _get(m.group(1))
        assert status == 200 and ctype.startswith("text/html")
    finally:
        proc.terminate()
        proc.wait(timeout=10)


# ------------------------------------------------------------------ the reach-and-grasp clip (issue 16's GLBs)


@pytest.fixture(scope="module")
def clip_dir(result_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The result folder with the clip added to grasp #1's GLB only."""
    d = _copy(result_dir, tmp_path_factory.mktemp("clip") / "r")
    (d / "grasp_01.glb").write_bytes(with_clip((d / "grasp_01.glb").read_bytes()))
    return d


def _turn_deg(A: np.ndarray, B: np.ndarray) -> float:
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def test_clip_is_sampled_and_skinned_like_the_glb(clip_dir: Path) -> None:
    from graspmatch.viewer._clip import read_clip

    assert read_clip(clip_dir / "grasp_02.glb") is None  # a skin, no animation
    clip = read_clip(clip_dir / "grasp_01.glb")
    assert clip is not None and clip.name == "reach_and_grasp"
    assert clip.duration == pytest.approx(CLIP_S)
    assert clip.joint_names[0] == "wrist" and len(clip.joint_names) == 22
    hand = read_glb_nodes(clip_dir / "grasp_01.glb")["hand"]
    # the end of the clip and the static pose are the final grasp, as read_glb_nodes skins it
    np.testing.assert_allclose(clip.vertices_at(None), hand.vertices, atol=1e-6)
    np.testing.assert_allclose(clip.vertices_at(CLIP_S), hand.vertices, atol=1e-5)
    np.testing.assert_allclose(clip.vertices_at(CLIP_S + 5.0), hand.vertices, atol=1e-5)  # clamped
    static = clip.joint_transforms(None)
    start, mid = clip.joint_transforms(0.0), clip.joint_transforms(CLIP_S / 2)
    # the wrist: translation linear, rotation spherical-linear (half the turn at half time)
    np.testing.assert_allclose(start[0, :3, 3], static[0, :3, 3] + OFFSET, atol=1e-6)
    np.testing.assert_allclose(mid[0, :3, 3], static[0, :3, 3] + OFFSET / 2, atol=1e-6)
    assert _turn_deg(start[0], static[0]) == pytest.approx(TURN_DEG, abs=1e-3)
    assert _turn_deg(mid[0], static[0]) == pytest.approx(TURN_DEG / 2, abs=1e-3)
    # the fingers ride on the wrist: the whole hand is the final hand moved rigidly
    T = start[0] @ np.linalg.inv(static[0])
    np.testing.assert_allclose(clip.vertices_at(0.0), hand.vertices @ T[:3, :3].T + T[:3, 3], atol=1e-6)


def test_served_clip_plays_pauses_and_scrubs(clip_dir: Path, result_dir: Path) -> None:
    import time

    def until(what: str, ok) -> None:  # the player thread catches up (no fixed sleeps: CI may be loaded)
        deadline = time.perf_counter() + 20
        while not ok():
            assert time.perf_counter() < deadline, what
            time.sleep(0.01)

    now = [0.0]  # the playback clock, stepped by the test
    with ViewerServer(clip_dir) as s:
        s.clock = lambda: now[0]
        assert set(s.scene.clips) == {1}
        bones = s.scene._grasp_nodes[1][0].bones
        clip = s.scene.clips[1]
        static = clip.joint_transforms(None)
        assert len(bones) == 22 and not hasattr(s.scene._grasp_nodes[2][0], "bones")
        assert s.clip_slider.max == pytest.approx(CLIP_S, abs=1e-4)
        assert s.clip_slider.value == pytest.approx(CLIP_S, abs=1e-4)  # the final grasp first
        np.testing.assert_allclose(bones[0].position, static[0, :3, 3], atol=1e-6)
        s.seek(0.0)
        np.testing.assert_allclose(bones[0].position, static[0, :3, 3] + OFFSET, atol=1e-6)
        s.clip_slider.value = CLIP_S / 2  # as a user's drag: scrubs, stays paused
        assert not s.playing
        np.testing.assert_allclose(bones[0].position, static[0, :3, 3] + OFFSET / 2, atol=1e-6)
        s.play()
        assert s.playing and s.play_button.label == "pause"
        now[0] += 0.2  # 0.2 s of playback from the middle
        until("the clip did not advance", lambda: s.clip_slider.value > CLIP_S / 2 + 0.1)
        s.pause()
        t = s.clip_slider.value
        assert t == pytest.approx(CLIP_S / 2 + 0.2, abs=1e-3)
        assert not s.playing and s.play_button.label == "play"
        np.testing.assert_allclose(bones[0].position, clip.joint_transforms(t)[0, :3, 3], atol=2e-3)
        now[0] += 5.0  # paused: time passing moves nothing
        time.sleep(0.05)
        assert s.clip_slider.value == pytest.approx(t, abs=1e-6)
        s.play()  # plays to the end and stops on the final grasp
        now[0] += CLIP_S
        until("the clip did not end", lambda: not s.playing)
        assert s.clip_slider.value == pytest.approx(CLIP_S, abs=1e-4)
        np.testing.assert_allclose(bones[0].position, static[0, :3, 3], atol=1e-6)
        assert s.play_button.label == "play"
        s.loop_box.value = True
        s.seek(CLIP_S - 0.1)
        s.play()
        now[0] += 0.4  # past the end: looped back to the start, still playing
        until("the clip did not loop", lambda: s.clip_slider.value < CLIP_S - 0.1)
        assert s.playing
        s.pause()
        s.show(2)  # grasp #2 has no clip: nothing to pose, no error
        s.show(1)
    with ViewerServer(result_dir) as s:
        assert s.scene.clips == {} and s.clip_slider is None and s.play_button is None


def test_export_records_the_clip_on_the_timeline(clip_dir: Path, tmp_path: Path) -> None:
    from graspmatch.viewer.export import timeline

    out = export_html(clip_dir, tmp_path / "clip.html")
    text = out.read_text(encoding="utf-8")
    n = len(json.loads((clip_dir / "grasps.json").read_text())["grasps"])
    rec = _recording(text)
    # grasp #1: its clip, then held; the others held only
    assert rec["durationSeconds"] == pytest.approx(CLIP_S + n * SECONDS_PER_GRASP)
    assert _visible_at(rec, CLIP_S + SECONDS_PER_GRASP + 0.01)["/hand/g02"]
    wrist = [
        (t, np.asarray(m["position"]))
        for t, m in rec["messages"]
        if m.get("type") == "SetBonePositionMessage" and m["name"] == "/hand/g01" and m["bone_index"] == 0
    ]
    from graspmatch.viewer._clip import PLAYBACK_FPS, read_clip

    clip = read_clip(clip_dir / "grasp_01.glb")
    static = clip.joint_transforms(None)[0, :3, 3]
    at0 = [p for t, p in wrist if t <= 1e-9][-1]
    np.testing.assert_allclose(at0, static + OFFSET, atol=1e-5)  # the page opens on the clip's start
    frames = [t for t, _ in wrist if 0 < t <= CLIP_S + 1e-6]
    assert len(frames) >= round(CLIP_S * PLAYBACK_FPS) and max(frames) == pytest.approx(CLIP_S, abs=1e-6)
    np.testing.assert_allclose([p for t, p in wrist][-1], static, atol=1e-5)  # ends on the final grasp
    # the panel: a clip button for grasp #1 only, the timeline its rows seek to
    panel = re.search(r'<div id="graspmatch-panel">.*?</div>', text, re.S).group(0)
    assert panel.count('class="clip"') == 1
    data = json.loads(
        re.search(r'<script type="application/json" id="graspmatch-timeline">(.*?)</script>', text).group(1)
    )
    assert [d["rank"] for d in data] == list(range(1, n + 1))
    assert data[0]["final"] == pytest.approx(CLIP_S) and data[1]["start"] == pytest.approx(CLIP_S + SECONDS_PER_GRASP)
    assert data[1]["final"] == data[1]["start"]
    res = load_result_folder(clip_dir)
    server = start_viser(0)
    try:
        segs = timeline(ResultScene.build(server, res))
    finally:
        stop_viser(server)
    assert [(s.start, s.final, s.end) for s in segs] == [(d["start"], d["final"], d["end"]) for d in data]


# ------------------------------------------------------------------ held / not held (synthesize --simulate)


def test_held_and_not_held_are_shown(result_dir: Path, tmp_path: Path) -> None:
    from graspmatch.viewer._scene import grasp_label
    from graspmatch.viewer.server import grasp_details, ranked_table

    d = simulated(result_dir, tmp_path / "sim")
    data = json.loads((d / "grasps.json").read_text())
    g1, g2, g3 = data["grasps"][:3] if len(data["grasps"]) > 2 else (*data["grasps"][:2], None)
    assert grasp_label(g1).endswith("held 6/6") and grasp_label(g2).endswith("not held 2/6")
    table = ranked_table(data)
    assert "held (dirs)" in table.splitlines()[0]
    assert "| held 6/6 |" in table and "| not held 2/6 |" in table
    det = grasp_details(g2)
    assert "not held under gravity (-z), held in 2 of 6 directions" in det
    assert "| -z | no | 200.0 mm | 45.0 deg |" in det and "| +z | yes | 1.0 mm | 1.0 deg |" in det
    if g3 is not None:
        assert grasp_label(g3).endswith("sim. error") and "not held (the simulation diverged" in grasp_details(g3)
    # without a simulation: no column, no caption
    plain = json.loads((result_dir / "grasps.json").read_text())
    assert "held" not in ranked_table(plain) and "held" not in grasp_label(plain["grasps"][0])
    with ViewerServer(d) as s:
        assert s.buttons[1].label.endswith("held 6/6") and s.buttons[2].label.endswith("not held 2/6")
        assert "held in 6 of 6 directions" in s.details.content
        s.show(2)
        assert "held in 2 of 6 directions" in s.details.content
    text = export_html(d, tmp_path / "sim.html").read_text(encoding="utf-8")
    panel = re.search(r'<div id="graspmatch-panel">.*?</div>', text, re.S).group(0)
    assert "held (dirs)" in panel and ">held 6/6<" in panel and ">not held 2/6<" in panel


def test_grasps_left_out_of_the_ranking_are_listed(result_dir: Path, tmp_path: Path) -> None:
    d = _copy(result_dir, tmp_path / "r")
    data = json.loads((d / "grasps.json").read_text())
    deep = {**data["grasps"][0], "rank": None, "max_penetration_m": 0.0123}
    deep.pop("glb", None)
    data["unranked"] = [deep]
    (d / "grasps.json").write_text(json.dumps(data))
    with ViewerServer(d) as s:
        assert s.unranked_md is not None
        text = s.unranked_md.content
        assert deep["pose"] in text and "12.3" in text  # pose and depth [mm]
        assert set(s.buttons) == {g["rank"] for g in data["grasps"]}  # not among the ranked buttons
    # an empty list shows no panel (whatever the fixture's own synthesis left out)
    data["unranked"] = []
    (d / "grasps.json").write_text(json.dumps(data))
    with ViewerServer(d) as s:
        assert s.unranked_md is None
