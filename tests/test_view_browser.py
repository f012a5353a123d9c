"""``graspmatch view`` in a real browser: headless Chromium (Debian's package), WebGL by SwiftShader.

Serves a real synthesis result, waits until the page says it has rendered, checks the canvas
shows the hand and the object (pixel statistics of screenshots), clicks the second grasp and
checks the picture changed, toggles normals and the region, and opens the exported single HTML
file from disk (file://) while every network request is refused.  Screenshots are saved under
the test's tmp folder and their paths printed (``pytest -s`` shows them).

Skipped only when /usr/bin/chromium is absent (CI installs it: ``apt-get install -y chromium``).
"""

from __future__ import annotations

import copy
import io
import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
if not CHROMIUM.exists():
    pytest.skip("headless Chromium not installed at /usr/bin/chromium (apt-get install -y chromium)",
                allow_module_level=True)

from PIL import Image  # noqa: E402
from playwright.sync_api import Page, sync_playwright  # noqa: E402

from graspmatch.viewer import ViewerServer, export_html  # noqa: E402
from helpers import synthesis_folder  # noqa: E402

FLAGS = ["--headless", "--no-sandbox", "--enable-unsafe-swiftshader", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]

#: The page's background colour (viewer.js BACKGROUND), sRGB 0-255.
BACKGROUND = np.array([0xEE, 0xF0, 0xF3], dtype=float)

READY_MS = 30_000


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real ``synthesize --out`` folder with at least two ranked grasps."""
    return synthesis_folder(tmp_path_factory.mktemp("view_browser") / "result")


@pytest.fixture(scope="module")
def region_dir(result_dir: Path) -> Path:
    """The same result, with a region (the upper half of the object) recorded in grasps.json."""
    d = result_dir.parent / "with_region"
    shutil.copytree(result_dir, d)
    data = json.loads((d / "grasps.json").read_text())
    from graspmatch.objects import load_object

    up = data["object"]["up"]
    axis = np.zeros(3)
    axis["xyz".index(up[1])] = 1.0 if up[0] == "+" else -1.0
    mid = load_object(d / "object.ply", units="m", up=up).mesh.bounds.mean(axis=0)
    data["object"] = copy.deepcopy(data["object"])
    data["object"]["region"] = {"name": "upper half", "halfspace": {"point": mid.tolist(), "normal": axis.tolist()}}
    (d / "grasps.json").write_text(json.dumps(data))
    return d


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory):
    """A Chromium context with a fresh profile; every request off this machine is refused and recorded."""
    profile = tmp_path_factory.mktemp("chromium_profile")
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(profile), executable_path=str(CHROMIUM), headless=True, args=FLAGS,
            viewport={"width": 1280, "height": 800})
        ctx.outside_requests = []  # type: ignore[attr-defined]

        def gate(route) -> None:
            url = route.request.url
            if url.startswith(("http://127.0.0.1:", "file://", "data:", "blob:")):
                route.continue_()
            else:
                ctx.outside_requests.append(url)  # type: ignore[attr-defined]
                route.abort()

        ctx.route("**/*", gate)
        yield ctx
        ctx.close()


@pytest.fixture(scope="module")
def shots(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("view_screenshots")


def _open(ctx, url: str) -> tuple[Page, list[str]]:
    page = ctx.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    t = time.perf_counter()
    page.goto(url)
    page.wait_for_function("window.__graspmatchReady === true || !!window.__graspmatchError", timeout=READY_MS)
    err = page.evaluate("window.__graspmatchError || null")
    assert err is None, f"the page reported an error: {err}"
    print(f"\n{url[:60]}: rendered in {time.perf_counter() - t:.2f} s")
    return page, errors


def _canvas(page: Page, path: Path) -> np.ndarray:
    """Screenshot of the 3-D canvas, saved to ``path``; (h, w, 3) float 0-255."""
    png = page.locator("#view").screenshot()
    path.write_bytes(png)
    print(f"screenshot: {path}")
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


def _stats(img: np.ndarray) -> dict[str, float]:
    """Fractions of the canvas that are foreground, skin-coloured (hand) and blue-grey (object)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    fg = np.abs(img - BACKGROUND).max(axis=-1) > 20
    skin = fg & (r > 120) & (g > 0.65 * r) & (b > 0.5 * r) & (r - b > 30)  # not the red/orange markers
    obj = fg & (b - r > 6) & (np.abs(r - g) < 40)
    return {"foreground": float(fg.mean()), "skin": float(skin.mean()), "object": float(obj.mean()),
            "std": float(img.mean(axis=-1).std())}


