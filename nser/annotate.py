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

from nser.app.job import cli, to_container
from nser.core.errors import ConfigError, DataError
from nser.core.io import atomic_write_bytes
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

    def index(self, i: object) -> int:
        """``i`` as a frame index, or ConfigError (no negative indices: -1 is not 'the last')."""
        if isinstance(i, bool) or not isinstance(i, int | float | str):
            raise ConfigError(
                f"frame index {i!r} must be an integer in [0, {len(self.frames) - 1}]."
            )
        try:
            k = int(i)
        except ValueError:
            k = None
        if k is None or k != float(i) or not 0 <= k < len(self.frames):
            raise ConfigError(
                f"frame index {i!r} must be an integer in [0, {len(self.frames) - 1}]."
            )
        return k

    def front_point(self, i: int, front_xy: object) -> tuple[float, float]:
        """A finite front point inside frame ``i`` (pixels), or ConfigError naming it."""
        h, w = self.mask(i).shape
        try:
            x, y = (float(v) for v in front_xy)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            x = y = float("nan")
        if isinstance(front_xy, str) or not (0 <= x <= w and 0 <= y <= h):
            raise ConfigError(
                f"front point {front_xy!r} of frame {self.frames[i].name} must be two finite "
                f"pixel coordinates inside the {w}×{h} image."
            )
        return x, y

    def annotate(self, i: int, front_xy: tuple[float, float]) -> np.ndarray:
        i = self.index(i)
        front_xy = self.front_point(i, front_xy)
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


MAX_BODY = 4096  # bytes of a POST body ({"i": .., "x": .., "y": ..} is ~40)


def make_server(ann: Annotator, host: str, port: int) -> ThreadingHTTPServer:
    """The annotation web page over ``ann`` (bind to localhost; reach it over SSH with -L).

    Requests must name this server in ``Host`` (and, when sent, ``Origin``): another web site
    open in the browser cannot post labels (nor read frames through DNS rebinding). Every error
    is a JSON reply; the handler never dies on a bad request."""

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args: Any) -> None:  # quiet
            pass

        def _send(self, code: int, body: bytes, ctype: str) -> None:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("X-Content-Type-Options", "nosniff")
            self.end_headers()
            self.wfile.write(body)

        def _json(self, code: int, doc: dict) -> None:
            self._send(code, json.dumps(doc).encode(), "application/json")

        def _error(self, code: int, msg: str) -> None:
            self._json(code, {"error": msg})

        def _trusted(self) -> bool:
            """Host (and Origin, when given) name this machine's loopback or the bound host, on
            any port (an SSH tunnel may use another local port); else answer 403."""
            from urllib.parse import urlsplit

            names = {str(host).lower(), "127.0.0.1", "localhost", "::1"}
            hostname = urlsplit(f"//{self.headers.get('Host', '')}").hostname
            if hostname not in names:
                self._error(403, "unexpected Host header; open the page at its printed address.")
                return False
            origin = self.headers.get("Origin")
            if origin is not None:
                o = urlsplit(origin)
                if o.scheme != "http" or o.hostname not in names:
                    self._error(403, f"requests from {origin} are not accepted.")
                    return False
            return True

        def do_GET(self) -> None:  # noqa: N802
            try:
                if not self._trusted():
                    return None
                if self.path in ("/", "/index.html"):
                    start = next((k for k in range(len(ann.frames)) if not ann.done(k)), 0)
                    page = PAGE % {
                        "n": len(ann.frames),
                        "run": html.escape(str(ann.run)),
                        "start": start,
                    }
                    return self._send(200, page.encode(), "text/html; charset=utf-8")
                if self.path.startswith("/frame/"):
                    name = self.path.split("?")[0].split("/")[2]
                    if not name.endswith(".png") or not name[:-4].isdigit():
                        return self._error(404, f"no frame {name!r}")
                    i = ann.index(int(name[:-4]))
                    return self._send(200, ann.overlay_png(i), "image/png")
                self._error(404, "not found")
            except (ConfigError, DataError, IndexError) as exc:
                self._error(404, " ".join(str(exc).split()))
            except Exception as exc:  # noqa: BLE001 - a bad request never kills the page
                log.exception("annotate: GET %s failed", self.path)
                self._error(500, f"{type(exc).__name__}: {exc}")

        def _body(self) -> Any:
            """The JSON body, or None after an error reply (size, type, syntax)."""
            if self.headers.get_content_type() != "application/json":
                self._error(415, "send the annotation as application/json.")
                return None
            try:
                n = int(self.headers.get("Content-Length", ""))
            except ValueError:
                self._error(411, "a Content-Length header is required.")
                return None
            if not 0 < n <= MAX_BODY:
                self._error(413, f"the body must hold 1 to {MAX_BODY} bytes (got {n}).")
                return None
            try:
                d = json.loads(self.rfile.read(n), parse_constant=_no_constant)
            except (ValueError, UnicodeDecodeError) as exc:
                self._error(400, f"the body is not valid JSON ({exc}).")
                return None
            if not isinstance(d, dict) or not {"i", "x", "y"} <= set(d):
                self._error(400, 'the body must be a JSON object {"i": frame, "x": px, "y": px}.')
                return None
            return d

        def do_POST(self) -> None:  # noqa: N802
            try:
                if not self._trusted():
                    return None
                if self.path != "/annotate":
                    return self._error(404, "not found")
                d = self._body()
                if d is None:
                    return None
                for k in ("x", "y"):
                    if isinstance(d[k], bool) or not isinstance(d[k], int | float):
                        return self._error(400, f"{k}={d[k]!r} must be a number (pixels).")
                try:
                    i = ann.index(d["i"])
                    ann.annotate(i, (d["x"], d["y"]))
                except (ConfigError, DataError) as exc:
                    return self._error(400, " ".join(str(exc).split()))
                nxt = next(
                    (k for k in range(i + 1, len(ann.frames)) if not ann.done(k)),
                    len(ann.frames),
                )
                self._json(200, {"saved": ann.part_path(i).name, "next": nxt})
            except Exception as exc:  # noqa: BLE001 - a bad request never kills the page
                log.exception("annotate: POST %s failed", self.path)
                self._error(500, f"{type(exc).__name__}: {exc}")

    return ThreadingHTTPServer((host, port), Handler)


def _no_constant(name: str) -> float:
    """JSON NaN / Infinity are not numbers a click can give."""
    raise ValueError(f"{name} is not allowed")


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
            try:
                table = pd.read_csv(pf)
            except (OSError, ValueError) as exc:  # missing, empty or not a CSV
                raise DataError(
                    f"annotate.points_file {pf} cannot be read as a CSV with image,x,y rows ({exc})."
                ) from exc
            missing = {"image", "x", "y"} - set(table.columns)
            if missing:
                raise DataError(
                    f"points file {pf} lacks the columns {sorted(missing)} (needs image,x,y)."
                )
            points = {Path(str(r.image)).stem: (float(r.x), float(r.y)) for r in table.itertuples()}
        else:  # (a list of two finite numbers: nser.app.schema; inside each frame: below)
            points = None
        todo = []  # every point checked before any part map is written
        for i, f in enumerate(ann.frames):
            if ann.done(i):
                continue
            xy = tuple(fp) if points is None else points.get(f.stem)
            if xy is None:
                continue
            try:
                todo.append((i, ann.front_point(i, xy)))
            except ConfigError as exc:
                key = "annotate.front_point" if points is None else f"annotate.points_file {pf}"
                raise ConfigError(f"{key}: {exc}") from exc
        for i, xy in todo:
            ann.annotate(i, xy)
        written = len(todo)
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
