"""``graspmatch view DIR --export FILE.html``: the viewer as one self-contained HTML file.

The file is viser's built client (``viser/client/build/index.html``, one file in the viser wheel)
with the scene recorded into it (viser's scene serializer, ``window.__VISER_EMBED_DATA__``), plus a
panel of our own listing the ranked grasps, and a short script of our own (no library) that makes
the panel's rows drive viser's playback.  It opens from disk (``file://``) with no server and
requests nothing from the network.

A static page has no Python behind it, so the grasps are laid out on the page's timeline (see
:func:`timeline`): grasp #k's segment starts at ``start[k]``; when its GLB holds the
reach-and-grasp clip, the segment first plays the clip (the skinned hand's bone poses recorded at
30 frames per second), then holds the final grasp for :data:`SECONDS_PER_GRASP`.  viser's
playback bar plays, pauses (space) and scrubs the whole timeline, clips included.

Clicking a row of the panel jumps to that grasp's final pose and pauses there; its ``▶`` plays
its clip from the start.  The script does so through viser's own playback controls: it writes the
time into the playback bar's time field (an ``input`` event, as if typed: viser's handler seeks
and pauses) and presses the bar's play button to play.  It also marks the row on screen as the
timeline moves.  The hand, contact, normal, label and region layers are shown or hidden in
viser's scene tree panel (the layer nodes ``/hand``, ``/contacts``, ...).
"""

from __future__ import annotations

import html
import json
import os
from dataclasses import dataclass
from pathlib import Path

from graspmatch.errors import InputFileError
from graspmatch.viewer._clip import PLAYBACK_FPS
from graspmatch.viewer._folder import ResultFolder, load_result_folder
from graspmatch.viewer._scene import ResultScene, _fmt, held_text

#: Time the final grasp is held on the exported page's timeline, per grasp [s].
SECONDS_PER_GRASP = 3.0

#: How far past a segment's final-pose time a row click seeks [s] (inside the hold, clear of
#: rounding in the playback bar's one-decimal time field).
SEEK_MARGIN_S = 0.15

_PANEL_STYLE = """
#graspmatch-panel { position: fixed; left: 12px; bottom: 64px; z-index: 10; max-width: min(62em, 70vw);
  max-height: 45vh; overflow: auto; background: rgba(255,255,255,0.93); border-radius: 6px; padding: 6px 10px;
  font: 12px system-ui, sans-serif; color: #222; box-shadow: 0 1px 4px rgba(0,0,0,0.25); }
#graspmatch-panel table { border-collapse: collapse; }
#graspmatch-panel td, #graspmatch-panel th { padding: 1px 6px; text-align: right; white-space: nowrap; }
#graspmatch-panel td.l, #graspmatch-panel th.l { text-align: left; }
#graspmatch-panel tbody tr { cursor: pointer; }
#graspmatch-panel tbody tr:hover { background: #e8eefc; }
#graspmatch-panel tbody tr.current { background: #cddcfb; font-weight: 600; }
#graspmatch-panel button.clip { border: 0; background: none; cursor: pointer; color: #1f5eea; padding: 0 2px; }
#graspmatch-panel summary { font-weight: 600; cursor: pointer; }
"""

