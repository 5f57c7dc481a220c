"""Recordings of a run's playback: the ``.viser`` file and the self-contained ``.html`` page
(:func:`export`), decoding them in Python (:func:`read_recording`, :func:`scene_at`) and serving
a ``.viser`` file with viser's client (:func:`serve_recording`).

A recording is viser's scene serializer output: a list of ``(time_s, message)`` pairs, where
``time_s`` is recording time (s from the first saved step) and the messages are viser's scene
messages (node creation, ``SetPositionMessage``, ``SetOrientationMessage``,
``SceneNodeUpdateMessage``, ...), zstd-compressed msgpack with the binary arrays appended.
viser's player applies, at each moment of its timeline, every message up to that time.
"""

from __future__ import annotations

import base64
import http.server
import os
import re
import socket
import threading
from pathlib import Path

import numpy as np

from jaxsim.errors import InputError
from jaxsim.load import LoadedModel
from jaxsim.runfile import RunFileError, atomic_write
from jaxsim.viewer.app import Viewer
from jaxsim.viewer.rollout import load_run, run_batch, run_model

__all__ = ["export", "free_port", "read_recording", "scene_at", "serve_recording"]


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _write(path: Path, data: bytes | str) -> Path:
    payload = data.encode() if isinstance(data, str) else data
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(payload))


def export(run, viser_path=None, html_path=None, *, model: str | None = None,
           rollout: int = 0, ghosts: int | None = None, loaded: LoadedModel | None = None,
           dark_mode: bool = False, environment_map: bool = True) -> dict[str, Path]:
    """Record the whole playback of a run: one frame per saved step, in real time.

    The scene (geometry, overlays, the first saved step) is the recording's start, at
    recording time 0. Saved step ``k`` is recorded at ``time[k] - time[0]`` (s) and holds only
    that step's updates: body poses, ghost poses, overlays and the time label, all computed
    from step ``k`` in one :meth:`Viewer.show_frame`, so at every recorded time the label, the
    robot and the overlays belong to the same simulation time.

    Args:
      run: path of a run file, or its arrays (then ``loaded`` or ``model`` gives the model).
      viser_path: write the ``.viser`` recording here.
      html_path: write a self-contained ``.html`` page playing it offline here.
      model: model overriding the run's ``model_xml``.
      rollout: the rollout recorded (batched runs).
      ghosts: other rollouts recorded as ghosts (batched runs; default min(B - 1, 7)).
      loaded: the compiled model of ``run`` given as arrays.
      dark_mode: dark page background for the HTML.
      environment_map: see :class:`Viewer`.

    Returns:
      ``{"viser": path, "html": path}`` for the files written. Files are written atomically.
    """
    if viser_path is None and html_path is None:
        raise InputError("export: give viser_path and/or html_path")
    if isinstance(run, (str, os.PathLike)):
        run, loaded = load_run(run, model)
    elif loaded is None:
        loaded = run_model(run, model)
    batch = run_batch(run)
    if ghosts is None:
        ghosts = min(batch - 1, 7) if batch else 0
    viewer = Viewer(run, loaded, host="127.0.0.1", port=free_port(), rollout=rollout,
                    ghosts=ghosts, environment_map=environment_map)
    try:
        serializers = {}
        with viewer.server.atomic():
            for kind, p in (("viser", viser_path), ("html", html_path)):
                if p is not None:
                    serializers[kind] = viewer.server.get_scene_serializer()
        t = viewer.rollout_data(viewer.rollout).time
        for k in range(1, viewer.num_frames):
            for ser in serializers.values():
                ser.insert_sleep(max(float(t[k] - t[k - 1]), 0.0))
            viewer.show_frame(k)
        out = {}
        if "viser" in serializers:
            out["viser"] = _write(Path(viser_path), serializers["viser"].serialize())
        if "html" in serializers:
            out["html"] = _write(Path(html_path), serializers["html"].as_html(dark_mode=dark_mode))
        return out
    finally:
        viewer.stop()


def _resolve_arrays(obj, buffers: list[np.ndarray]):
    """Replace viser's binary placeholders (``{"__binary_index": i, "dtype": ...}``) by arrays."""
    if isinstance(obj, dict):
        if "__binary_index" in obj and "dtype" in obj:
            return np.frombuffer(buffers[obj["__binary_index"]], dtype=np.dtype(obj["dtype"]))
        return {k: _resolve_arrays(v, buffers) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_resolve_arrays(v, buffers) for v in obj)
    return obj


