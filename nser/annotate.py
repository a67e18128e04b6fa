"""``python -m nser.annotate``: front/back labels for real frames with a car mask (paper §3.4).

For each frame of a run folder (``images/`` + ``masks/``, masks from YOLO or given), the user
marks the car's front; the mask is split by the projection rule
(:func:`nser.geometry.split.split_by_front_point`) and saved to ``parts/`` in the twin's format,
so annotated real frames train the splitter like twin frames.

Two modes, both headless-friendly:
- ``annotate.front_point=[x,y]`` (or ``annotate.points_file=CSV`` with ``image,x,y`` rows): no
  interaction, for scripts and tests;
- otherwise a small local web page (``http://127.0.0.1:<port>``; over SSH use
  ``ssh -L <port>:127.0.0.1:<port> host``): click the front of the car, the next frame appears.
"""

from __future__ import annotations

import html
import json
import logging
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
from omegaconf import DictConfig

from nser.core.errors import ConfigError, DataError
from nser.core.io import atomic_write_bytes
from nser.core.job import cli, to_container
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.geometry.split import split_by_front_point

log = logging.getLogger(__name__)


class Annotator:
    """Frames of one run folder and the writing of their part maps."""

    def __init__(self, run_dir: Path, overwrite: bool = False) -> None:
        self.run = Path(run_dir)
        if not (self.run / "images").is_dir() or not (self.run / "masks").is_dir():
            raise DataError(
                f"{self.run} must hold images/ and masks/ (car masks 0/255, e.g. from YOLO); it does not."
            )
        self.frames = sorted(
            p
            for p in (self.run / "images").iterdir()
            if p.suffix.lower() in (".jpg", ".jpeg", ".png")
        )
        if not self.frames:
            raise DataError(f"{self.run}/images holds no jpg or png frames.")
        (self.run / "parts").mkdir(exist_ok=True)
        self.overwrite = overwrite

    def mask(self, i: int) -> np.ndarray:
        p = self.run / "masks" / f"{self.frames[i].stem}.png"
        m = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if m is None:
            raise DataError(
                f"mask {p} is missing or unreadable; every frame needs a car mask (0/255 PNG)."
            )
        return m > 0

    def part_path(self, i: int) -> Path:
        return self.run / "parts" / f"{self.frames[i].stem}.png"

    def done(self, i: int) -> bool:
        return self.part_path(i).is_file() and not self.overwrite

    def annotate(self, i: int, front_xy: tuple[float, float]) -> np.ndarray:
        part = split_by_front_point(self.mask(i), front_xy)
        ok, buf = cv2.imencode(".png", part)
        atomic_write_bytes(self.part_path(i), buf.tobytes())
        return part

    def overlay_png(self, i: int) -> bytes:
        img = cv2.imread(str(self.frames[i]))
        m = self.mask(i)
        over = img.copy()
        over[m] = (0.5 * over[m] + (0, 110, 0)).astype(np.uint8)
        if self.part_path(i).is_file():
            part = cv2.imread(str(self.part_path(i)), cv2.IMREAD_UNCHANGED)
            over[part == PART_FRONT] = (0.5 * img[part == PART_FRONT] + (0, 0, 127)).astype(
                np.uint8
            )
            over[part == PART_BACK] = (0.5 * img[part == PART_BACK] + (127, 0, 0)).astype(np.uint8)
        return cv2.imencode(".png", over)[1].tobytes()


PAGE = """<!doctype html><html><head><meta charset="utf-8"><title>nser annotate</title>
<style>body{font-family:sans-serif;margin:1em}img{max-width:95vw;cursor:crosshair;border:1px solid #888}</style></head>
<body><h3>Click the FRONT of the car — frame <span id="i"></span> / %(n)d</h3>
<p>%(run)s — green: car mask; after a click, red = front, blue = back.
<button onclick="go(-1)">previous</button> <button onclick="go(1)">skip</button></p>
<img id="f"><script>
let i=%(start)d, n=%(n)d;
function show(){document.getElementById('i').textContent=i+1;document.getElementById('f').src='/frame/'+i+'.png?'+Date.now();}
function go(d){i=Math.min(Math.max(i+d,0),n-1);show();}
document.getElementById('f').onclick=function(e){const r=this.getBoundingClientRect();
 const x=(e.clientX-r.left)*this.naturalWidth/r.width, y=(e.clientY-r.top)*this.naturalHeight/r.height;
 fetch('/annotate',{method:'POST',headers:{'Content-Type':'application/json'},body:JSON.stringify({i:i,x:x,y:y})})
 .then(r=>r.json()).then(d=>{ if(d.next>=n){document.body.innerHTML='<h3>All '+n+' frames annotated.</h3>';} else {i=d.next;show();}});};
show();</script></body></html>"""


