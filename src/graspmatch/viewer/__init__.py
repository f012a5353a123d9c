"""Browser viewer of synthesis results: ``graspmatch view DIR`` and ``--export FILE.html``.

The paper leaves the last step to a person: "a user must select the desired grasp from among the
possibilities presented by the system".  The viewer shows the object and the posed hand in 3-D
(orbit, pan, zoom), the ranked list with pose, Q, alpha per task wrench and contacts achieved,
and toggles for the hand, the contact points, the surface normals at the contacts and the region.
It reads the very files ``synthesize --out`` wrote (``grasps.json`` and ``grasp_NN.glb``).

Why viser
---------
The 3-D client must work after ``pip install graspmatch`` alone, offline, with no Node.js and no
JavaScript in this repository.  viser (PyPI ``viser``, Apache-2.0, maintained by the nerfstudio
team) ships a built three.js/React client in its wheel (``viser/client/build/index.html``, one
0.8 MB file, no network access) and a Python scene and GUI API, so the whole viewer is Python:

* served (:class:`ViewerServer`): viser's server on 127.0.0.1; the ranked list, the grasp
  buttons and the toggles are viser GUI elements whose callbacks run here;
* exported (:func:`export_html`): viser's scene serializer writes the scene into its client page,
  one self-contained HTML file.  A static page has no Python behind it, so the grasps follow each
  other on the page's timeline (viser's playback bar: play, pause, scrub), each after its
  reach-and-grasp clip when the GLBs hold one, and the layers are toggled in viser's scene tree
  panel; a ranked-list panel of our own is added to the page, whose rows (a short script of our
  own) seek viser's playback to their grasp.

The reach-and-grasp clip (``synthesize --animation``) is not left to viser's client, which would
only loop a GLB's animations: :mod:`graspmatch.viewer._clip` samples it in Python and poses a
viser skinned mesh's bones, so the served viewer plays, pauses and scrubs it (an Animation panel)
and the export records it on the timeline.  When the grasps were simulated (``synthesize
--simulate``), held / not held and the held directions are in the list, the captions and the
details.  The npm package three.js used before needed ``npm ci`` in the source tree and so failed
after a plain pip install.

Public API: :class:`ViewerServer` / :func:`serve`, :func:`export_html`, :func:`load_result_folder`,
:class:`ResultScene` (the scene, for other viser apps).
"""

from __future__ import annotations

from graspmatch.viewer._folder import ResultFolder, load_result_folder
from graspmatch.viewer._scene import LAYERS, ResultScene
from graspmatch.viewer.export import export_html
from graspmatch.viewer.server import ViewerServer, serve

__all__ = [
    "LAYERS",
    "ResultFolder",
    "ResultScene",
    "ViewerServer",
    "export_html",
    "load_result_folder",
    "serve",
]
