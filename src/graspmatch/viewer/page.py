"""The viewer page: one HTML document, the same for the server and the export.

The page is ``static/index.html`` with our own ``viewer.css`` and ``viewer.js`` inlined; only two
things differ between the two uses:

* the import map: three.js from the server's ``/_three/`` routes, or inlined as ``data:`` URLs
  (:mod:`graspmatch.viewer._three`);
* ``window.__GRASPMATCH_EMBED__``: ``null`` when served (the page fetches ``grasps.json``, the GLBs
  and ``_viewer/region.json`` from the folder), or ``{"files": {name: base64}}`` holding those very
  bytes in the export.
"""

from __future__ import annotations

import base64
import html
import json
from importlib import resources
from typing import Any, Literal

from graspmatch.viewer._folder import REGION_JSON, ResultFolder
from graspmatch.viewer._three import ThreePackage

Mode = Literal["served", "export"]


def asset_text(name: str) -> str:
    """Text of one of our page assets, ``graspmatch/viewer/static/<name>``."""
    return resources.files("graspmatch.viewer").joinpath("static").joinpath(name).read_text(encoding="utf-8")


def _script_safe(text: str) -> str:
    """``text`` made safe inside a ``<script>`` element (no ``</script`` or ``<!--`` in it)."""
    return text.replace("</", "<\\/").replace("<!--", "<\\!--")


def _json_for_script(value: Any) -> str:
    return _script_safe(json.dumps(value, separators=(",", ":"), allow_nan=False))


def embedded_files(folder: ResultFolder) -> dict[str, str]:
    """Every file the page reads, name -> base64 of its bytes (grasps.json, GLBs, region)."""
    names = [*folder.files, REGION_JSON]
    return {n: base64.b64encode(folder.read(n)).decode("ascii") for n in names}


def page_html(folder: ResultFolder, three: ThreePackage, import_map: dict[str, str], mode: Mode) -> str:
    """The page for ``folder``.

    Args:
        folder: the result folder shown.
        three: the three.js package (its version and licence go into the page's notice).
        import_map: import-map ``imports`` (see :mod:`graspmatch.viewer._three`).
        mode: ``"served"`` (files fetched from the folder) or ``"export"`` (files embedded).
    """
    if mode not in ("served", "export"):
        raise ValueError(f"mode must be 'served' or 'export', not {mode!r}")
    embed = {"files": embedded_files(folder)} if mode == "export" else None
    if mode == "export":
        notice = (f"graspmatch viewer for {folder.name}. Contains three.js {three.version} "
                  f"(npm package 'three'), used under its licence:\n\n{three.license_text()}")
    else:
        notice = f"graspmatch viewer for {folder.name}. Uses three.js {three.version} (npm package 'three', MIT)."
    parts = {
        "{{TITLE}}": html.escape(f"graspmatch: {folder.name}"),
        "{{NOTICE}}": notice.replace("--", "- -"),
        "{{STYLE}}": asset_text("viewer.css").replace("</", "<\\/"),
        "{{IMPORTMAP}}": _json_for_script({"imports": import_map}),
        "{{MODE}}": _json_for_script(mode),
        "{{EMBED}}": _json_for_script(embed),
        "{{SCRIPT}}": _script_safe(asset_text("viewer.js")),
    }
    out = asset_text("index.html")
    for key, value in parts.items():
        out = out.replace(key, value, 1)
    return out
