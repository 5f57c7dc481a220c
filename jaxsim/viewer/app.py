"""The :class:`Viewer`: a viser server showing one run file, composed of the scene
(:mod:`~jaxsim.viewer.scene`), overlays (:mod:`~jaxsim.viewer.overlays`), ghosts
(:mod:`~jaxsim.viewer.ghosts`), the playback clock (:mod:`~jaxsim.viewer.playback`) and the GUI
panel (:mod:`~jaxsim.viewer.gui`)."""

from __future__ import annotations

import contextlib
import io
import threading

import mujoco
import numpy as np

from jaxsim.load import LoadedModel
from jaxsim.viewer.ghosts import Ghosts, ghost_indices, metric_ranks
from jaxsim.viewer.gui import GuiActions, GuiStart, ViewerGui
from jaxsim.viewer.overlays import Overlays
from jaxsim.viewer.playback import Player
from jaxsim.viewer.rollout import RolloutCache, RolloutData, rollout_metrics, run_batch
from jaxsim.viewer.scene import (add_body_tree, add_terrain, body_node_name, camera_pose,
                                 robot_body_ids)

__all__ = ["Viewer", "quiet"]


@contextlib.contextmanager
def quiet(on: bool = True):
    """Silence stdout (viser's banner and "Server stopped" lines) while ``on``."""
    if not on:
        yield
        return
    with contextlib.redirect_stdout(io.StringIO()):
        yield


