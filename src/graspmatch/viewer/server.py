"""``graspmatch view DIR``: the result folder on a local viser server (127.0.0.1 only).

The page is viser's own client (shipped built in the viser wheel, nothing fetched from the
network); the scene is :class:`graspmatch.viewer._scene.ResultScene`; the panel is viser GUI
elements driven from Python:

* the ranked list: a table (rank, pose, Q, alpha per task wrench, contacts achieved) and one
  button per grasp (``#2 pose  Q ...``) that shows it;
* the chosen grasp's details (Q, epsilon, alphas, each contact achieved or missed, penetration);
* toggles: hand, contact points, normals, region (disabled, with the reason, without one), labels;
* the reach-and-grasp clip, when the GLBs hold one (``synthesize --animation``): play / pause, a
  time slider that scrubs it (dragging pauses), loop; the final grasp at the slider's end;
* held / not held under gravity and the held directions (of 6), when the grasps were simulated
  (``synthesize --simulate``): a column of the table, the buttons' captions, the details;
* the grasps screened out with Q = 0, with their reasons.
"""

from __future__ import annotations

import contextlib
import io
import socket
import threading
import time
from pathlib import Path
from types import TracebackType
from typing import Any

from graspmatch.errors import OptionError
from graspmatch.viewer._clip import PLAYBACK_FPS
from graspmatch.viewer._folder import ResultFolder, load_result_folder
from graspmatch.viewer._scene import ResultScene, _fmt, grasp_label, held_text

#: The only address the viewer listens on.
HOST = "127.0.0.1"


def _check_port(port: int) -> None:
    if not 0 <= port <= 65535:
        raise OptionError(f"--port must be 0 (any free port) or 1..65535, got {port}")
    if port == 0:
        return
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((HOST, port))
        except OSError as e:
            raise OptionError(
                f"cannot listen on {HOST}:{port} ({e.strerror or e}); choose another --port, or 0 for any free port"
            ) from None


def start_viser(port: int = 0) -> Any:
    """A quiet viser server on 127.0.0.1 (``port`` 0: any free port)."""
    import viser

    _check_port(port)
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner of its own
        server = viser.ViserServer(host=HOST, port=port, verbose=False)
    server.gui.configure_theme(control_width="large", show_logo=False, show_share_button=False)
    return server


def stop_viser(server: Any) -> None:
    """Stop a server made by :func:`start_viser` (quietly)."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(Exception):
        server.stop()


def ranked_table(data: dict[str, Any]) -> str:
    """Markdown table of the ranked grasps: rank, pose, Q, alphas, contacts (and held, when simulated)."""
    sim = any(held_text(g) for g in data["grasps"])
    lines = [
        "| # | pose | Q | α per task wrench | contacts |" + (" held (dirs) |" if sim else ""),
        "|---:|:---|---:|:---|---:|" + ("---:|" if sim else ""),
    ]
    for g in data["grasps"]:
        q = g.get("quality") or {}
        alphas = " · ".join(_fmt(a) for a in q.get("alphas") or [])
        lines.append(
            f"| {g['rank']} | {g['pose']} c{g.get('cluster', '')} | {_fmt(q.get('Q'))} | {alphas} | "
            f"{g.get('contacts_achieved')}/{g.get('contacts_desired')} |" + (f" {held_text(g) or '-'} |" if sim else "")
        )
    return "\n".join(lines)


def simulation_details(g: dict[str, Any]) -> list[str]:
    """Markdown lines of a grasp's ``simulation`` section (none without one)."""
    s = g.get("simulation")
    if not isinstance(s, dict):
        return []
    if s.get("error"):
        return ["", f"**Simulation**: not held ({s['error']})"]
    rows = [
        "",
        f"**Simulation** (MuJoCo, mu {_fmt(s.get('mu'))}, {_fmt(s.get('mass_kg'))} kg): "
        f"{'held' if s.get('held') else 'not held'} under gravity (-z), "
        f"held in {int(s.get('held_directions', 0))} of 6 directions",
        "",
        "| gravity | held | moved | turned |",
        "|:--|:--|--:|--:|",
    ]
    for name, d in (s.get("directions") or {}).items():
        disp, rot = d.get("displacement_m"), d.get("rotation_deg")
        rows.append(
            f"| {name} | {'yes' if d.get('held') else 'no'} | "
            f"{'-' if disp is None else f'{1000 * disp:.1f}'} mm | {'-' if rot is None else f'{rot:.1f}'} deg |"
        )
    return rows


