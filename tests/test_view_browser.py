"""``graspmatch view`` in a real browser: headless Chromium (Debian's package), WebGL by SwiftShader.

Serves a real synthesis result with a region (viser's client on 127.0.0.1), waits until the
canvas shows the hand and the object (pixel statistics of screenshots), clicks the second grasp's
button and checks the picture changed, toggles the region, the hand and the normals; then opens
the exported single HTML file from disk (file://) while every network request is refused, with a
reach-and-grasp clip on grasp #2 and simulated grasps: it renders, its timeline plays, a click on
a ranked-list row jumps to that grasp and pauses, and the row's clip button plays the clip.
Screenshots are saved under the test's tmp folder and their paths printed (``pytest -s`` shows
them).

Speed: two page loads in all (the served page and the export), a 960 x 600 view (SwiftShader
renders every pixel on the CPU), and screenshots only while something is awaited.

Skipped only when /usr/bin/chromium is absent (CI installs it: ``apt-get install -y chromium``).
"""

from __future__ import annotations

import copy
import io
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
if not CHROMIUM.exists():
    pytest.skip(
        "headless Chromium not installed at /usr/bin/chromium (apt-get install -y chromium)", allow_module_level=True
    )

from PIL import Image  # noqa: E402
from playwright.sync_api import Page, sync_playwright  # noqa: E402

from graspmatch.viewer import ViewerServer, export_html  # noqa: E402
from graspmatch.viewer.export import SECONDS_PER_GRASP, SEEK_MARGIN_S  # noqa: E402
from helpers import synthesis_folder  # noqa: E402
from viewer_helpers import simulated, with_clip  # noqa: E402

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

#: The page's background colour (viser's default), sRGB 0-255.
BACKGROUND = np.array([0xFF, 0xFF, 0xFF], dtype=float)

READY_S = 180.0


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
            str(profile),
            executable_path=str(CHROMIUM),
            headless=True,
            args=FLAGS,
            viewport={"width": 960, "height": 600},
        )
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


_LAST_PNG: dict[str, bytes] = {}


def _canvas(page: Page) -> np.ndarray:
    """Screenshot of the 3-D canvas; (h, w, 3) float 0-255.  Each one waits for a frame that
    SwiftShader renders on the CPU (seconds under load), so the tests take as few as they can."""
    box = page.locator("canvas").first.bounding_box()  # (an element screenshot waits for a still page)
    png = page.screenshot(clip=box)
    _LAST_PNG["png"] = png
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


def _keep(path: Path) -> None:
    """Save the last screenshot taken (no new one)."""
    path.write_bytes(_LAST_PNG["png"])
    print(f"screenshot: {path}")


def _open(ctx, url: str, shot: Path) -> tuple[Page, list[str], np.ndarray]:
    """Open ``url`` and wait until the canvas shows the hand and the object; the last screenshot."""
    page = ctx.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    t = time.perf_counter()
    page.goto(url)
    page.wait_for_selector("canvas", timeout=READY_S * 1000)
    while True:
        img = _canvas(page)
        s = _stats(img)
        # the object's own colour, or the region's green drawn over it, next to the hand
        if s["skin"] > 0.01 and s["object"] + _green(img) > 0.02:
            break
        assert time.perf_counter() - t < READY_S, f"nothing rendered after {READY_S} s: {s}; errors {errors}"
        time.sleep(0.5)
    _keep(shot)
    print(f"\n{url[:60]}: rendered in {time.perf_counter() - t:.2f} s")
    return page, errors, img


def _stats(img: np.ndarray) -> dict[str, float]:
    """Fractions of the canvas that are foreground, skin-coloured (hand) and blue-grey (object)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    fg = np.abs(img - BACKGROUND).max(axis=-1) > 20
    skin = fg & (r > 120) & (g > 0.65 * r) & (b > 0.5 * r) & (r - b > 30)  # not the red/orange markers
    obj = fg & (b - r > 6) & (np.abs(r - g) < 40)
    return {
        "foreground": float(fg.mean()),
        "skin": float(skin.mean()),
        "object": float(obj.mean()),
        "std": float(img.mean(axis=-1).std()),
    }


def _changed(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of pixels that differ by more than 30 (0-255) in some channel."""
    return float((np.abs(a - b).max(axis=-1) > 30).mean())


def _until_changed(page: Page, before: np.ndarray, what: str, min_changed: float = 0.01) -> np.ndarray:
    t = time.perf_counter()
    while True:
        img = _canvas(page)
        if _changed(before, img) > min_changed:
            return img
        assert time.perf_counter() - t < 60, f"{what} did not change the picture"
        time.sleep(0.3)


