"""``graspmatch view DIR --export FILE.html``: the viewer page as one self-contained file.

The file holds the page (:mod:`graspmatch.viewer.page`), three.js inlined as ``data:`` URL modules
(:func:`graspmatch.viewer._three.inline_import_map`) and the folder's own files (grasps.json, the
GLBs, the region selection) as base64.  It opens from disk (``file://``) with no server and
requests nothing from the network.
"""

from __future__ import annotations

import os
from pathlib import Path

from graspmatch.errors import InputFileError
from graspmatch.viewer._folder import ResultFolder, load_result_folder
from graspmatch.viewer._three import ThreePackage, find_three, inline_import_map
from graspmatch.viewer.page import page_html


def export_html(folder: str | Path | ResultFolder, out: str | Path, three: ThreePackage | None = None) -> Path:
    """Write the self-contained viewer page for ``folder`` to ``out``.

    Args:
        folder: a ``synthesize --out`` folder (or a loaded :class:`ResultFolder`).
        out: the HTML file to write; parent folders are created.
        three: the three.js package (default :func:`find_three`).

    Returns:
        The path written.

    Raises:
        InputFileError: the folder is not a result folder, or ``out`` cannot be written.
        ThreeNotFoundError: three.js is not installed.
    """
    res = folder if isinstance(folder, ResultFolder) else load_result_folder(folder)
    three = three or find_three()
    text = page_html(res, three, inline_import_map(three), "export")
    out = Path(out)
    if out.is_dir():
        raise InputFileError(out, "is a folder; give the HTML file to write (e.g. grasps.html)")
    tmp = out.with_name(out.name + ".tmp")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, out)
    except OSError as e:
        raise InputFileError(out, f"cannot be written ({e.strerror or e})") from None
    return out