def grasp_details(g: dict[str, Any]) -> str:
    """Markdown details of one grasp."""
    q = g.get("quality") or {}
    pen = g.get("max_penetration_m")
    rows = [
        f"**Grasp #{g['rank']}: {g['pose']}, cluster {g.get('cluster')}**",
        "",
        f"Q {_fmt(q.get('Q'), 4)} · ε {_fmt(q.get('epsilon'))} · "
        f"max penetration {_fmt(None if pen is None else 1000 * pen, 2)} mm · "
        f"E<sup>w</sup> {_fmt((g.get('match') or {}).get('Ew'))}",
        "",
    ]
    rows += ["| α | value |", "|:--|--:|"]
    rows += [f"| α{i + 1} | {_fmt(a, 4)} |" for i, a in enumerate(q.get("alphas") or [])]
    rows += ["", "| contact | | distance |", "|:--|:--|--:|"]
    rows += [
        f"| {c['name']} | {'achieved' if c.get('achieved') else 'missed'} | {_fmt(1000 * c['distance'], 2)} mm |"
        for c in g.get("contacts") or []
    ]
    rows += simulation_details(g)
    return "\n".join(rows)


def _reason(g: dict[str, Any]) -> list[str]:
    """A screened-out grasp's cell: why its Q is 0."""
    return [(g.get("quality") or {}).get("reason") or ""]


def _q_depth(g: dict[str, Any]) -> list[str]:
    """An unranked grasp's cells: its Q and how deep the hand is inside [mm]."""
    return [_fmt((g.get("quality") or {}).get("Q")), f"{1000 * float(g.get('max_penetration_m') or 0.0):.1f}"]