def _settled(page: Page, timeout: float = 60.0) -> np.ndarray:
    """Screenshots until two in a row show the same picture (a paused page has drawn its frame);
    the last one."""
    t = time.perf_counter()
    img = _canvas(page)
    while True:
        time.sleep(0.3)
        nxt = _canvas(page)
        if _changed(img, nxt) < 1e-4:
            return nxt
        assert time.perf_counter() - t < timeout, "the picture did not settle"
        img = nxt


def _green(img: np.ndarray) -> float:
    return float(((img[..., 1] - img[..., 0] > 40) & (img[..., 1] - img[..., 2] > 20)).mean())


def _until(page: Page, check, what: str, timeout: float = 60.0) -> np.ndarray:
    """Screenshots until ``check(img)`` holds; the last one."""
    t = time.perf_counter()
    while True:
        img = _canvas(page)
        if check(img):
            return img
        if time.perf_counter() - t >= timeout:
            failed = Path(tempfile.gettempdir()) / "graspmatch_view_failed.png"
            failed.write_bytes(_LAST_PNG["png"])
            raise AssertionError(f"{what} (last screenshot: {failed})")
        time.sleep(0.3)


def _hand_shown(page: Page, what: str, shown: np.ndarray | None = None, wait: float = 10.0) -> np.ndarray:
    """The canvas once it shows the hand (``shown``: a screenshot already taken).  The ranked list
    may cover the hand, wherever a grasp puts it: then the list is folded away to look, and opened
    again; the canvas with the list open."""
    skin = lambda im: _stats(im)["skin"] > 0.01  # noqa: E731
    if shown is not None and skin(shown):
        return shown
    try:
        return _until(page, skin, what, timeout=wait)
    except AssertionError:
        summary = page.locator("#graspmatch-panel summary")
        summary.click()
        _until(page, skin, what)
        summary.click()
        return _canvas(page)


def test_served_page_renders_switches_grasps_and_toggles(browser, region_dir: Path, shots: Path) -> None:
    with ViewerServer(region_dir) as server:
        page, errors, first = _open(browser, server.url, shots / "served_grasp1.png")
        s1 = _stats(first)
        print("grasp 1:", s1, "region pixels:", _green(first))
        # Not blank: the object and the hand both fill a good part of the view; the region is drawn.
        assert s1["foreground"] > 0.08 and s1["std"] > 8
        assert _green(first) > 0.01, "the region is not drawn"
        data = json.loads((region_dir / "grasps.json").read_text())
        assert page.get_by_role("button", name="#2 ").count() == 1
        assert page.get_by_text(data["grasps"][0]["pose"]).count() >= 1  # the ranked table

        page.get_by_role("button", name="#2 ").click()
        second = _until_changed(page, first, "clicking the second grasp")
        _keep(shots / "served_grasp2.png")
        s2 = _stats(second)
        print("grasp 2:", s2, "changed:", _changed(first, second))
        assert server.shown == 2
        assert s2["skin"] > 0.01 and s2["object"] + _green(second) > 0.02

        green = _green(second)
        page.get_by_text("region", exact=True).click()
        no_region = _until(page, lambda im: _green(im) < 0.1 * green, "hiding the region left it on screen")
        _keep(shots / "served_region_off.png")
        page.get_by_text("hand", exact=True).click()
        no_hand = _until(
            page, lambda im: _stats(im)["skin"] < 0.2 * _stats(no_region)["skin"], "hiding the hand left it on screen"
        )
        _keep(shots / "served_grasp2_no_hand.png")
        page.get_by_text("normals", exact=True).click()
        _until_changed(page, no_hand, "the normals toggle", min_changed=0.0005)
        assert not errors, f"page errors: {errors}"
        page.close()
    assert not browser.outside_requests, f"the page asked the network for {browser.outside_requests}"