class Viewer:
    """A viser scene of one run file: geometry added once, poses and overlays per frame.

    Args:
      run: arrays from :func:`load_run` / :func:`jaxsim.runfile.read_run`.
      loaded: the compiled model (:class:`jaxsim.load.LoadedModel`).
      server: a ``viser.ViserServer`` to draw into; by default one is started on ``host``:``port``
        (viser moves to the next free port when taken: see :attr:`port`).
      verbose: let viser log to stdout.
      rollout: the rollout shown first (batched runs).
      ghosts: number of other rollouts shown as ghosts at start (batched runs).
      environment_map: image-based lighting from viser's built-in HDRI (embedded in its client,
        no download). Off: the default lights only, much cheaper on software WebGL.

    Attributes:
      server: the ``viser.ViserServer``.
      mjm: the compiled ``mujoco.MjModel``.
      bodies: body name -> scene handle of that body's frame (``/robot/b07_l_shank``), whose
        ``position``/``wxyz`` are the body's world pose (m, wxyz) at the current frame.
      robot: the robot's nodes under ``/robot`` (:class:`jaxsim.viewer.scene.BodyTree`).
      terrain: the world geoms' nodes (:class:`jaxsim.viewer.scene.TerrainNodes`).
      hidden_geoms: handles of the geoms of groups 3-5 (terrain and robot; see
        :meth:`show_hidden_geoms`).
      overlays: the overlay nodes (:class:`jaxsim.viewer.overlays.Overlays`).
      ghosts: the ghost rollouts shown (:class:`jaxsim.viewer.ghosts.Ghosts`).
      player: the playback clock (:class:`jaxsim.viewer.playback.Player`; ``speed``, ``loop``).
      gui: the GUI widgets (:class:`jaxsim.viewer.gui.ViewerGui`; ``gui.frame_slider.value =
        k`` shows frame k as a browser would).
      metrics: :func:`rollout_metrics` of a batched run ({} for an unbatched one).
      num_frames, batch: T and B (B = 0 for an unbatched run).
      frame, rollout: the frame and rollout shown.
    """

    def __init__(self, run: dict, loaded: LoadedModel, *, server=None, host: str = "0.0.0.0",
                 port: int = 8080, verbose: bool = False, rollout: int = 0, ghosts: int = 0,
                 environment_map: bool = True):
        import viser

        self.run = run
        self.loaded = loaded
        self.mjm = mjm = loaded.mjmodel
        self._owns_server = server is None
        self._verbose = verbose
        if server is None:
            with quiet(not verbose):  # viser prints its banner whatever `verbose` says
                server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.server = server
        self.scene = server.scene
        self._lock = threading.RLock()

        self.batch = run_batch(run)
        self.num_frames = int(np.asarray(run["qpos"]).shape[-2])
        self._rollouts = RolloutCache(run, mjm)
        self.metrics = rollout_metrics(run, mjm) if self.batch else {}
        self.rollout = int(np.clip(rollout, 0, max(self.batch - 1, 0)))
        self.frame = 0

        self.scene.set_up_direction("+z")
        if not environment_map:
            self.scene.configure_environment_map(None)
        robot_ids = robot_body_ids(mjm)
        self.terrain = add_terrain(self.scene, mjm)
        self.robot = add_body_tree(self.scene, mjm, "/robot", bodies=robot_ids)
        self.bodies = {mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_BODY, b) or
                       body_node_name(mjm, b): h for b, h in self.robot.bodies.items()}
        self.hidden_geoms = self.terrain.hidden + self.robot.hidden
        self.overlays = Overlays(self.scene, mjm, run, robot_ids)
        if "footsteps" in run:
            self.overlays.draw_footsteps(self.rollout_data(self.rollout).footsteps)
        self.ghosts = Ghosts(self.scene, mjm, robot_ids)
        self.player = Player(times=lambda: self.rollout_data(self.rollout).time,
                             frame=lambda: self.frame, show=self.show_frame,
                             on_change=lambda playing: self.gui.show_playing(playing))
        ov = self.overlays
        self.gui = ViewerGui(
            server.gui,
            GuiStart(num_frames=self.num_frames, speed=self.player.speed, loop=self.player.loop,
                     overlays=tuple(ov.groups), force_scale=ov.force_scale,
                     trail_seconds=ov.trail_seconds, batch=self.batch, rollout=self.rollout,
                     metrics=self.metrics),
            GuiActions(
                select_frame=self.select_frame,
                toggle_play=lambda: self.pause() if self.playing else self.play(),
                step=self.step, set_speed=lambda s: setattr(self.player, "speed", s),
                set_loop=lambda on: setattr(self.player, "loop", on),
                set_overlay=self.set_overlay,
                set_time_label=lambda on: setattr(ov.time_label, "visible", on),
                set_force_scale=self.set_force_scale, set_trail_seconds=self.set_trail_seconds,
                show_hidden_geoms=self.show_hidden_geoms, set_rollout=self.set_rollout,
                pick=self.pick, set_ghosts=self.set_ghosts,
                ghost_count=lambda: len(self.ghosts.nodes)))

        d = self.rollout_data(self.rollout)
        pts = d.xpos[0, robot_ids] if robot_ids else d.com[:1]
        position, look_at = camera_pose(pts, d.com[0])
        self.server.initial_camera.look_at = tuple(look_at)
        self.server.initial_camera.position = tuple(position)
        if self.batch and ghosts:
            self.set_ghosts(ghosts)
        self.show_frame(0)

    def rollout_data(self, b: int) -> RolloutData:
        """Per-frame arrays of rollout ``b`` (body poses included), computed on first use."""
        return self._rollouts(b)

    # -- frames ---------------------------------------------------------------------------------

    def show_frame(self, k: int) -> None:
        """Show saved step ``k`` (clamped to [0, T-1]): body poses of the rollout and its ghosts,
        overlays and the time label, sent as one atomic update. Only poses and overlay data are
        sent, never geometry."""
        with self._lock:
            k = int(np.clip(k, 0, self.num_frames - 1))
            self.frame = k
            d = self.rollout_data(self.rollout)
            with self.server.atomic():
                for b, h in self.robot.bodies.items():
                    h.position = d.xpos[k, b]
                    h.wxyz = d.xquat[k, b]
                self.ghosts.show_frame(k, self.rollout_data)
                self.overlays.update(d, k, self.rollout if self.batch else None)
            self.gui.show_frame(k, float(d.time[k]))

    def select_frame(self, k: int) -> None:
        """Show frame ``k`` chosen from outside playback (the frame slider): the playback clock
        moves to its time."""
        self.player.follow(k)
        if int(k) != self.frame:
            self.show_frame(k)

    def step(self, n: int = 1) -> None:
        """Pause and move ``n`` saved steps (negative: back); wraps when ``player.loop`` is on."""
        self.pause()
        k = self.frame + n
        if self.player.loop:
            k %= self.num_frames
        self.gui.frame_slider.value = int(np.clip(k, 0, self.num_frames - 1))

    def play(self) -> None:
        """Start real-time playback (times ``player.speed``) from the current frame."""
        self.player.play()

    def pause(self) -> None:
        """Stop playback at the current frame."""
        self.player.pause()

    @property
    def playing(self) -> bool:
        """Whether playback runs."""
        return self.player.playing

    # -- overlays -------------------------------------------------------------------------------

    def set_overlay(self, name: str, on: bool) -> None:
        """Show or hide an overlay: ``com``, ``com_ref``, ``zmp``, ``zmp_ref``, ``support``,
        ``forces``, ``footsteps`` (those present in the run)."""
        self.overlays.set_visible(name, on)

    def set_force_scale(self, scale: float) -> None:
        """Draw contact forces ``scale`` m per N long (and redraw the frame)."""
        self.overlays.force_scale = float(scale)
        self.show_frame(self.frame)

    def set_trail_seconds(self, seconds: float) -> None:
        """Make the trails reach ``seconds`` of simulation time back (and redraw the frame)."""
        self.overlays.trail_seconds = float(seconds)
        self.show_frame(self.frame)

    def show_hidden_geoms(self, on: bool) -> None:
        """Show or hide the geoms of groups 3-5 (hidden at start, as in MuJoCo's viewer)."""
        for h in self.hidden_geoms:
            h.visible = bool(on)

    # -- batches --------------------------------------------------------------------------------

    def set_rollout(self, b: int) -> None:
        """Show rollout ``b`` of a batched run (the ghosts are re-chosen around it)."""
        if not self.batch:
            return
        with self._lock:
            b = int(np.clip(b, 0, self.batch - 1))
            if b == self.rollout:
                return
            self.rollout = b
            self.gui.show_rollout(b)
            if self.overlays.footstep_plan is not None:
                self.overlays.draw_footsteps(self.rollout_data(b).footsteps)
            if self.ghosts.nodes:
                self.set_ghosts(len(self.ghosts.nodes))
            self.show_frame(self.frame)

    def pick(self, metric: str, which: str = "min") -> int:
        """Select the rollout with the smallest (``which="min"``) or largest value of ``metric``
        (a key of :attr:`metrics`); returns its index."""
        v = self.metrics[metric]
        if np.all(np.isnan(v)):
            return self.rollout
        b = int(np.nanargmin(v) if which == "min" else np.nanargmax(v))
        self.set_rollout(b)
        return b

    def ghost_indices(self, n: int, metric: str | None = None) -> list[int]:
        """``n`` rollouts other than the selected one, spread evenly over the ranking by
        ``metric`` (default: the GUI's metric); see :func:`jaxsim.viewer.ghosts.ghost_indices`."""
        if not self.batch or n <= 0:
            return []
        return ghost_indices(self.metrics[metric or self.gui.metric], self.rollout, n)

    def set_ghosts(self, ghosts) -> None:
        """Show other rollouts as translucent ghosts: a count (spread over the GUI's metric
        ranking, see :meth:`ghost_indices`) or an explicit list of rollout indices (the selected
        rollout and indices out of range are left out). Ghost geometry is added here (on
        request), never per frame."""
        if not self.batch:
            return
        with self._lock:
            ids = self.ghost_indices(int(ghosts)) if np.isscalar(ghosts) else \
                [int(i) for i in ghosts if 0 <= int(i) < self.batch and int(i) != self.rollout]
            ranks = metric_ranks(self.metrics[self.gui.metric])
            if not self.ghosts.replace(ids, ranks, self.batch):
                return
            self.gui.show_ghost_count(len(self.ghosts.nodes))
            if self.ghosts.nodes:
                self.show_frame(self.frame)

    # -- lifetime -------------------------------------------------------------------------------

    @property
    def port(self) -> int:
        """The server's port."""
        return self.server.get_port()

    @property
    def url(self) -> str:
        """``http://host:port`` of the server (``localhost`` when it listens on all addresses)."""
        host = self.server.get_host()
        host = "localhost" if host in ("0.0.0.0", "::", "") else host
        return f"http://{host}:{self.port}"

    def stop(self) -> None:
        """Stop playback and, when the viewer started it, the viser server."""
        self.player.stop()
        if self._owns_server:
            with quiet(not self._verbose):
                self.server.stop()
