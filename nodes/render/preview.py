"""Live browser preview: overlay and character side by side, with each node's rate and latency.

Served on 127.0.0.1 only, from a thread of the render node; MJPEG streams and
one self-contained HTML page (no external assets).
"""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np

PAGE = b"""<!doctype html>
<html><head><meta charset="utf-8"><title>EasyMocap live</title>
<style>body{background:#111;color:#ddd;font:14px sans-serif;margin:16px}
img{width:48%;max-height:72vh;object-fit:contain;margin-right:1%;background:#000}table{border-collapse:collapse;margin-top:12px}
td,th{padding:3px 10px;border-bottom:1px solid #333;text-align:right}th:first-child,td:first-child{text-align:left}
</style></head><body>
<h1>EasyMocap live</h1>
<div><img id="overlay" alt="overlay"><img id="render" alt="character"></div>
<table id="stats"><thead><tr><th>node</th><th>rate /s</th><th>latency p50 ms</th><th>p99 ms</th>
<th>dropped</th></tr></thead><tbody></tbody></table>
<script>
async function refresh(){
  try{
    const r = await fetch('/stats.json'); const s = await r.json();
    const rows = Object.entries(s).map(([n,v]) => `<tr><td>${n}</td><td>${v.rate_hz.toFixed(1)}</td>` +
      `<td>${v.latency_ms_p50==null?'-':v.latency_ms_p50.toFixed(2)}</td>` +
      `<td>${v.latency_ms_p99==null?'-':v.latency_ms_p99.toFixed(2)}</td><td>${v.dropped}</td></tr>`);
    document.querySelector('#stats tbody').innerHTML = rows.join('');
  }catch(e){}
}
setInterval(refresh, 1000); refresh();
// the endless MJPEG streams start after the page has loaded, so the load event is not held up
window.addEventListener('load', () => {
  document.getElementById('overlay').src = '/overlay.mjpg';
  document.getElementById('render').src = '/render.mjpg';
});
</script></body></html>"""


class Preview:
    def __init__(self, port: int) -> None:
        self.frames: dict[str, bytes] = {}
        self.stats: dict[str, dict] = {}
        self.cond = threading.Condition()
        self.running = True
        preview = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def do_GET(self) -> None:
                if self.path == "/":
                    self._send(200, "text/html; charset=utf-8", PAGE)
                elif self.path == "/stats.json":
                    with preview.cond:
                        body = json.dumps(preview.stats).encode()
                    self._send(200, "application/json", body)
                elif self.path in ("/overlay.mjpg", "/render.mjpg", "/overlay.jpg", "/render.jpg"):
                    self._stream(self.path[1:].split(".")[0], self.path.endswith(".mjpg"))
                else:
                    self._send(404, "text/plain", b"not found")

            def _send(self, code: int, kind: str, body: bytes) -> None:
                self.send_response(code)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def _stream(self, name: str, forever: bool) -> None:
                if not forever:
                    with preview.cond:
                        preview.cond.wait_for(lambda: name in preview.frames or not preview.running, 5)
                        jpg = preview.frames.get(name, b"")
                    self._send(200 if jpg else 503, "image/jpeg", jpg)
                    return
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                last = None
                try:
                    while preview.running:
                        with preview.cond:
                            preview.cond.wait_for(lambda seen=last: preview.frames.get(name) is not seen or
                                                  not preview.running, 1.0)
                            jpg = preview.frames.get(name)
                        if jpg is None or jpg is last:
                            continue
                        last = jpg
                        self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: "
                                         + str(len(jpg)).encode() + b"\r\n\r\n" + jpg + b"\r\n")
                except (BrokenPipeError, ConnectionResetError):
                    return

        self.server = ThreadingHTTPServer(("127.0.0.1", port), Handler)
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()
        self._last_push = 0.0

    @property
    def address(self) -> str:
        host, port = self.server.server_address[:2]
        return f"http://{host}:{port}/"

    def push(self, overlay: np.ndarray | None, render: np.ndarray | None, max_fps: float = 30.0) -> None:
        now = time.monotonic()
        if now - self._last_push < 1.0 / max_fps:
            return
        self._last_push = now
        encoded = {}
        for name, img in (("overlay", overlay), ("render", render)):
            if img is not None:
                ok, jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
                if ok:
                    encoded[name] = jpg.tobytes()
        with self.cond:
            self.frames.update(encoded)
            self.cond.notify_all()

    def set_stats(self, node: str, stats: dict) -> None:
        with self.cond:
            self.stats[node] = stats

    def close(self) -> None:
        self.running = False
        with self.cond:
            self.cond.notify_all()
        self.server.shutdown()
        self.server.server_close()