def test_exported_file_opens_from_disk_and_its_rows_seek(
    browser, result_dir: Path, shots: Path, tmp_path: Path
) -> None:
    d = simulated(result_dir, tmp_path / "sim")
    (d / "grasp_02.glb").write_bytes(with_clip((d / "grasp_02.glb").read_bytes()))
    t_start = time.perf_counter()
    html = export_html(d, tmp_path / "grasps.html")
    print(f"export written in {time.perf_counter() - t_start:.1f} s")
    print(f"exported {html} ({html.stat().st_size / 1e6:.2f} MB)")
    n = len(json.loads((d / "grasps.json").read_text())["grasps"])
    page, errors, first = _open(browser, html.resolve().as_uri(), shots / "export_grasp1.png")
    s = _stats(first)
    print("export grasp 1:", s)
    assert s["skin"] > 0.01 and s["object"] > 0.02
    rows = page.locator("#graspmatch-panel tr[data-rank]")
    assert rows.count() == n
    assert "held 6/6" in rows.nth(0).inner_text() and "not held 2/6" in rows.nth(1).inner_text()
    gm = "window.graspmatchViewer"
    tl = page.evaluate(f"{gm}.timeline")
    assert [r["rank"] for r in tl] == list(range(1, n + 1))
    # the page plays its timeline by itself
    t0, t = page.evaluate(f"{gm}.time()"), time.perf_counter()
    while page.evaluate(f"{gm}.time()") == t0:  # a loaded machine may take a while for its first frames
        assert time.perf_counter() - t < 30, "the timeline did not play by itself"
        time.sleep(0.1)
    assert page.evaluate(f"{gm}.playing()")
    # a row click: that grasp's final pose, paused, the row marked
    rows.nth(0).click()
    t = time.perf_counter()
    while page.evaluate(f"{gm}.playing()"):
        assert time.perf_counter() - t < 30, "a row click did not pause the timeline"
        time.sleep(0.1)
    assert page.evaluate(f"{gm}.time()") == pytest.approx(tl[0]["final"] + SEEK_MARGIN_S, abs=0.06)
    print(f"[{time.perf_counter() - t_start:5.1f} s] g1")
    g1 = _hand_shown(page, "grasp 1 not on screen after its row's click")
    rows.nth(1).click()
    print(f"[{time.perf_counter() - t_start:5.1f} s] second")
    second = _until_changed(page, g1, "clicking the second row")
    _keep(shots / "export_row2.png")
    assert not page.evaluate(f"{gm}.playing()")
    assert page.evaluate(f"{gm}.time()") == pytest.approx(tl[1]["final"] + SEEK_MARGIN_S, abs=0.06)
    t = time.perf_counter()  # the panel marks the current row on its own timer (200 ms)
    while page.locator("#graspmatch-panel tr.current").get_attribute("data-rank") != "2":
        assert time.perf_counter() - t < 30, "the second row was not marked current"
        time.sleep(0.1)
    _hand_shown(page, "grasp 2 not on screen after its row's click", shown=second)
    assert rows.nth(0).is_visible()
    rows.nth(0).click()
    print(f"[{time.perf_counter() - t_start:5.1f} s] back")
    _until_changed(page, second, "clicking the first row")
    # grasp 1 again (the panel's row marks may change the picture before the 3-D view does)
    _until(page, lambda im: _changed(g1, im) < 0.5 * _changed(g1, second), "grasp 1 not back on screen")
    assert page.evaluate(f"{gm}.time()") == pytest.approx(tl[0]["final"] + SEEK_MARGIN_S, abs=0.06)  # stays
    # the clip button of grasp 2 plays its clip from the start: the hand comes in from outside
    rows.nth(1).locator("button.clip").click()
    t = time.perf_counter()
    while not page.evaluate(f"{gm}.playing()"):
        assert time.perf_counter() - t < 30, "the clip button did not start playback"
        time.sleep(0.1)
    now = page.evaluate(f"{gm}.time()")
    assert tl[1]["start"] - 0.05 <= now < tl[1]["start"] + SECONDS_PER_GRASP + 2, now
    print(f"[{time.perf_counter() - t_start:5.1f} s] mid")
    # a frame inside the clip against the grasp's final pose, each paused there by a seek and
    # settled, with the list folded away (it may cover the hand wherever a grasp puts it; a frame
    # caught while the clip played was once, on a loaded machine, the final pose at a clip time)
    summary = page.locator("#graspmatch-panel summary")
    summary.click()
    page.evaluate(f"{gm}.seek({tl[1]['final'] + SEEK_MARGIN_S})")
    final2 = _settled(page)
    assert _stats(final2)["skin"] > 0.01, "grasp 2 not on screen with the list folded"
    mid_t = tl[1]["start"] + 0.5 * (tl[1]["final"] - tl[1]["start"])
    page.evaluate(f"{gm}.seek({mid_t})")
    assert page.evaluate(f"{gm}.time()") == pytest.approx(mid_t, abs=0.06)
    assert not page.evaluate(f"{gm}.playing()")
    mid = _settled(page)
    _keep(shots / "export_clip.png")
    assert _changed(final2, mid) > 0.005  # inside the clip: not the final pose
    summary.click()
    assert not errors, f"page errors: {errors}"
    requested = page.evaluate("performance.getEntriesByType('resource').map(e => e.name)")
    assert all(u.startswith(("data:", "file:", "blob:")) for u in requested), requested
    page.close()
    assert not browser.outside_requests, f"the page asked the network for {browser.outside_requests}"