class ViewerServer:
    """The viewer for one result folder, served on 127.0.0.1 by viser.

    Serving starts in the constructor (viser's own background threads); use as a context
    manager, or call :meth:`serve_forever` / :meth:`close`.

    Attributes:
        folder: the result folder shown.
        port: the port bound.
        url: ``http://127.0.0.1:PORT/``.
        scene: the :class:`ResultScene`.
    """

    def __init__(self, folder: str | Path | ResultFolder, port: int = 0) -> None:
        self.folder = folder if isinstance(folder, ResultFolder) else load_result_folder(folder)
        self._viser = start_viser(port)
        self._closed = threading.Event()
        try:
            self.scene = ResultScene.build(self._viser, self.folder)
            self._build_gui()
        except BaseException:
            stop_viser(self._viser)
            raise
        self.port = int(self._viser.get_port())
        self.url = f"http://{HOST}:{self.port}/"

    # -- GUI

    def _build_gui(self) -> None:
        gui = self._viser.gui
        data = self.folder.data
        obj = data.get("object") or {}
        params = data.get("parameters") or {}
        bits = [f"**{self.folder.name}**: {len(data['grasps'])} ranked grasp(s)"]
        if obj.get("mass_kg") is not None:
            bits.append(f"mass {_fmt(obj['mass_kg'])} kg")
        if params.get("mode"):
            bits.append(f"{params['mode']} mode")
        if params.get("task"):
            bits.append(f"task {params['task']}")
        gui.add_markdown(" · ".join(bits))
        with gui.add_folder("Display"):
            self.toggles = {
                "hand": gui.add_checkbox("hand", True),
                "contacts": gui.add_checkbox("contact points", True),
                "normals": gui.add_checkbox("normals", False),
                "region": gui.add_checkbox(
                    "region" if self.scene.has_region else "region (none)",
                    self.scene.has_region,
                    disabled=not self.scene.has_region,
                    hint=self.scene.region_note,
                ),
                "labels": gui.add_checkbox("labels", True),
            }
            for layer, box in self.toggles.items():
                box.on_update(lambda _e, layer=layer, box=box: self.scene.set_layer(layer, box.value))
            reset = gui.add_button("frame the grasp")
            reset.on_click(lambda e: self._frame(e.client))
        self._build_clip_gui()
        with gui.add_folder("Ranked grasps"):
            gui.add_markdown(ranked_table(data))
            self.buttons = {}
            for g in data["grasps"]:
                b = gui.add_button(grasp_label(g))
                b.on_click(lambda _e, r=int(g["rank"]): self.show(r))
                self.buttons[int(g["rank"])] = b
        self.details = gui.add_markdown(grasp_details(self.scene.grasp(self.scene.ranks[0])))
        # grasps that are not ranked, each in a folded table: what says why they are not
        self._grasp_table(gui, "Screened out (Q = 0): {n}", data.get("rejected"), [("reason", ":--")], _reason)
        self.unranked_md = self._grasp_table(  # grasps.json's unranked (None when there are none)
            gui, "Left out of the ranking: {n}", data.get("unranked"), [("Q", "--:"), ("inside [mm]", "--:")], _q_depth
        )

    @staticmethod
    def _grasp_table(gui: Any, title: str, grasps: Any, columns: list[tuple[str, str]], cells: Any) -> Any:
        """A folded Markdown table of ``grasps`` (``title`` with ``{n}``: their number): pose and
        cluster, contacts, then ``columns`` ((header, Markdown alignment)) filled by ``cells(g)``;
        its handle, or None when there are no grasps."""
        if not grasps:
            return None
        with gui.add_folder(title.format(n=len(grasps)), expand_by_default=False):
            head = " | ".join(["pose", "contacts", *(c for c, _ in columns)])
            lines = [f"| {head} |", "|:--|--:|" + "".join(f"{a}|" for _, a in columns)]
            lines += [
                f"| {g['pose']} c{g.get('cluster')} | {g.get('contacts_achieved')}/{g.get('contacts_desired')} | "
                + " | ".join(cells(g))
                + " |"
                for g in grasps
            ]
            return gui.add_markdown("\n".join(lines))

    def _build_clip_gui(self) -> None:
        """Play / pause, the time slider and loop for the reach-and-grasp clip (when there is one)."""
        self.play_button = self.clip_slider = self.loop_box = None
        self._playing = threading.Event()
        self._local = threading.local()  # .driving: this thread is moving the slider (not a user)
        self._player: threading.Thread | None = None
        # the playback clock [s]; replaceable so that a test can step time instead of waiting on it
        self.clock = time.perf_counter
        dur = self.scene.clip_duration
        if dur <= 0:
            return
        gui = self._viser.gui
        names = sorted({c.name for c in self.scene.clips.values()})
        fps = PLAYBACK_FPS
        with gui.add_folder(f"Animation: {', '.join(names)}"):
            self.play_button = gui.add_button("play", hint="play the clip from the slider's time (or from the start)")
            self.clip_slider = gui.add_slider(
                "time (s)",
                min=0.0,
                max=round(dur, 4),
                step=round(1.0 / fps, 4),
                initial_value=round(dur, 4),
                hint="scrub the clip (pauses); the end is the final grasp",
            )
            self.loop_box = gui.add_checkbox("loop", False)
            missing = [r for r in self.scene.ranks if r not in self.scene.clips]
            if missing:
                gui.add_markdown(
                    "No clip for grasp(s) "
                    + ", ".join(f"#{r}" for r in missing)
                    + "".join(f" (#{r}: {why})" for r, why in self.scene.clip_notes.items())
                )
        self.play_button.on_click(lambda _e: self.pause() if self.playing else self.play())
        self.clip_slider.on_update(
            lambda _e: None if getattr(self._local, "driving", False) else self._scrub(self.clip_slider.value)
        )

    @property
    def playing(self) -> bool:
        """True while the clip plays."""
        return self._playing.is_set()

    def _set_slider(self, t: float) -> None:
        if self.clip_slider is not None:
            self._local.driving = True
            try:
                self.clip_slider.value = round(t, 4)
            finally:
                self._local.driving = False

    def _scrub(self, t: float) -> None:
        self.pause()
        self.scene.pose_clip(t)

    def seek(self, t: float | None) -> None:
        """Pose the clip at ``t`` [s] (None: the final grasp) and move the slider; pauses."""
        self.pause()
        dur = self.scene.clip_duration
        t_ = dur if t is None else min(max(float(t), 0.0), dur)
        self.scene.pose_clip(None if t is None else t_)
        self._set_slider(t_)

    def play(self) -> None:
        """Play the clip in real time from the slider's time (from 0 when at the end)."""
        if self.clip_slider is None or self.playing:
            return
        dur = self.scene.clip_duration
        start = float(self.clip_slider.value)
        if start >= dur - 1e-6:
            start = 0.0
        self._playing.set()
        if self.play_button is not None:
            self.play_button.label = "pause"
        fps = PLAYBACK_FPS
        t_play = self.clock()  # read here, not in the thread: time counts from the call

        def run() -> None:
            t0, base = t_play, start
            while self._playing.is_set() and not self._closed.is_set():
                t = base + (self.clock() - t0)
                if t >= dur:
                    if self.loop_box is not None and self.loop_box.value:
                        t0, base, t = self.clock(), 0.0, 0.0
                    else:
                        self.scene.pose_clip(None)
                        self._set_slider(dur)
                        break
                self.scene.pose_clip(t)
                self._set_slider(t)
                time.sleep(1.0 / fps)
            if self.play_button is not None:  # the label first: once `playing` is off, all is done
                self.play_button.label = "play"
            self._playing.clear()

        self._player = threading.Thread(target=run, name="graspmatch-clip", daemon=True)
        self._player.start()

    def pause(self) -> None:
        """Stop the clip where it is."""
        self._playing.clear()
        player = self._player
        if player is not None and player is not threading.current_thread():
            player.join(timeout=2.0)
        self._player = None

    def _frame(self, client: Any) -> None:
        cam = self.scene.camera
        if client is None or cam is None:
            return
        with client.atomic():
            client.camera.position = tuple(cam.position)
            client.camera.look_at = tuple(cam.look_at)

    def show(self, rank: int) -> None:
        """Show grasp ``rank`` in every connected page, each camera framing it."""
        self.scene.show(rank)
        self.details.content = grasp_details(self.scene.grasp(rank))
        for client in self._viser.get_clients().values():
            self._frame(client)

    @property
    def shown(self) -> int | None:
        """The rank on screen."""
        return self.scene.shown

    # -- lifecycle

    def start(self) -> ViewerServer:
        """Kept for symmetry: serving already runs in background threads."""
        return self

    def serve_forever(self) -> None:
        """Block until :meth:`close` (from another thread) or KeyboardInterrupt."""
        self._closed.wait()

    def close(self) -> None:
        """Stop serving and release the port."""
        if not self._closed.is_set():
            self._closed.set()
            self.pause()
            stop_viser(self._viser)

    def __enter__(self) -> ViewerServer:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def serve(folder: str | Path | ResultFolder, port: int = 0) -> ViewerServer:
    """Start serving ``folder``; ``close()`` the result when done."""
    return ViewerServer(folder, port=port)
