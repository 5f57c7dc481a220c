"""``jaxsim view``: serve a run file or a ``.viser`` recording, or export a run."""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np

from jaxsim.runfile import RunFileError
from jaxsim.viewer.app import Viewer
from jaxsim.viewer.export import export, serve_recording
from jaxsim.viewer.rollout import load_run

__all__ = ["view_command", "wait_for_interrupt"]


def view_command(run, model: str | None = None, port: int = 8080, export_path=None,
                 html_path=None, host: str = "0.0.0.0") -> int:
    """``jaxsim view``: export (and return) when ``export_path``/``html_path`` are given, else
    serve until Ctrl-C. A ``.viser`` file is served as a recording playback.

    Args:
      run: a ``.npz`` run file or a ``.viser`` recording.
      model: model overriding the run's ``model_xml``.
      port: the server's port (the next free one when taken).
      export_path: write a ``.viser`` recording here (:func:`jaxsim.viewer.export`).
      html_path: write a self-contained ``.html`` page here.
      host: the address served on.

    Returns:
      0 (errors raise :class:`jaxsim.runfile.RunFileError` / ``ModelError``).
    """
    if Path(run).suffix.lower() == ".viser":
        if export_path or html_path or model:
            raise RunFileError(f"{run}: a .viser recording is only played (no --model, "
                               "--export or --html)")
        httpd = serve_recording(run, host=host, port=port)
        print(f"jaxsim view: playing {run} at "
              f"http://localhost:{httpd.server_address[1]}/?playbackPath=/recording.viser "
              "(Ctrl-C to stop)", flush=True)
        try:
            wait_for_interrupt()
        finally:
            httpd.shutdown()
        return 0

    for p, ext in ((export_path, ".viser"), (html_path, ".html")):
        if p is not None and Path(p).suffix.lower() != ext:
            raise RunFileError(f"{p}: expected a {ext} file name")
    data, loaded = load_run(run, model)
    if export_path or html_path:
        written = export(data, export_path, html_path, loaded=loaded)
        T = np.asarray(data["time"]).shape[-1]
        for kind, p in written.items():
            print(f"jaxsim view: wrote {p} ({kind}, {T} frames, "
                  f"{p.stat().st_size / 1e6:.2f} MB)", file=sys.stderr)
        return 0
    viewer = Viewer(data, loaded, host=host, port=port)
    print(f"jaxsim view: serving {run} at {viewer.url} (Ctrl-C to stop)", flush=True)
    try:
        wait_for_interrupt()
    finally:
        viewer.stop()
    return 0


def wait_for_interrupt() -> None:
    """Block until Ctrl-C or SIGTERM (both end the server cleanly)."""
    import signal

    def on_term(*_):
        raise KeyboardInterrupt

    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_term) if main else None
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous)
