"""``graspmatch view DIR``: look at the ranked grasps in the browser and pick one.

DIR is a ``graspmatch synthesize --out`` folder.  Serves the viewer (viser's client, installed
with the viser wheel: no Node.js) on 127.0.0.1 (a free port unless ``--port``; the URL is printed)
and opens it in the default browser unless ``--no-browser``.  ``--export FILE.html`` instead writes
one self-contained file that opens from disk, the grasps (and their reach-and-grasp clips, when
the GLBs hold them) on its timeline; a click on a ranked-list row jumps to that grasp.  See
:mod:`graspmatch.viewer`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def view_cmd(
    folder: Annotated[
        Path, typer.Argument(help="A `graspmatch synthesize --out` folder (grasps.json + grasp_NN.glb).")
    ],
    port: Annotated[int, typer.Option(min=0, max=65535, help="Port on 127.0.0.1 (0: any free port).")] = 0,
    no_browser: Annotated[
        bool, typer.Option("--no-browser", help="Do not open a browser; just print the URL.")
    ] = False,
    export: Annotated[
        Path | None,
        typer.Option(
            "--export",
            help="Write one self-contained HTML file instead of serving (grasps on its timeline).",
            metavar="FILE.html",
        ),
    ] = None,
) -> None:
    """Show the ranked grasps of FOLDER in the browser (3-D hand and object, Q, alphas, contacts)."""
    from graspmatch.viewer import ViewerServer, export_html, load_result_folder

    if export is not None:  # a folder, under a file, not writable: say so before reading anything
        from graspmatch._checks import check_writable_file

        check_writable_file(export, "--export")
    res = load_result_folder(folder)
    if export is not None:
        path = export_html(res, export)
        typer.echo(
            f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): {len(res.data['grasps'])} grasp(s) of "
            f"{res.name}; open it in a browser, no server needed (click a row of its list, or play or "
            "scrub its timeline, to go through the grasps)"
        )
        return
    server = ViewerServer(res, port=port)
    typer.echo(f"graspmatch view: serving {folder} at {server.url}  (Ctrl+C to stop)")
    if not no_browser:
        import webbrowser

        webbrowser.open(server.url)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()


def register(app: typer.Typer) -> None:
    app.command("view")(view_cmd)
