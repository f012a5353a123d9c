"""A small local HTTP server for the viewer page (standard library only, 127.0.0.1).

Routes (GET and HEAD; everything else is 404 or 405):

* ``/`` and ``/index.html``: the page (:func:`graspmatch.viewer.page.page_html`, served mode);
* ``/grasps.json``, ``/grasp_NN.glb``: the folder's own files, as ``synthesize`` wrote them;
* ``/_viewer/region.json``: the region's face selection (:mod:`graspmatch.viewer._folder`);
* ``/_three/<path>``: files of the installed three.js package (``.js`` only).

The server binds to 127.0.0.1 only; port 0 (the default) lets the system pick a free port.
"""

from __future__ import annotations

import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from types import TracebackType
from urllib.parse import unquote, urlsplit

from graspmatch.errors import OptionError
from graspmatch.viewer._folder import REGION_JSON, ResultFolder, load_result_folder
from graspmatch.viewer._three import ThreePackage, find_three, served_import_map
from graspmatch.viewer.page import page_html

#: The only address the viewer listens on.
HOST = "127.0.0.1"

#: URL prefix of the three.js package files.
THREE_PREFIX = "/_three/"

_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".json": "application/json",
    ".glb": "model/gltf-binary",
}


class ViewerServer:
    """The viewer for one result folder, served on 127.0.0.1.

    Use as a context manager, or call :meth:`start` (background thread) / :meth:`serve_forever`
    and :meth:`close`.

    Attributes:
        folder: the result folder shown.
        port: the port actually bound.
        url: ``http://127.0.0.1:PORT/``.
    """

    def __init__(self, folder: str | Path | ResultFolder, port: int = 0, three: ThreePackage | None = None) -> None:
        self.folder = folder if isinstance(folder, ResultFolder) else load_result_folder(folder)
        self.three = three or find_three()
        self._page = page_html(self.folder, self.three, served_import_map(THREE_PREFIX), "served").encode("utf-8")
        if not 0 <= port <= 65535:
            raise OptionError(f"--port must be 0 (any free port) or 1..65535, got {port}")
        try:
            self._httpd = ThreadingHTTPServer((HOST, port), self._handler_class())
        except OSError as e:
            raise OptionError(f"cannot listen on {HOST}:{port} ({e.strerror or e}); "
                              "choose another --port, or 0 for any free port") from None
        self._httpd.daemon_threads = True
        self.port = int(self._httpd.server_address[1])
        self.url = f"http://{HOST}:{self.port}/"
        self._thread: threading.Thread | None = None

    # -- lifecycle

    def start(self) -> ViewerServer:
        """Serve in a background (daemon) thread; returns self."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._httpd.serve_forever, name="graspmatch-view", daemon=True)
            self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Serve in this thread until :meth:`close` (from another thread) or KeyboardInterrupt."""
        self._httpd.serve_forever()

    def close(self) -> None:
        """Stop serving and release the port."""
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join(timeout=5)
            self._thread = None
        self._httpd.server_close()

    def __enter__(self) -> ViewerServer:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- requests

    def resolve(self, url_path: str) -> tuple[bytes, str] | None:
        """Body and content type for a request path, or None for 404."""
        path = unquote(urlsplit(url_path).path)
        if path in ("/", "/index.html"):
            return self._page, _TYPES[".html"]
        if path.startswith(THREE_PREFIX):
            rel = path[len(THREE_PREFIX):]
            if not rel.endswith(".js"):
                return None
            try:
                return self.three.file(rel).read_bytes(), _TYPES[".js"]
            except (FileNotFoundError, OSError):
                return None
        name = path.lstrip("/")
        if name == REGION_JSON or name in self.folder.files:
            return self.folder.read(name), _TYPES.get(Path(name).suffix.lower(), "application/octet-stream")
        return None

    def _handler_class(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            server_version = "graspmatch-view"

            def _answer(self, body: bool) -> None:
                found = server.resolve(self.path)
                if found is None:
                    self.send_error(HTTPStatus.NOT_FOUND, "not part of this viewer")
                    return
                data, ctype = found
                self.send_response(HTTPStatus.OK)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(data)))
                self.send_header("Cache-Control", "no-store")
                self.send_header("X-Content-Type-Options", "nosniff")
                self.end_headers()
                if body:
                    self.wfile.write(data)

            def do_GET(self) -> None:
                self._answer(body=True)

            def do_HEAD(self) -> None:
                self._answer(body=False)

            def log_message(self, format: str, *args: object) -> None:  # quiet: the CLI prints the URL
                return

        return Handler


def serve(folder: str | Path | ResultFolder, port: int = 0) -> ViewerServer:
    """Start serving ``folder`` in a background thread; ``close()`` the result when done."""
    return ViewerServer(folder, port=port).start()
