"""A loopback stand-in for the Hugging Face Hub's file endpoints, for the download tests.

It speaks the part of the hub's protocol that ``huggingface_hub.hf_hub_download`` uses for a Git LFS file:

* ``HEAD``/``GET {endpoint}/{repo_id}/resolve/{revision}/{filename}`` answers ``302`` with the metadata
  headers (``X-Repo-Commit``: the commit, 40 hex; ``X-Linked-Etag``: the LFS object id, i.e. the sha256;
  ``X-Linked-Size``: the size; ``ETag``; ``Location``: where the bytes are, here ``/cdn/<sha256>``), as the
  hub does when it redirects LFS content to its CDN;
* ``GET /cdn/<sha256>`` serves the bytes, honouring ``Range: bytes=N-`` with ``206`` and ``Content-Range``
  (huggingface_hub resumes an interrupted transfer that way).

Knobs for failure tests: ``drop_gets`` (the next N body transfers stop half-way and the connection is cut),
``serve_instead`` (bytes sent in place of a file's real content, headers unchanged: a corrupted transfer).
Every request is logged as ``(method, path, range header)``.
"""

from __future__ import annotations

import hashlib
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Dict, List, Optional, Tuple

COMMIT = "0123456789abcdef0123456789abcdef01234567"


class FakeHub:
    def __init__(self) -> None:
        self.files: Dict[Tuple[str, str], bytes] = {}  # (repo_id, filename) -> content
        self.serve_instead: Dict[str, bytes] = {}  # sha256 -> bytes actually sent
        self.drop_gets = 0
        self.log: List[Tuple[str, str, Optional[str]]] = []
        self._lock = threading.Lock()
        hub = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args):  # keep pytest output clean
                pass

            def do_HEAD(self):
                hub._handle(self, head=True)

            def do_GET(self):
                hub._handle(self, head=False)

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        self._thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
        self._thread.start()

    def add(self, repo_id: str, filename: str, content: bytes) -> str:
        """Serve ``content`` as ``repo_id/filename``; returns its sha256."""
        self.files[(repo_id, filename)] = content
        return hashlib.sha256(content).hexdigest()

    def requests(self, method: Optional[str] = None) -> List[Tuple[str, str, Optional[str]]]:
        with self._lock:
            return [r for r in self.log if method is None or r[0] == method]

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()

    # ------------------------------------------------------------------------------ protocol
    def _handle(self, h: BaseHTTPRequestHandler, head: bool) -> None:
        with self._lock:
            self.log.append(("HEAD" if head else "GET", h.path, h.headers.get("Range")))
        path = h.path.split("?", 1)[0]
        if path.startswith("/cdn/"):
            return self._content(h, path[len("/cdn/"):], head)
        if "/resolve/" in path:
            repo_id, rest = path.lstrip("/").split("/resolve/", 1)
            revision, _, filename = rest.partition("/")
            content = self.files.get((repo_id, filename))
            if content is None:
                return self._reply(h, 404, {"X-Error-Code": "EntryNotFound", "X-Repo-Commit": COMMIT}, b"not found")
            sha = hashlib.sha256(content).hexdigest()
            return self._reply(h, 302, {
                "X-Repo-Commit": COMMIT, "X-Linked-Etag": f'"{sha}"', "X-Linked-Size": str(len(content)),
                "ETag": f'"{hashlib.sha1(content).hexdigest()}"', "Location": f"/cdn/{sha}"}, b"", head=head)
        self._reply(h, 404, {}, b"unknown path")

    def _content(self, h: BaseHTTPRequestHandler, sha: str, head: bool) -> None:
        content = next((c for c in self.files.values() if hashlib.sha256(c).hexdigest() == sha), None)
        if content is None:
            return self._reply(h, 404, {}, b"no such object")
        content = self.serve_instead.get(sha, content)
        start = 0
        rng = h.headers.get("Range")
        if rng and rng.startswith("bytes=") and rng.endswith("-"):
            start = int(rng[len("bytes="):-1])
        body = content[start:]
        headers = {"Content-Type": "application/octet-stream", "Accept-Ranges": "bytes"}
        if start:
            headers["Content-Range"] = f"bytes {start}-{len(content) - 1}/{len(content)}"
        with self._lock:
            drop = self.drop_gets > 0 and not head
            if drop:
                self.drop_gets -= 1
        if drop:
            # Promise the whole body, send half of it, then cut the connection: a dropped transfer.
            h.send_response(206 if start else 200)
            for k, v in headers.items():
                h.send_header(k, v)
            h.send_header("Content-Length", str(len(body)))
            h.end_headers()
            h.wfile.write(body[: len(body) // 2])
            h.wfile.flush()
            h.close_connection = True
            return
        self._reply(h, 206 if start else 200, headers, body, head=head)

    @staticmethod
    def _reply(h: BaseHTTPRequestHandler, status: int, headers: Dict[str, str], body: bytes, head: bool = False) -> None:
        h.send_response(status)
        for k, v in headers.items():
            h.send_header(k, v)
        h.send_header("Content-Length", str(len(body)))
        h.end_headers()
        if not head and body:
            h.wfile.write(body)
