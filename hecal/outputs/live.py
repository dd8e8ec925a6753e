"""The live page: the camera's latest frame with the detected features drawn, and what hecal says
about it, served on 127.0.0.1 by the standard library's HTTP server in a background thread.

:class:`LivePage` holds the newest frame (JPEG) and a status (plain JSON) that whoever grabs the
frames updates (:meth:`LivePage.show_frame`, :meth:`LivePage.update`); :class:`LiveServer` serves

* ``/``: one self-contained HTML page (no external files) that fetches each new frame as it
  arrives (at most :data:`PAGE_MAX_HZ` a second) and counts the frames it showed, and polls the status every 0.2 s;
* ``/frame.jpg``: the newest frame (503 until there is one), its number in ``X-Frame-Seq``;
  ``?after=N`` waits up to :data:`FRAME_WAIT_S` for a newer one than frame N;
* ``/status.json``: the status: ``seq`` (frame number), ``ready`` and ``verdict`` (the start-view
  check in words), ``features`` / ``total``, ``flange`` (the flange pose in the base: mm and deg,
  or null), ``frames_per_s`` (frames measured per second over the last :data:`RATE_WINDOW_S`),
  ``lines`` (the last progress lines), ``panel`` (the job's own entries, e.g. the next
  instruction and the predicted accuracy), ``beeps`` (a count: the page beeps when it grows).

Frames: ``image`` ``(H, W)`` grey or ``(H, W, 3)`` BGR uint8; feature points in px of that image.
"""

from __future__ import annotations

import html
import json
import math
import threading
import time
from collections import deque
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs

import cv2
import numpy as np

from hecal.errors import BadInputError
from hecal.geometry.se3 import pose_vector_from_transform

#: The page asks for a new frame at most this often (Hz).
PAGE_MAX_HZ = 15.0
#: The frame rate in the status is measured over this many seconds.
RATE_WINDOW_S = 2.0
#: ``/frame.jpg?after=N`` waits up to this long (s) for a frame numbered above N.
FRAME_WAIT_S = 1.0
#: Progress lines kept for the page.
KEPT_LINES = 12
JPEG_QUALITY = 80
READY_BGR, NOT_READY_BGR, OUTLINE_BGR = (60, 200, 60), (0, 140, 255), (255, 120, 0)


