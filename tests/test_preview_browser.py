"""The live preview as a person sees it: the launched graph, its page in headless Chromium."""

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import cv2
import numpy as np
import pytest

from tests.chromium import Chromium
from tests.conftest import ROOT

pytestmark = pytest.mark.slow

STATE = """(() => {
  const img = id => document.getElementById(id);
  if (!img('overlay') || !img('render')) return null;  // still loading
  const rows = [...document.querySelectorAll('#stats tbody tr')].map(r => [...r.cells].map(c => c.textContent));
  return {overlay: [img('overlay').naturalWidth, img('overlay').naturalHeight],
          render: [img('render').naturalWidth, img('render').naturalHeight], rows,
          external: [...document.querySelectorAll('[src],[href]')].map(e => e.src || e.href)
                      .filter(u => !u.startsWith(location.origin))};
})()"""

# a fingerprint of the overlay picture the page shows now (it is same-origin, so a canvas may read it)
FINGERPRINT = """(() => {
  const img = document.getElementById('overlay'), c = document.createElement('canvas');
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext('2d'); g.drawImage(img, 0, 0);
  const d = g.getImageData(0, 0, c.width, c.height).data;
  let h = 0; for (let i = 0; i < d.length; i += 61) h = (h * 31 + d[i]) >>> 0;
  return h;
})()"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(fn, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        last = fn()
        if last:
            return last
        time.sleep(0.2)
    pytest.fail(f"{what} within {timeout} s (last: {last})")


def test_live_preview_shows_overlay_character_and_node_rates(tmp_path):
    port = _free_port()
    url = f"http://127.0.0.1:{port}/"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    graph = subprocess.Popen([sys.executable, "-m", "launch", "full_body.yaml", f"out:={tmp_path}", f"preview:={port}",
                              "realtime:=true", "frames:=450", "--quiet"], cwd=ROOT, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    chrome = None
    try:
        def page_up() -> bool:
            try:
                return urllib.request.urlopen(url, timeout=1).status == 200
            except OSError:
                return False

        _wait_for(page_up, 60, "the preview page did not answer")
        chrome = Chromium()
        chrome.open(url)

        def live():
            s = chrome.evaluate(STATE)
            if s is None:
                return None
            names = {r[0]: r for r in s["rows"]}
            ok = s["overlay"] == [640, 480] and s["render"] == [640, 480] and "skeleton" in names \
                and float(names["skeleton"][1]) > 5
            return s if ok else None

        state = _wait_for(live, 30, "Chromium did not show both streams and the node rates")
        assert state["external"] == []  # no external assets
        assert {"capture", "segment", "components", "skeleton"} <= {r[0] for r in state["rows"]}
        first = chrome.evaluate(FINGERPRINT)
        _wait_for(lambda: chrome.evaluate(FINGERPRINT) != first, 5, "the overlay picture did not change (not live)")
        png = chrome.screenshot()
        (tmp_path / "preview.png").write_bytes(png)  # what a person sees, kept with the test run
        shot = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        hsv = cv2.cvtColor(shot, cv2.COLOR_BGR2HSV)
        left, right = hsv[:, : shot.shape[1] // 2], hsv[:, shot.shape[1] // 2:]
        assert np.count_nonzero(left[..., 1] > 150) > 2000  # the fabrics in the overlay
        assert np.count_nonzero(right[..., 2] > 60) > 20000  # the lit character and its ground
    finally:
        if chrome is not None:
            chrome.close()
        if graph.poll() is None:
            graph.send_signal(signal.SIGINT)
        out = graph.communicate(timeout=30)[0]
    assert graph.returncode in (0, 130) and "Traceback" not in out, out[-3000:]  # 130: stopped by our Ctrl-C