def read_recording(source) -> dict:
    """Decode a ``.viser`` recording (path or bytes), or the one embedded in an exported HTML.

    Returns:
      ``{"durationSeconds": float, "messages": [(time_s, message_dict), ...],
      "viserVersion": str, "frames": [time_s, ...]}``. ``time_s`` is recording time in s;
      ``frames`` lists the distinct message times (the first is the initial scene). Arrays in
      messages (line points, mesh vertices, colours) are flat read-only NumPy arrays of their
      dtype (``points`` of line segments and arrows reshape to (N, 2, 3)).
    """
    import msgspec.msgpack
    import zstandard

    if isinstance(source, (bytes, bytearray)):
        data = bytes(source)
    else:
        path = Path(source)
        if path.suffix.lower() in (".html", ".htm"):
            m = re.search(r'__VISER_EMBED_DATA__="([A-Za-z0-9+/=]+)"', path.read_text())
            if not m:
                raise InputError(f"{path}: no embedded viser recording found")
            data = base64.b64decode(m.group(1))
        else:
            data = path.read_bytes()
    size = int.from_bytes(data[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=size)
    n = int.from_bytes(inner[:8], "little")
    payload = msgspec.msgpack.decode(inner[8:8 + n])
    buffers, offset = [], 8 + n
    for length in payload.pop("binaryBufferLengths", ()):
        offset += (8 - offset % 8) % 8  # each buffer starts 8-byte aligned
        buffers.append(inner[offset:offset + length])
        offset += length
    payload["messages"] = [(float(t), _resolve_arrays(m, buffers))
                           for t, m in payload["messages"]]
    payload["frames"] = sorted({t for t, _ in payload["messages"]})
    return payload


def scene_at(recording: dict, t: float) -> dict[str, dict]:
    """The scene a player shows at recording time ``t`` (s): every message up to ``t`` applied.

    Args:
      recording: from :func:`read_recording`.
      t: recording time, s (``recording["frames"][k]`` is saved step k's).

    Returns:
      node name -> its state: ``type`` (the creating message's, ``LabelMessage``), its
      properties (``text``, ``points``, ...) with later ``SceneNodeUpdateMessage`` updates,
      ``position`` (m, in the parent node's frame; default the origin), ``wxyz`` (default
      identity) and ``visible`` (default True). Removed nodes and their descendants are
      absent.
    """
    nodes: dict[str, dict] = {}
    for time_s, m in recording["messages"]:
        if time_s > t:
            break
        kind, name = m["type"], m.get("name")
        if name is None:
            continue
        if kind == "RemoveSceneNodeMessage":
            for key in [k for k in nodes if k == name or k.startswith(name.rstrip("/") + "/")]:
                del nodes[key]
        elif kind == "SetPositionMessage":
            nodes.setdefault(name, {})["position"] = np.asarray(m["position"], np.float64)
        elif kind == "SetOrientationMessage":
            nodes.setdefault(name, {})["wxyz"] = np.asarray(m["wxyz"], np.float64)
        elif kind == "SetSceneNodeVisibilityMessage":
            nodes.setdefault(name, {})["visible"] = bool(m["visible"])
        elif kind == "SceneNodeUpdateMessage":
            nodes.setdefault(name, {}).update(m["updates"])
        elif isinstance(m.get("props"), dict):  # a creation: a same-name node keeps its pose
            old = nodes.get(name, {})
            nodes[name] = {"type": kind, **m["props"],
                           "position": old.get("position", np.zeros(3)),
                           "wxyz": old.get("wxyz", np.array([1.0, 0.0, 0.0, 0.0])),
                           "visible": old.get("visible", True)}
    return nodes


def serve_recording(path, host: str = "0.0.0.0", port: int = 8080):
    """Serve viser's client and a ``.viser`` recording over HTTP (a background thread).

    Open ``http://localhost:PORT/?playbackPath=/recording.viser``. Returns the
    ``http.server.ThreadingHTTPServer`` (call ``shutdown()`` to stop); the port moves up when
    taken (up to ``port + 49``).
    """
    import viser

    path = Path(path)
    if not path.is_file():
        raise RunFileError(f"recording not found: {path}")
    client = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_bytes()
    recording = path.read_bytes()

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            route = self.path.split("?", 1)[0]
            if route in ("/", "/index.html"):
                body, ctype = client, "text/html; charset=utf-8"
            elif route == "/recording.viser":
                body, ctype = recording, "application/octet-stream"
            else:
                self.send_error(404)
                return
            self.send_response(200)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    for attempt in range(port, port + 50):
        try:
            httpd = http.server.ThreadingHTTPServer((host, attempt), Handler)
            break
        except OSError:
            continue
    else:
        raise OSError(f"no free port in {port}..{port + 49}")
    threading.Thread(target=httpd.serve_forever, daemon=True, name="jaxsim-viser-file").start()
    return httpd
