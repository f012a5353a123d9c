"""``graspmatch view DIR --export FILE.html``: the viewer as one self-contained HTML file.

The file is viser's built client (``viser/client/build/index.html``, one file in the viser wheel)
with the scene recorded into it (viser's scene serializer, ``window.__VISER_EMBED_DATA__``), plus a
panel of our own listing the ranked grasps.  It opens from disk (``file://``) with no server and
requests nothing from the network.

A static page has no Python behind it, so the grasps are laid out on the page's timeline: grasp
#k is on screen from t = (k - 1) x :data:`SECONDS_PER_GRASP`; the playback bar plays, pauses
(space) and scrubs through them.  The hand, contact, normal, label and region layers are shown or
hidden in viser's scene tree panel (the layer nodes ``/hand``, ``/contacts``, ...).
"""

from __future__ import annotations

import html
import os
from pathlib import Path

from graspmatch.errors import InputFileError
from graspmatch.viewer._folder import ResultFolder, load_result_folder
from graspmatch.viewer._scene import ResultScene, _fmt

#: Time each grasp is on screen in the exported page's timeline [s].
SECONDS_PER_GRASP = 3.0

_PANEL_STYLE = """
#graspmatch-panel { position: fixed; left: 12px; bottom: 64px; z-index: 10; max-width: 42em; max-height: 45vh;
  overflow: auto; background: rgba(255,255,255,0.93); border-radius: 6px; padding: 6px 10px;
  font: 12px system-ui, sans-serif; color: #222; box-shadow: 0 1px 4px rgba(0,0,0,0.25); }
#graspmatch-panel table { border-collapse: collapse; }
#graspmatch-panel td, #graspmatch-panel th { padding: 1px 6px; text-align: right; white-space: nowrap; }
#graspmatch-panel td.l, #graspmatch-panel th.l { text-align: left; }
#graspmatch-panel summary { font-weight: 600; cursor: pointer; }
"""


def panel_html(folder: ResultFolder, seconds_per_grasp: float = SECONDS_PER_GRASP) -> str:
    """The exported page's ranked-list panel (our own HTML, no script)."""
    e = html.escape
    data = folder.data
    rows = []
    for i, g in enumerate(data["grasps"]):
        q = g.get("quality") or {}
        alphas = " · ".join(_fmt(a) for a in q.get("alphas") or [])
        rows.append(
            f'<tr data-rank="{e(str(g["rank"]))}"><td>{e(str(g["rank"]))}</td>'
            f'<td class="l">{e(str(g["pose"]))}</td><td>{e(_fmt(q.get("Q")))}</td>'
            f'<td class="l">{e(alphas)}</td>'
            f"<td>{e(str(g.get('contacts_achieved')))}/{e(str(g.get('contacts_desired')))}</td>"
            f"<td>{i * seconds_per_grasp:g} s</td></tr>"
        )
    n_rej = len(data.get("rejected") or [])
    multi = len(data["grasps"]) > 1
    how = (
        f"Each grasp is shown for {seconds_per_grasp:g} s on the timeline below: pause (space) and drag "
        "the slider to pick one. "
        if multi
        else ""
    )
    return (
        f'<style>{_PANEL_STYLE}</style><div id="graspmatch-panel"><details open><summary>'
        f"{e(folder.name)}: {len(data['grasps'])} ranked grasp(s)</summary>"
        '<table><thead><tr><th>#</th><th class="l">pose</th><th>Q</th><th class="l">α per task wrench</th>'
        f"<th>contacts</th><th>at</th></tr></thead><tbody>{''.join(rows)}</tbody></table>"
        f"<p>{how}The scene tree (the button at the {'right end of the playback bar' if multi else 'top right'}) "
        "shows or hides the hand, contacts, "
        f"normals, labels and region. {n_rej} grasp(s) screened out with Q = 0 (see grasps.json).</p>"
        "</details></div>"
    )


def export_html(
    folder: str | Path | ResultFolder, out: str | Path, seconds_per_grasp: float = SECONDS_PER_GRASP
) -> Path:
    """Write the self-contained viewer page for ``folder`` to ``out``.

    Args:
        folder: a ``synthesize --out`` folder (or a loaded :class:`ResultFolder`).
        out: the HTML file to write; parent folders are created.
        seconds_per_grasp: time each grasp is on screen in the page's timeline [s].

    Returns:
        The path written.

    Raises:
        InputFileError: the folder is not a result folder, or ``out`` cannot be written.
    """
    from graspmatch.viewer.server import start_viser, stop_viser

    res = folder if isinstance(folder, ResultFolder) else load_result_folder(folder)
    out = Path(out)
    if out.is_dir():
        raise InputFileError(out, "is a folder; give the HTML file to write (e.g. grasps.html)")
    server = start_viser(0)  # the scene API needs a server; it is stopped before returning
    try:
        scene = ResultScene.build(server, res)
        recording = server.get_scene_serializer()  # a snapshot of the scene: grasp #1 on screen
        for rank in scene.ranks[1:]:
            recording.insert_sleep(seconds_per_grasp)
            scene.show(rank)
        if len(scene.ranks) > 1:
            recording.insert_sleep(seconds_per_grasp)
        text = recording.as_html()
    finally:
        stop_viser(server)
    end = text.rindex("</body>")
    text = text[:end] + panel_html(res, seconds_per_grasp) + text[end:]
    tmp = out.with_name(out.name + ".tmp")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, out)
    except OSError as e:
        raise InputFileError(out, f"cannot be written ({e.strerror or e})") from None
    return out