# Our own script (no library).  viser's playback bar (FilePlayback.tsx in viser) is a Mantine
# Paper holding the play/pause ActionIcon, the time NumberInput, the Slider and the speed
# Select; the time field's change handler seeks the recording and pauses it.
_PANEL_SCRIPT = """
(function () {
  var T = JSON.parse(document.getElementById("graspmatch-timeline").textContent);
  function bar() {  // the box around a slider that also holds the play/pause button
    var sliders = document.querySelectorAll(".mantine-Slider-root");
    for (var i = 0; i < sliders.length; i++) {
      var p = sliders[i].parentElement;
      while (p && !p.querySelector("button")) p = p.parentElement;
      if (p && p.querySelector("button svg[class*='tabler-icon-player-']")) return p;
    }
    return null;
  }
  function timeField() {
    var b = bar();
    if (!b) return null;
    var ins = b.querySelectorAll("input");
    for (var i = 0; i < ins.length; i++) {
      if (!ins[i].readOnly && ins[i].type !== "hidden" && !isNaN(parseFloat(ins[i].value))) return ins[i];
    }
    return null;
  }
  function seek(t) {
    var f = timeField();
    if (!f) return false;
    var set = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;
    set.call(f, t.toFixed(2));
    f.dispatchEvent(new Event("input", { bubbles: true }));
    f.blur();
    return true;
  }
  function playing() {  // the bar shows a pause icon while it plays
    var b = bar();
    return !!(b && b.querySelector("button svg.tabler-icon-player-pause-filled"));
  }
  function play() {
    var b = bar();
    if (b && !playing()) b.querySelector("button").click();
  }
  function current() {
    var f = timeField();
    return f ? parseFloat(f.value) : NaN;
  }
  window.graspmatchViewer = { timeline: T, seek: seek, play: play, playing: playing, time: current };
  var rows = document.querySelectorAll("#graspmatch-panel tbody tr[data-rank]");
  rows.forEach(function (row, i) {
    row.addEventListener("click", function () { seek(T[i].final + T.margin); });
    var btn = row.querySelector("button.clip");
    if (btn) btn.addEventListener("click", function (ev) {
      ev.stopPropagation();
      if (seek(T[i].start)) setTimeout(play, 50);
    });
  });
  setInterval(function () {
    var t = current();
    rows.forEach(function (row, i) {
      var on = !isNaN(t) && t + 0.05 >= T[i].start && (i + 1 >= T.length || t + 0.05 < T[i + 1].start);
      row.classList.toggle("current", on);
    });
  }, 200);
})();
"""


@dataclass(frozen=True)
class Segment:
    """One grasp's part of the exported timeline [s]: the clip from ``start`` to ``final``
    (``final == start`` without a clip), the final grasp from ``final`` to ``end``."""

    rank: int
    start: float
    final: float
    end: float


def timeline(scene: ResultScene, seconds_per_grasp: float = SECONDS_PER_GRASP) -> list[Segment]:
    """The grasps' segments on the exported page's timeline, best first (see the module docstring)."""
    out, t = [], 0.0
    for rank in scene.ranks:
        clip = scene.clips.get(rank)
        d = clip.duration if clip is not None else 0.0
        out.append(Segment(rank, t, t + d, t + d + seconds_per_grasp))
        t += d + seconds_per_grasp
    return out