def draw_features(image: np.ndarray, image_points: np.ndarray | None, ready: bool,
                  outline: np.ndarray | None = None) -> np.ndarray:
    """A BGR copy of ``image`` with the detected features (``(K, 2)`` px) circled and their hull
    outlined: green when the view is ready, orange otherwise; ``outline`` ``(4, 2)`` px, where the
    board should appear (the next view), in blue."""
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    if outline is not None:
        width = max(2, round(min(out.shape[:2]) / 200))
        cv2.polylines(out, [np.round(np.asarray(outline, dtype=float)).astype(np.int32).reshape(-1, 1, 2)], True,
                      OUTLINE_BGR, width, cv2.LINE_AA)
    if image_points is None or len(image_points) == 0:
        return out
    colour = READY_BGR if ready else NOT_READY_BGR
    radius = max(2, round(min(out.shape[:2]) / 160))
    points = np.asarray(image_points, dtype=np.float32).reshape(-1, 2)
    for u, v in points:
        cv2.circle(out, (round(float(u)), round(float(v))), radius, colour, max(1, radius // 2), cv2.LINE_AA)
    if len(points) >= 3:
        hull = cv2.convexHull(points).astype(np.int32)
        cv2.polylines(out, [hull], True, colour, max(1, radius // 2), cv2.LINE_AA)
    return out


def flange_entry(gripper2base: np.ndarray | None) -> dict | None:
    """The flange pose ``(4, 4)`` (m) as the page shows it: ``x_mm .. z_mm``, the rotation vector
    ``rx_deg .. rz_deg`` (the pendant's form), or None."""
    if gripper2base is None:
        return None
    v = pose_vector_from_transform(np.asarray(gripper2base, dtype=float))
    keys = ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")
    return dict(zip(keys, [float(a * 1e3) for a in v[:3]] + [float(math.degrees(a)) for a in v[3:]], strict=True))


class LivePage:
    """The newest frame and status of a live view; thread-safe (one writer, many readers)."""

    def __init__(self, title: str = "hecal view"):
        self.title = title
        self._lock = threading.Lock()
        self._new_frame = threading.Condition(self._lock)
        self._jpeg: bytes | None = None
        self._times: deque = deque()
        self._status = {"seq": 0, "ready": False, "verdict": "waiting for the first frame", "features": 0,
                        "total": 0, "flange": None, "frames_per_s": 0.0, "lines": [], "panel": {}, "beeps": 0}

    def show_frame(self, image: np.ndarray, image_points: np.ndarray | None, ready: bool, verdict: str,
                   total: int = 0, gripper2base: np.ndarray | None = None, outline: np.ndarray | None = None) -> int:
        """Publish a frame with its features drawn (and ``outline``, :func:`draw_features`) and the
        verdict; returns the frame's number."""
        ok, jpeg = cv2.imencode(".jpg", draw_features(image, image_points, ready, outline),
                                [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        now = time.monotonic()
        with self._lock:
            self._times.append(now)
            while self._times and now - self._times[0] > RATE_WINDOW_S:
                self._times.popleft()
            rate = (len(self._times) - 1) / (self._times[-1] - self._times[0]) if len(self._times) > 1 else 0.0
            if ok:
                self._jpeg = jpeg.tobytes()
            seq = self._status["seq"] + 1
            self._status.update(seq=seq, ready=bool(ready), verdict=str(verdict),
                                features=0 if image_points is None else len(image_points), total=int(total),
                                flange=flange_entry(gripper2base), frames_per_s=float(rate))
            self._new_frame.notify_all()
        return seq

    def update(self, **panel) -> None:
        """Set entries of the job's panel (shown under the verdict, in the order first set); None removes one."""
        with self._lock:
            current = dict(self._status["panel"])
            for key, value in panel.items():
                if value is None:
                    current.pop(key, None)
                else:
                    current[key] = value
            self._status["panel"] = current

    def say(self, line: str, beep: bool = False) -> None:
        """Add a progress line (the last :data:`KEPT_LINES` are shown); ``beep`` also beeps on the page."""
        with self._lock:
            self._status["lines"] = (self._status["lines"] + [str(line)])[-KEPT_LINES:]
            if beep:
                self._status["beeps"] += 1

    def status(self) -> dict:
        with self._lock:
            return json.loads(json.dumps(self._status))

    def jpeg(self, after: int = -1, wait_s: float = 0.0) -> tuple[bytes | None, int]:
        """``(jpeg, seq)`` of the newest frame, waiting up to ``wait_s`` for one numbered above ``after``."""
        with self._new_frame:
            self._new_frame.wait_for(lambda: self._status["seq"] > after, timeout=wait_s)
            return self._jpeg, self._status["seq"]


class _Handler(BaseHTTPRequestHandler):
    page: LivePage  # set on the subclass made per server

    def do_GET(self):  # noqa: N802 - http.server's name
        path, _, query = self.path.partition("?")
        if path in ("/", "/index.html"):
            self._send(HTTPStatus.OK, "text/html; charset=utf-8", page_html(self.page.title).encode("utf-8"))
        elif path == "/status.json":
            self._send(HTTPStatus.OK, "application/json", json.dumps(self.page.status()).encode("utf-8"))
        elif path == "/frame.jpg":
            after = parse_qs(query).get("after", ["-1"])[0]
            jpeg, seq = self.page.jpeg(int(after) if after.lstrip("-").isdigit() else -1, FRAME_WAIT_S)
            if jpeg is None:
                self._send(HTTPStatus.SERVICE_UNAVAILABLE, "text/plain", b"no frame yet")
            else:
                self._send(HTTPStatus.OK, "image/jpeg", jpeg, {"X-Frame-Seq": str(seq)})
        else:
            self._send(HTTPStatus.NOT_FOUND, "text/plain", b"not found: the page is at /")

    def _send(self, code, content_type: str, body: bytes, headers: dict | None = None) -> None:
        try:
            self.send_response(code)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            for key, value in (headers or {}).items():
                self.send_header(key, value)
            self.end_headers()
            self.wfile.write(body)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the browser went away mid-answer

    def log_message(self, format, *args):  # noqa: A002 - http.server's signature
        return None  # no line per request on the terminal


class LiveServer:
    """:class:`LivePage` served on ``127.0.0.1:port`` (0: any free port) from a daemon thread.

    ``with LiveServer(page, 8765) as server: print(server.url)``; the port in use is one
    :class:`BadInputError` saying to give another.
    """

    def __init__(self, page: LivePage, port: int = 0, host: str = "127.0.0.1"):
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise BadInputError(f"--port {port!r}: give a port number from 1 to 65535, or 0 for any free port")
        handler = type("LiveHandler", (_Handler,), {"page": page})
        try:
            self._server = ThreadingHTTPServer((host, port), handler)
        except OSError as exc:
            raise BadInputError(f"cannot serve the live view on {host}:{port} ({exc.strerror or exc}): give another "
                                "--port, or --port 0 for any free one") from None
        self._server.daemon_threads = True
        self.page = page
        self.host, self.port = host, int(self._server.server_address[1])
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.1},
                                        name="hecal-live-view", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5)

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def page_html(title: str) -> str:
    """The live page (HTML with its script and style inline)."""
    return _PAGE.replace("{{TITLE}}", html.escape(title)).replace("{{MIN_MS}}", str(round(1000 / PAGE_MAX_HZ)))


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{{TITLE}}</title>
<style>
body { font-family: sans-serif; margin: 12px; background: #fafafa; color: #222; }
#frame { max-width: 100%; height: auto; border: 1px solid #999; background: #ddd; }
#verdict { font-size: 1.3em; font-weight: bold; margin: 8px 0; }
#verdict.ready { color: #1a7f1a; } #verdict.not-ready { color: #b35900; }
#panel div { font-size: 1.15em; margin: 4px 0; } #panel b { display: inline-block; min-width: 11em; }
#lines { font-family: monospace; white-space: pre-wrap; color: #444; }
.small { color: #666; font-size: 0.9em; }
</style></head>
<body>
<h1>{{TITLE}}</h1>
<div id="verdict" class="not-ready">waiting for hecal</div>
<div id="panel"></div>
<img id="frame" alt="the camera's latest frame">
<div class="small">frame <span id="seq">-</span>, <span id="features">0</span> features;
measured <span id="rate">0</span> frames/s; this page showed <span id="shown">0</span> frames
(<span id="page-rate">0</span> frames/s), the last one frame <span id="shown-seq">-</span></div>
<div id="flange" class="small"></div>
<h3>recent verdicts</h3><ol id="history" class="small"></ol>
<div id="lines"></div>
<script>
"use strict";
const img = document.getElementById("frame");
let shown = 0, seq = -1, beeps = null, lastVerdict = null;
const loads = [];
function setText(id, text) { document.getElementById(id).textContent = text; }
async function nextFrame() {
  const began = performance.now();
  try {
    const answer = await fetch("frame.jpg?after=" + seq, {cache: "no-store"});
    const number = parseInt(answer.headers.get("X-Frame-Seq") || "-1", 10);
    if (answer.ok && number > seq) {
      const old = img.src;
      img.src = URL.createObjectURL(await answer.blob());
      if (old.startsWith("blob:")) URL.revokeObjectURL(old);
      seq = number; shown += 1;
      const now = performance.now(); loads.push(now);
      while (loads.length > 1 && now - loads[0] > 2000) loads.shift();
      setText("shown", shown); setText("shown-seq", seq);
      if (loads.length > 1) setText("page-rate", ((loads.length - 1) * 1000 / (now - loads[0])).toFixed(1));
    }
  } catch (e) { await new Promise(r => setTimeout(r, 300)); }
  setTimeout(nextFrame, Math.max(0, {{MIN_MS}} - (performance.now() - began)));
}
function beep() {
  try {
    const audio = new (window.AudioContext || window.webkitAudioContext)();
    const osc = audio.createOscillator(); osc.frequency.value = 880; osc.connect(audio.destination);
    osc.start(); osc.stop(audio.currentTime + 0.15);
  } catch (e) { /* no sound here */ }
}
function show(s) {
  const v = document.getElementById("verdict");
  v.textContent = s.verdict; v.className = s.ready ? "ready" : "not-ready";
  setText("seq", s.seq); setText("features", s.total ? s.features + " of " + s.total : s.features);
  setText("rate", s.frames_per_s.toFixed(1));
  const f = s.flange;
  setText("flange", f ? "flange in the base: " + [f.x_mm, f.y_mm, f.z_mm].map(a => a.toFixed(1)).join(", ")
    + " mm; rotation vector " + [f.rx_deg, f.ry_deg, f.rz_deg].map(a => a.toFixed(1)).join(", ") + " deg" : "");
  const panel = document.getElementById("panel"); panel.replaceChildren();
  for (const [key, value] of Object.entries(s.panel)) {
    const row = document.createElement("div"), name = document.createElement("b");
    name.textContent = key + ":"; row.append(name, " " + value); panel.append(row);
  }
  setText("lines", s.lines.join("\\n"));
  const kind = s.verdict.replace(/[0-9][0-9.]*/g, "#");  // a new entry when the words change, not the figures
  if (kind !== lastVerdict) {
    lastVerdict = kind;
    const item = document.createElement("li");
    item.textContent = new Date().toLocaleTimeString() + " (frame " + s.seq + "): " + s.verdict;
    const history = document.getElementById("history"); history.prepend(item);
    while (history.children.length > 6) history.lastChild.remove();
  }
  if (beeps !== null && s.beeps > beeps) beep();
  beeps = s.beeps;
}
async function poll() {
  try {
    const answer = await fetch("status.json", {cache: "no-store"});
    show(await answer.json());
  } catch (e) {
    const v = document.getElementById("verdict");
    v.textContent = "hecal is not answering: is it still running?"; v.className = "not-ready";
  }
  setTimeout(poll, 200);
}
poll(); nextFrame();
</script>
</body></html>
"""
