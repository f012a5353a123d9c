"""Figures of the experiments report: heatmaps in the paper's style, grasp renders, montages.

Heatmaps (Fig. 17-20 style) are grey: darker is closer.  Each row (a query object) is shaded by
each pose's score relative to the row's best (black: the best; white: :data:`WHITE_RATIO` times
the best or worse, log scale between), because each object chooses among the poses; the raw
scores are in the CSV files beside the figure.  Cells of the row's own pose (the diagonal for
database objects, the matching kind for real objects) are outlined in red, and a small dot marks
the row's best pose.  Matplotlib draws with its Agg backend (no display needed).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from graspmatch.experiments.matrices import MatchMatrix

#: Colour of the own-pose outline and the best-pose dot.
OWN_COLOR = "#d62728"
BEST_COLOR = "#1f77b4"
#: A pose scoring this many times the row's best score (or more) is drawn white.
WHITE_RATIO = 10.0


def _pyplot():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def pose_tick_labels(cols: Sequence[str]) -> list[str]:
    """``"1 Softball"``-style labels (paper number and name) for pose columns."""
    from graspmatch.database.shapes import SHAPES

    out = []
    for c in cols:
        s = SHAPES.get(c)
        out.append(f"{s.index} {s.label}" if s is not None and s.index else c)
    return out


def heatmap(
    M: MatchMatrix,
    key: str,
    path: str | Path,
    title: str,
    *,
    row_labels: Sequence[str] | None = None,
    dpi: int = 110,
) -> Path:
    """A grey heatmap of ``M`` (``key`` "E" or "Ew"), each row shaded relative to its best pose.

    Returns:
        The PNG path written.
    """
    plt = _pyplot()
    V = M.row_shade(key, WHITE_RATIO)
    n, m = V.shape
    w = 1.6 + 0.42 * m
    h = 1.5 + 0.36 * n + (1.6 if n < 6 else 0.9)
    fig, ax = plt.subplots(figsize=(w, h), dpi=dpi)
    im = ax.imshow(V, cmap="gray", vmin=0.0, vmax=1.0, aspect="equal", interpolation="nearest")
    ax.set_xticks(range(m), pose_tick_labels(M.cols), rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(n), list(row_labels or M.rows), fontsize=8)
    ax.set_xlabel("hand pose (database grasp)", fontsize=9)
    ax.set_ylabel("query object", fontsize=9)
    raw = M.values(key)
    for r in range(n):
        for p in M.own[r]:
            if p in M.cols:
                c = M.cols.index(p)
                ax.add_patch(plt.Rectangle((c - 0.5, r - 0.5), 1, 1, fill=False, ec=OWN_COLOR, lw=1.6))
        c_best = int(np.argmin(raw[r]))
        ax.plot([c_best], [r], "o", ms=3.2, color=BEST_COLOR)
    ax.set_title(title, fontsize=10)
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    divider = make_axes_locatable(ax)
    wide = n < 6  # a short matrix gets its colour bar below the pose names
    if wide:
        cax = divider.append_axes("bottom", size=0.14, pad=1.45)
    else:
        cax = divider.append_axes("right", size=0.18, pad=0.15)
    cb = fig.colorbar(im, cax=cax, orientation="horizontal" if wide else "vertical")
    ratios = [r for r in (1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 20.0) if r <= WHITE_RATIO]
    cb.set_ticks([np.log(r) / np.log(WHITE_RATIO) for r in ratios], labels=[f"{r:g}" for r in ratios])
    cb.set_label(f"score / the row's best score (white: {WHITE_RATIO:g}x or more)", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)
    return path


def render_grasp(
    result: Any, g: dict[str, Any], path: str | Path, caption: str, size: tuple[int, int] = (480, 360),
    R_world_object: np.ndarray | None = None,
) -> Path:
    """A shaded PNG of grasp ``g`` of a :class:`~graspmatch.pipeline.SynthesisResult`."""
    from graspmatch.hand.geometry import posed_meshes
    from graspmatch.render import render_grasp_png

    hand = result.hand
    q = hand.angles_from_dict(g["joint_angles"])
    T = np.asarray(g["T_object_hand"])
    P = np.array([c["position"] for c in g["contacts"] if c["achieved"]]).reshape(-1, 3)
    up = np.eye(3) if R_world_object is None else R_world_object
    return render_grasp_png(path, result.mesh, posed_meshes(hand, q, T), P, caption, up_world=up, size=size)


def render_backend() -> tuple[bool, str]:
    """:func:`graspmatch.render.backend_available`, asked in a forked child where this process
    can fork, so that this process makes no OpenGL context: a process holding one cannot fork
    workers that render (Mesa's llvmpipe hangs in them), and :class:`FigureQueue` draws in forked
    workers."""
    from graspmatch._parallel import forkable, forked_pool
    from graspmatch.render import backend_available

    if not forkable():
        return backend_available()
    with forked_pool(1) as pool:
        ok, why = pool.apply(backend_available)
    return bool(ok), str(why)


_QUEUE: FigureQueue | None = None  # what the forked drawing workers read (inherited, not pickled)


def _draw_render(i: int) -> str:
    assert _QUEUE is not None
    return str(_QUEUE._draw(i))


class FigureQueue:
    """The grasp renders and montages of a report, drawn together at the end (:meth:`draw`).

    Each render takes 0.5-1 s of one core in a software OpenGL (llvmpipe), most of it choosing
    the view; the experiments make about 45 of them between their syntheses.  Queued, they are
    drawn by ``jobs`` forked processes at once, then the montages in this process, in the order
    asked: the files are the same as drawn one by one.  :meth:`grasp` and :meth:`montage` return
    the path the file will have.  The queue keeps the results it renders until :meth:`draw`.
    Where this process already holds an OpenGL context (:func:`graspmatch.render.context_made`)
    it draws in this process: forked workers could not (:func:`render_backend`).
    """

    def __init__(self) -> None:
        self._renders: list[tuple[Any, dict[str, Any], Path, str, tuple[int, int], np.ndarray | None]] = []
        self._montages: list[tuple[list[Path], Path, int, str]] = []

    def grasp(
        self, result: Any, g: dict[str, Any], path: str | Path, caption: str, size: tuple[int, int] = (480, 360),
        R_world_object: np.ndarray | None = None,
    ) -> Path:
        """Queue :func:`render_grasp`; returns ``path``."""
        self._renders.append((result, g, Path(path), caption, size, R_world_object))
        return Path(path)

    def montage(self, images: Sequence[str | Path], path: str | Path, columns: int = 4, title: str = "") -> Path:
        """Queue :func:`montage` (drawn after every render); returns ``path``."""
        if not images:
            raise ValueError("montage needs at least one image")
        self._montages.append(([Path(x) for x in images], Path(path), columns, title))
        return Path(path)

    def _draw(self, i: int) -> Path:
        result, g, path, caption, size, R = self._renders[i]
        return render_grasp(result, g, path, caption, size, R_world_object=R)

    def draw(self, jobs: int | None = None) -> list[Path]:
        """Draw everything queued (renders in ``jobs`` forked processes, default every core;
        in this process where it cannot fork) and empty the queue; returns the files written."""
        global _QUEUE
        from graspmatch._parallel import forkable, forked_pool, resolve_jobs
        from graspmatch.render import context_made

        n = min(resolve_jobs(jobs), len(self._renders))
        if n > 1 and forkable() and not context_made():
            _QUEUE = self
            try:
                with forked_pool(n) as pool:
                    written = [Path(x) for x in pool.map(_draw_render, range(len(self._renders)), chunksize=1)]
            finally:
                _QUEUE = None
        else:
            written = [self._draw(i) for i in range(len(self._renders))]
        written += [montage(*m) for m in self._montages]
        self._renders, self._montages = [], []
        return written


def montage(images: Sequence[str | Path], path: str | Path, columns: int = 4, title: str = "") -> Path:
    """Tile PNGs (same size) into one image, left to right then top to bottom, with a title."""
    ims = [Image.open(p).convert("RGB") for p in images]
    if not ims:
        raise ValueError("montage needs at least one image")
    w, h = ims[0].size
    cols = min(columns, len(ims))
    rows = (len(ims) + cols - 1) // cols
    top = 30 if title else 0
    sheet = Image.new("RGB", (cols * w, rows * h + top), (255, 255, 255))
    for i, im in enumerate(ims):
        sheet.paste(im.resize((w, h)), ((i % cols) * w, top + (i // cols) * h))
    if title:
        draw = ImageDraw.Draw(sheet)
        try:
            font = ImageFont.load_default(size=16)
        except TypeError:  # Pillow < 10.1
            font = ImageFont.load_default()
        draw.text((8, 6), title, fill=(20, 20, 20), font=font)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path, format="PNG")
    return path
