"""Browser viewer of synthesis results: ``graspmatch view DIR`` and ``--export FILE.html``.

The paper leaves the last step to a person: "a user must select the desired grasp from among the
possibilities presented by the system".  The viewer shows the object and the posed hand in 3-D
(orbit, pan, zoom), the ranked list with pose, Q, alpha per task wrench and contacts achieved;
clicking a row shows that grasp; toggles show or hide the hand, the contact points, the surface
normals at the contacts and the region.  It reads the very files ``synthesize --out`` wrote
(``grasps.json`` and ``grasp_NN.glb``, through three.js's GLTFLoader), no second format.

Why a page of our own on the npm package ``three`` (and not viser)
------------------------------------------------------------------
Both candidates were measured on this machine (viser 1.1.1 from PyPI, three 0.187.0 from npm):

* **viser** ships a prebuilt three.js/React client in its wheel (``viser/client/build/index.html``,
  0.82 MB, one file) and can write a static page of a serialized scene (``scene.as_html()``,
  ``window.__VISER_EMBED_DATA__``).  But its GUI (the grasp list, the toggles) runs in Python over
  a websocket: in the static page "sendMessage is a no-op", so the exported file could only replay
  one scene, not let the user click through grasps, which the issue asks of the same page.  It
  would also add ten runtime dependencies to the project (websockets, msgspec, zstandard, imageio,
  requests, tqdm, ...; a 3.6 MB wheel) and make the page read viser messages, not our GLB files.
* **three** (npm, MIT, 24 M downloads a month) is the library viser itself is built on.  Installed
  by ``npm ci --prefix src/graspmatch/viewer`` (pinned version and lock file beside this module;
  1.3 s, 24 MB in ``node_modules``, nothing of it in the repository), read at run time
  (:mod:`graspmatch.viewer._three`): the page needs 6 of its modules, 2.35 MB of JavaScript.
  The page's whole logic is in the browser, so the served page and the exported file are the same
  document and behave the same.  The server is the standard library's ``http.server``: no new
  Python dependency at all.

Measured with three 0.187.0 in headless Chromium 156 (SwiftShader WebGL, 1280x800): first frame
0.8-1.1 s after loading the page, served or exported; an export is 3.1 MB of base64 three.js plus
the result's own files (4.6 MB for 5 grasps of the mug, 4.9 MB for 6 of the spray bottle,
6.6 MB for 14).

Public API: :class:`ViewerServer` / :func:`serve` (a local server), :func:`export_html` (the
single file), :func:`load_result_folder` (the checked folder), :func:`find_three`.
"""

from __future__ import annotations

from graspmatch.viewer._folder import ResultFolder, load_result_folder
from graspmatch.viewer._three import ThreeNotFoundError, ThreePackage, find_three
from graspmatch.viewer.export import export_html
from graspmatch.viewer.server import ViewerServer, serve

__all__ = [
    "ResultFolder",
    "ThreeNotFoundError",
    "ThreePackage",
    "ViewerServer",
    "export_html",
    "find_three",
    "load_result_folder",
    "serve",
]
