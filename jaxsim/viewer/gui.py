"""The viewer's GUI panel: playback (frame slider, play/pause, step, speed, loop), overlay
toggles and scales, and for batched runs the rollout choice, metric picks, ghosts and a metrics
table. Widgets only call :class:`jaxsim.viewer.Viewer`'s public methods."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from jaxsim.viewer.ghosts import MAX_GHOSTS

if TYPE_CHECKING:
    from jaxsim.viewer.app import Viewer

__all__ = ["OVERLAY_LABELS", "ViewerGui", "metrics_markdown"]

OVERLAY_LABELS = {"com": "CoM + trail (red)", "com_ref": "CoM reference (orange)",
                  "zmp": "ZMP + trail (green)", "zmp_ref": "ZMP reference (blue)",
                  "support": "support polygon (cyan)", "forces": "contact forces (magenta)",
                  "footsteps": "footstep plan (yellow)"}


def metrics_markdown(metrics: dict[str, np.ndarray], b: int, batch: int) -> str:
    """Markdown table of rollout ``b``'s :func:`jaxsim.viewer.rollout_metrics` (of ``batch``)."""
    rows = [f"| {k} | {v[b]:.4g} |" for k, v in metrics.items()]
    return f"**rollout {b}** of {batch}\n\n| metric | value |\n|---|---|\n" + "\n".join(rows)


class ViewerGui:
    """The GUI widgets of a :class:`jaxsim.viewer.Viewer`, added to its server's panel.

    Attributes:
      frame_slider: the saved-step index (setting ``.value`` shows that frame).
      time_text: the shown frame's simulation time, s (read-only).
      play_button, step_buttons, speed_slider (simulated s per wall s), loop_checkbox:
        playback.
      overlay_checkboxes: overlay name -> its checkbox (the overlays present in the run).
      time_label_checkbox: shows the time label.
      force_slider: contact-force arrow scale, mm per N.
      trail_slider: trail length, s of simulation time.
      hidden_checkbox: shows geoms of groups 3-5.
      rollout_slider, metric_dropdown, pick_buttons, ghost_slider, metric_text: batched runs
        only (absent otherwise).
    """

    def __init__(self, viewer: Viewer):
        self.viewer = v = viewer
        gui = v.server.gui
        with gui.add_folder("Playback"):
            self.frame_slider = gui.add_slider("frame", 0, max(v.num_frames - 1, 1), 1, 0)
            self.time_text = gui.add_text("time [s]", "0.000", disabled=True)
            self.play_button = gui.add_button("Play", icon="player-play")
            self.step_buttons = gui.add_button_group("step", ("◀ back", "forward ▶"))
            self.speed_slider = gui.add_slider("speed ×", 0.05, 4.0, 0.05, v.player.speed)
            self.loop_checkbox = gui.add_checkbox("loop", v.player.loop)
        self.frame_slider.on_update(lambda e: v.select_frame(int(e.target.value)))
        self.play_button.on_click(lambda _: v.pause() if v.playing else v.play())
        self.step_buttons.on_click(lambda e: v.step(-1 if "back" in e.target.value else 1))
        self.speed_slider.on_update(lambda e: setattr(v.player, "speed", float(e.target.value)))
        self.loop_checkbox.on_update(lambda e: setattr(v.player, "loop", bool(e.target.value)))

        ov = v.overlays
        with gui.add_folder("Overlays"):
            self.overlay_checkboxes = {}
            for key, label in OVERLAY_LABELS.items():
                if key in ov.groups:
                    cb = gui.add_checkbox(label, True)
                    cb.on_update(lambda e, k=key: v.set_overlay(k, e.target.value))
                    self.overlay_checkboxes[key] = cb
            self.time_label_checkbox = gui.add_checkbox("time label", True)
            self.time_label_checkbox.on_update(
                lambda e: setattr(ov.time_label, "visible", bool(e.target.value)))
            self.force_slider = gui.add_slider("force scale [mm/N]", 0.01, 5.0, 0.01,
                                               float(np.clip(1e3 * ov.force_scale, 0.01, 5.0)))
            self.force_slider.on_update(lambda e: v.set_force_scale(e.target.value / 1e3))
            self.trail_slider = gui.add_slider("trail [s]", 0.0, 10.0, 0.1, ov.trail_seconds)
            self.trail_slider.on_update(lambda e: v.set_trail_seconds(e.target.value))
            self.hidden_checkbox = gui.add_checkbox("geom groups 3-5", False)
            self.hidden_checkbox.on_update(lambda e: v.show_hidden_geoms(e.target.value))

        if v.batch:
            names = list(v.metrics)
            with gui.add_folder("Rollouts"):
                self.rollout_slider = gui.add_slider("rollout", 0, max(v.batch - 1, 1), 1,
                                                     v.rollout)
                self.metric_dropdown = gui.add_dropdown("metric", names, initial_value=names[0])
                self.pick_buttons = gui.add_button_group("pick by metric", ("min", "max"))
                self.ghost_slider = gui.add_slider("ghosts", 0,
                                                   min(v.batch - 1, MAX_GHOSTS) or 1, 1, 0)
                self.metric_text = gui.add_markdown(metrics_markdown(v.metrics, v.rollout,
                                                                     v.batch))
            self.rollout_slider.on_update(lambda e: self._on_rollout_slider())
            self.pick_buttons.on_click(lambda e: v.pick(self.metric_dropdown.value,
                                                        e.target.value))
            self.ghost_slider.on_update(lambda e: self._on_ghost_slider())
            self.metric_dropdown.on_update(lambda e: v.set_ghosts(len(v.ghosts.nodes)))

    def _on_rollout_slider(self):
        b = int(self.rollout_slider.value)
        if b != self.viewer.rollout:
            self.viewer.set_rollout(b)

    def _on_ghost_slider(self):
        n = int(self.ghost_slider.value)
        if n != len(self.viewer.ghosts.nodes):  # an explicit list of ghosts keeps its rollouts
            self.viewer.set_ghosts(n)

    @property
    def metric(self) -> str | None:
        """The metric chosen in the Rollouts folder (None for an unbatched run)."""
        return self.metric_dropdown.value if self.viewer.batch else None

    def show_frame(self, k: int, t: float) -> None:
        """Show frame ``k`` at simulation time ``t`` (s) in the slider and time field."""
        if self.frame_slider.value != k:
            self.frame_slider.value = k
        self.time_text.value = f"{t:.3f}"

    def show_playing(self, playing: bool) -> None:
        """The play button reads Pause while playing, else Play."""
        self.play_button.label = "Pause" if playing else "Play"
        self.play_button.icon = "player-pause" if playing else "player-play"

    def show_rollout(self, b: int) -> None:
        """Show rollout ``b`` in the rollout slider and the metrics table."""
        v = self.viewer
        if int(self.rollout_slider.value) != b:
            self.rollout_slider.value = b
        self.metric_text.content = metrics_markdown(v.metrics, b, v.batch)

    def show_ghost_count(self, n: int) -> None:
        """Show ``n`` in the ghost slider."""
        if int(self.ghost_slider.value) != n:
            self.ghost_slider.value = n