def panel_html(folder: ResultFolder, segments: list[Segment], seconds_per_grasp: float = SECONDS_PER_GRASP) -> str:
    """The exported page's ranked-list panel (our own HTML) and the script that makes its rows
    drive viser's playback."""
    e = html.escape
    data = folder.data
    at = {s.rank: s for s in segments}
    sim = any(held_text(g) for g in data["grasps"])
    clips = any(s.final > s.start for s in segments)
    rows = []
    for g in data["grasps"]:
        q = g.get("quality") or {}
        alphas = " · ".join(_fmt(a) for a in q.get("alphas") or [])
        seg = at[int(g["rank"])]
        clip = (
            '<td><button class="clip" title="play the reach-and-grasp clip">'
            f"▶ {seg.final - seg.start:.1f} s</button></td>"
            if seg.final > seg.start
            else ("<td>-</td>" if clips else "")
        )
        rows.append(
            f'<tr data-rank="{e(str(g["rank"]))}" title="show grasp #{e(str(g["rank"]))}">'
            f"<td>{e(str(g['rank']))}</td>"
            f'<td class="l">{e(str(g["pose"]))}</td><td>{e(_fmt(q.get("Q")))}</td>'
            f'<td class="l">{e(alphas)}</td>'
            f"<td>{e(str(g.get('contacts_achieved')))}/{e(str(g.get('contacts_desired')))}</td>"
            + (f'<td class="l">{e(held_text(g) or "-")}</td>' if sim else "")
            + f"<td>{seg.final:.1f} s</td>{clip}</tr>"
        )
    n_rej = len(data.get("rejected") or [])
    multi = len(segments) > 1 or clips
    how = (
        "Click a row to show that grasp (the timeline pauses there)"
        + ("; ▶ plays its reach-and-grasp clip" if clips else "")
        + f". The playback bar below plays through the grasps ({seconds_per_grasp:g} s each"
        + (", after its clip" if clips else "")
        + "), pauses (space) and scrubs. "
        if multi
        else ""
    )
    payload = [{"rank": s.rank, "start": s.start, "final": s.final, "end": s.end} for s in segments]
    timeline_json = json.dumps(payload).replace("</", "<\\/")
    script = (
        f'<script type="application/json" id="graspmatch-timeline">{timeline_json}</script>'
        f"<script>{_PANEL_SCRIPT.replace('T.margin', repr(SEEK_MARGIN_S))}</script>"
    )
    head = (
        '<tr><th>#</th><th class="l">pose</th><th>Q</th><th class="l">α per task wrench</th><th>contacts</th>'
        + ('<th class="l">held (dirs)</th>' if sim else "")
        + "<th>at</th>"
        + ("<th>clip</th>" if clips else "")
        + "</tr>"
    )
    held_note = (
        " Held: the object stays in the hand under gravity (world -z) in MuJoCo; dirs: of the 6 gravity directions."
        if sim
        else ""
    )
    return (
        f'<style>{_PANEL_STYLE}</style><div id="graspmatch-panel"><details open><summary>'
        f"{e(folder.name)}: {len(data['grasps'])} ranked grasp(s)</summary>"
        f"<table><thead>{head}</thead><tbody>{''.join(rows)}</tbody></table>"
        f"<p>{how}The scene tree (the button at the {'right end of the playback bar' if multi else 'top right'}) "
        "shows or hides the hand, contacts, "
        f"normals, labels and region. {n_rej} grasp(s) screened out with Q = 0 (see grasps.json).{held_note}</p>"
        f"</details></div>{script if multi else ''}"
    )


def export_html(
    folder: str | Path | ResultFolder, out: str | Path, seconds_per_grasp: float = SECONDS_PER_GRASP
) -> Path:
    """Write the self-contained viewer page for ``folder`` to ``out``.

    Args:
        folder: a ``synthesize --out`` folder (or a loaded :class:`ResultFolder`).
        out: the HTML file to write; parent folders are created.
        seconds_per_grasp: time each final grasp is held on the page's timeline [s].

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
        segments = timeline(scene, seconds_per_grasp)
        scene.pose_clip(0.0 if segments[0].final > segments[0].start else None)
        recording = server.get_scene_serializer()  # a snapshot of the scene: grasp #1 on screen
        now = 0.0
        for k, seg in enumerate(segments):
            if k > 0:
                recording.insert_sleep(seg.start - now)
                now = seg.start
                scene.clip_time = 0.0 if seg.final > seg.start else None  # show() poses the new grasp there
                scene.show(seg.rank)
            clip = scene.clips.get(seg.rank)
            if clip is not None:
                n = max(1, round(clip.duration * PLAYBACK_FPS))
                for i in range(1, n + 1):
                    t = clip.duration * i / n
                    recording.insert_sleep(seg.start + t - now)
                    now = seg.start + t
                    scene.pose_clip(t if i < n else None)
        if len(segments) > 1 or segments[0].final > segments[0].start:
            recording.insert_sleep(segments[-1].end - now)
        text = recording.as_html()
    finally:
        stop_viser(server)
    end = text.rindex("</body>")
    text = text[:end] + panel_html(res, segments, seconds_per_grasp) + text[end:]
    tmp = out.with_name(out.name + ".tmp")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, out)
    except OSError as e:
        raise InputFileError(out, f"cannot be written ({e.strerror or e})") from None
    return out
