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
from graspmatch.viewer import ThreeNotFoundError, ViewerServer, export_html, find_three, load_result_folder
from graspmatch.viewer._three import PAGE_IMPORTS, inline_import_map, module_sources, specifier_path
from helpers import synthesis_folder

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


def _import_map(page: str) -> dict[str, str]:
    m = re.search(r'<script type="importmap">\s*(.*?)\s*</script>', page, re.S)
    assert m, "no import map in the page"
    return json.loads(m.group(1))["imports"]


def _get(url: str) -> tuple[int, str, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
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


# ------------------------------------------------------------------ three.js


def test_find_three_reports_how_to_install(tmp_path: Path) -> None:
    three = find_three()
    assert re.fullmatch(r"\d+\.\d+\.\d+", three.version)
    assert "MIT" in three.license_text()
    with pytest.raises(ThreeNotFoundError, match="npm ci --prefix"):
        find_three(tmp_path)


def test_inlined_modules_form_a_closed_graph() -> None:
    """Every import in every inlined module names a module of the import map (no relative or URL imports)."""
    sources = module_sources(find_three())
    assert set(PAGE_IMPORTS) <= set(sources)
    assert "three/build/three.core.js" in sources
    spec_re = re.compile(r"""(?:^|[;}\n])\s*(?:import|export)\b[^'"();]*?\bfrom\s*['"]([^'"]+)['"]""")
    seen = set()
    for name, text in sources.items():
        for spec in spec_re.findall(text):
            seen.add(spec)
            assert spec in sources, f"{name} imports {spec!r}, which the import map lacks"
    assert {"three", "three/build/three.core.js"} <= seen
    assert specifier_path("three/addons/loaders/GLTFLoader.js") == "examples/jsm/loaders/GLTFLoader.js"
    urls = inline_import_map(find_three())
    assert all(u.startswith("data:text/javascript;base64,") for u in urls.values())
    core = base64.b64decode(urls["three/build/three.core.js"].split(",", 1)[1])
    assert core == (find_three().root / "build/three.core.js").read_bytes()


# ------------------------------------------------------------------ server


def test_server_serves_the_folder_files_and_nothing_else(result_dir: Path) -> None:
    with ViewerServer(result_dir) as s:
        assert s.url == f"http://127.0.0.1:{s.port}/" and s.port > 0
        status, ctype, body = _get(s.url)
        assert status == 200 and ctype.startswith("text/html")
        page = body.decode()
        imports = _import_map(page)
        assert imports == {"three": "/_three/build/three.module.js", "three/addons/": "/_three/examples/jsm/"}
        assert "window.__GRASPMATCH_EMBED__ = null;" in page
        for name in ("grasps.json", "grasp_01.glb"):
            status, ctype, body = _get(s.url + name)
            assert status == 200 and body == (result_dir / name).read_bytes(), name
        assert _get(s.url + "grasp_01.glb")[1] == "model/gltf-binary"
        assert _get(s.url + "_viewer/region.json")[2] == b"null"
        status, ctype, body = _get(s.url + "_three/examples/jsm/loaders/GLTFLoader.js")
        assert status == 200 and ctype.startswith("text/javascript") and b"class GLTFLoader" in body
        for bad in ("object.ply", "_three/package.json", "_three/../package.json",
                    "_three/%2e%2e/%2e%2e/%2e%2e/pyproject.toml", "_three/../../static/viewer.js",
                    "_three/..%2f..%2fstatic%2fviewer.js", "%2e%2e/grasps.json", "nothing.glb"):
            assert _get(s.url + bad)[0] == 404, bad
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(s.url, timeout=2)  # closed: the port is released


def test_busy_port_is_an_option_error(result_dir: Path) -> None:
    with ViewerServer(result_dir) as s, pytest.raises(OptionError, match=f"cannot listen on 127.0.0.1:{s.port}"):
        ViewerServer(result_dir, port=s.port)


# ------------------------------------------------------------------ export


def test_export_is_one_file_with_the_folder_bytes_and_three_inlined(result_dir: Path, tmp_path: Path) -> None:
    out = export_html(result_dir, tmp_path / "sub" / "grasps.html")
    text = out.read_text(encoding="utf-8")
    imports = _import_map(text)
    assert set(PAGE_IMPORTS) <= set(imports)
    assert all(u.startswith("data:text/javascript;base64,") for u in imports.values())
    embed = json.loads(re.search(r"window.__GRASPMATCH_EMBED__ = (.*?);\n", text).group(1).replace("<\\/", "</"))
    res = load_result_folder(result_dir)
    assert set(embed["files"]) == {*res.files, "_viewer/region.json"}
    for name in res.files:
        assert base64.b64decode(embed["files"][name]) == (result_dir / name).read_bytes(), name
    # Nothing the browser would fetch: no src/href to anything but data: URLs, no fetch of a URL.
    assert not re.search(r"""(?:src|href)\s*=\s*["']?(?!data:)[a-z]+:""", text, re.I)
    assert not re.search(r"""<(?:script|link|img)[^>]+(?:src|href)\s*=\s*["'](?!data:)""", text, re.I)
    assert text.count("<script") == 3  # import map, embed data, page module
    assert "three.js authors" in text  # three's MIT licence travels with its code
    assert 1.0e6 < out.stat().st_size < 20e6
    with pytest.raises(InputFileError, match="is a folder"):
        export_html(result_dir, tmp_path)


# ------------------------------------------------------------------ command line


def test_cli_export_and_errors(result_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "v.html"
    r = subprocess.run([*CLI, "view", str(result_dir), "--export", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert out.is_file() and f"wrote {out}" in r.stdout
    r = subprocess.run([*CLI, "view", str(tmp_path / "nope")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "nope: no such folder" in r.stderr and "Traceback" not in r.stderr


def test_cli_serves_on_a_printed_free_port(result_dir: Path) -> None:
    proc = subprocess.Popen([*CLI, "view", str(result_dir), "--no-browser"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        m = re.search(r"(http://127\.0\.0\.1:(\d+)/)", line)
        assert m, f"no URL printed: {line!r} {proc.stderr.read() if proc.poll() is not None else ''}"
        status, _, body = _get(m.group(1))
        assert status == 200 and b"<canvas id=\"view\"" in body
        assert _get(m.group(1) + "grasps.json")[2] == (result_dir / "grasps.json").read_bytes()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