def make_server(ann: Annotator, host: str, port: int) -> ThreadingHTTPServer:
    """The annotation web page over ``ann`` (bind to localhost; reach it over SSH with -L)."""

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args: Any) -> None:  # quiet
            pass

        def _send(self, code: int, body: bytes, ctype: str) -> None:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:  # noqa: N802
            if self.path in ("/", "/index.html"):
                start = next((k for k in range(len(ann.frames)) if not ann.done(k)), 0)
                page = PAGE % {
                    "n": len(ann.frames),
                    "run": html.escape(str(ann.run)),
                    "start": start,
                }
                return self._send(200, page.encode(), "text/html; charset=utf-8")
            if self.path.startswith("/frame/"):
                try:
                    i = int(self.path.split("/")[2].split(".")[0])
                    return self._send(200, ann.overlay_png(i), "image/png")
                except (ValueError, IndexError):
                    return self._send(404, b"no such frame", "text/plain")
            self._send(404, b"not found", "text/plain")

        def do_POST(self) -> None:  # noqa: N802
            if self.path != "/annotate":
                return self._send(404, b"not found", "text/plain")
            try:
                d = json.loads(self.rfile.read(int(self.headers.get("Content-Length", 0))))
                i = int(d["i"])
                ann.annotate(i, (float(d["x"]), float(d["y"])))
            except (ValueError, KeyError, IndexError, DataError) as exc:
                return self._send(400, json.dumps({"error": str(exc)}).encode(), "application/json")
            nxt = next(
                (k for k in range(i + 1, len(ann.frames)) if not ann.done(k)), len(ann.frames)
            )
            self._send(
                200,
                json.dumps({"saved": ann.part_path(i).name, "next": nxt}).encode(),
                "application/json",
            )

    return ThreadingHTTPServer((host, port), Handler)


def run(cfg: DictConfig, out: Path) -> dict:
    a = to_container(cfg)["annotate"]
    if not a.get("source"):
        raise ConfigError(
            "annotate.source is not set: give the run folder with images/ and masks/ (annotate.source=DIR)."
        )
    ann = Annotator(Path(a["source"]), bool(a.get("overwrite", False)))
    fp, pf = a.get("front_point"), a.get("points_file")
    if fp is not None or pf:
        if pf:
            table = pd.read_csv(pf)
            missing = {"image", "x", "y"} - set(table.columns)
            if missing:
                raise DataError(
                    f"points file {pf} lacks the columns {sorted(missing)} (needs image,x,y)."
                )
            points = {Path(str(r.image)).stem: (float(r.x), float(r.y)) for r in table.itertuples()}
        else:
            if len(fp) != 2:
                raise ConfigError(f"annotate.front_point={fp!r} must be [x, y] in pixels.")
            points = None
        written = 0
        for i, f in enumerate(ann.frames):
            if ann.done(i):
                continue
            xy = tuple(fp) if points is None else points.get(f.stem)
            if xy is None:
                continue
            ann.annotate(i, xy)
            written += 1
        return {
            "mode": "batch",
            "frames": len(ann.frames),
            "written": written,
            "parts_dir": str(ann.run / "parts"),
        }
    server = make_server(ann, str(a["host"]), int(a["port"]))
    url = f"http://{a['host']}:{server.server_address[1]}/"
    print(
        f"\nAnnotate {len(ann.frames)} frames at {url}  (over SSH: ssh -L {a['port']}:127.0.0.1:{a['port']} <host>). Ctrl-C to stop.\n",
        flush=True,
    )
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        thread.join()
    except KeyboardInterrupt:
        pass
    finally:
        server.shutdown()
    return {
        "mode": "web",
        "frames": len(ann.frames),
        "annotated": sum(ann.done(i) for i in range(len(ann.frames))),
    }


def main() -> Any:
    return cli("annotate", run)


if __name__ == "__main__":
    main()