def _changed(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of pixels that differ by more than 30 (0-255) in some channel."""
    return float((np.abs(a - b).max(axis=-1) > 30).mean())


def _show(page: Page, rank: int) -> None:
    page.click(f'#grasps tr[data-rank="{rank}"]')
    page.wait_for_function(f"document.body.dataset.shown === '{rank}'", timeout=READY_MS)


def _toggle(page: Page, box: str) -> None:
    page.click(f"#{box}")
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def test_served_page_renders_and_switches_grasps(browser, result_dir: Path, shots: Path) -> None:
    with ViewerServer(result_dir) as server:
        page, errors = _open(browser, server.url)
        first = _canvas(page, shots / "served_grasp1.png")
        s1 = _stats(first)
        print("grasp 1:", s1)
        # Not blank: the object and the hand both fill a good part of the view.
        assert s1["foreground"] > 0.08 and s1["std"] > 8
        assert s1["skin"] > 0.02, "no hand-coloured pixels on the canvas"
        assert s1["object"] > 0.02, "no object-coloured pixels on the canvas"
        n_ranked = len(json.loads((result_dir / "grasps.json").read_text())["grasps"])
        assert page.locator("#grasps tbody tr").count() == n_ranked
        assert "selected" in (page.locator('#grasps tr[data-rank="1"]').get_attribute("class") or "")

        _show(page, 2)
        second = _canvas(page, shots / "served_grasp2.png")
        s2 = _stats(second)
        print("grasp 2:", s2, "changed:", _changed(first, second))
        assert s2["skin"] > 0.02 and s2["object"] > 0.02
        assert _changed(first, second) > 0.01, "clicking the second grasp did not change the picture"
        assert "#2" in page.locator("#details h2").inner_text()

        _toggle(page, "toggle-normals")
        normals = _canvas(page, shots / "served_grasp2_normals.png")
        assert _changed(second, normals) > 0.0005, "the normals toggle changed nothing"
        _toggle(page, "toggle-hand")
        no_hand = _canvas(page, shots / "served_grasp2_no_hand.png")
        assert _stats(no_hand)["skin"] < 0.2 * s2["skin"], "hiding the hand left the hand on screen"
        assert not errors, f"console errors: {errors}"
        page.close()
    assert not browser.outside_requests, f"the page asked the network for {browser.outside_requests}"


def test_region_toggle(browser, region_dir: Path, shots: Path) -> None:
    with ViewerServer(region_dir) as server:
        page, errors = _open(browser, server.url)
        assert "upper half" in page.locator("#region-label").inner_text()
        on = _canvas(page, shots / "region_on.png")
        green = lambda img: float(((img[..., 1] - img[..., 0] > 40) & (img[..., 1] - img[..., 2] > 20)).mean())  # noqa: E731
        print("region pixels:", green(on))
        assert green(on) > 0.01, "the region is not drawn"
        _toggle(page, "toggle-region")
        off = _canvas(page, shots / "region_off.png")
        assert green(off) < 0.1 * green(on)
        assert not errors, f"console errors: {errors}"
        page.close()


def test_exported_file_opens_from_disk(browser, result_dir: Path, shots: Path, tmp_path: Path) -> None:
    html = export_html(result_dir, tmp_path / "grasps.html")
    print(f"exported {html} ({html.stat().st_size / 1e6:.2f} MB)")
    page, errors = _open(browser, html.resolve().as_uri())
    first = _canvas(page, shots / "export_grasp1.png")
    s = _stats(first)
    print("export grasp 1:", s)
    assert s["skin"] > 0.02 and s["object"] > 0.02
    _show(page, 2)
    second = _canvas(page, shots / "export_grasp2.png")
    assert _changed(first, second) > 0.01
    assert not errors, f"console errors: {errors}"
    requested = page.evaluate("performance.getEntriesByType('resource').map(e => e.name)")
    assert all(u.startswith(("data:", "file:", "blob:")) for u in requested), requested
    page.close()
    assert not browser.outside_requests, f"the page asked the network for {browser.outside_requests}"
