"""The viewer's GUI panel: playback (frame slider, play/pause, step, speed, loop), overlay
toggles and scales, and for batched runs the rollout choice, metric picks, ghosts and a metrics
table. The panel knows nothing of the viewer: it is built from the start values
(:class:`GuiStart`) and calls back (:class:`GuiActions`) when a widget changes."""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from jaxsim.viewer.ghosts import MAX_GHOSTS

__all__ = ["OVERLAY_LABELS", "GuiActions", "GuiStart", "ViewerGui", "metrics_markdown"]

OVERLAY_LABELS = {"com": "CoM + trail (red)", "com_ref": "CoM reference (orange)",
                  "zmp": "ZMP + trail (green)", "zmp_ref": "ZMP reference (blue)",
                  "support": "support polygon (cyan)", "forces": "contact forces (magenta)",
                  "footsteps": "footstep plan (yellow)"}


def metrics_markdown(metrics: dict[str, np.ndarray], b: int, batch: int) -> str:
    """Markdown table of rollout ``b``'s :func:`jaxsim.viewer.rollout_metrics` (of ``batch``)."""
    rows = [f"| {k} | {v[b]:.4g} |" for k, v in metrics.items()]
    return f"**rollout {b}** of {batch}\n\n| metric | value |\n|---|---|\n" + "\n".join(rows)


@dataclasses.dataclass(frozen=True)
class GuiStart:
    """What the panel shows when it opens.

    Attributes:
      num_frames: saved steps of the run (T).
      speed: playback speed, simulated s per wall s; loop: playback wraps at the end.
      overlays: names of the overlays present in the run (keys of :data:`OVERLAY_LABELS`).
      force_scale: contact-force arrow length, m per N.
      trail_seconds: trail length, s of simulation time.
      batch: rollouts B of a batched run (0: unbatched); rollout: the one shown.
      metrics: metric name -> (B,) values (:func:`jaxsim.viewer.rollout_metrics`).
    """

    num_frames: int
    speed: float
    loop: bool
    overlays: tuple
    force_scale: float
    trail_seconds: float
    batch: int = 0
    rollout: int = 0
    metrics: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class GuiActions:
    """What the widgets do: the callbacks the panel calls (units as in :class:`GuiStart`).

    Attributes:
      select_frame(k), toggle_play(), step(n), set_speed(s), set_loop(on): playback.
      set_overlay(name, on), set_time_label(on), set_force_scale(m_per_n),
      set_trail_seconds(s), show_hidden_geoms(on): overlays.
      set_rollout(b), pick(metric, "min" | "max"), set_ghosts(n), ghost_count() -> n:
        batched runs.
    """

    select_frame: Callable[[int], None]
    toggle_play: Callable[[], None]
    step: Callable[[int], None]
    set_speed: Callable[[float], None]
    set_loop: Callable[[bool], None]
    set_overlay: Callable[[str, bool], None]
    set_time_label: Callable[[bool], None]
    set_force_scale: Callable[[float], None]
    set_trail_seconds: Callable[[float], None]
    show_hidden_geoms: Callable[[bool], None]
    set_rollout: Callable[[int], None]
    pick: Callable[[str, str], None]
    set_ghosts: Callable[[int], None]
    ghost_count: Callable[[], int]


class ViewerGui:
    """The GUI widgets of a viewer, added to a viser server's panel (``gui``: the
    server's ``gui`` handle), showing ``start`` and calling ``actions``.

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

    def __init__(self, gui, start: GuiStart, actions: GuiActions):
        self.actions = a = actions
        self.start = st = start
        with gui.add_folder("Playback"):
            self.frame_slider = gui.add_slider("frame", 0, max(st.num_frames - 1, 1), 1, 0)
            self.time_text = gui.add_text("time [s]", "0.000", disabled=True)
            self.play_button = gui.add_button("Play", icon="player-play")
            self.step_buttons = gui.add_button_group("step", ("◀ back", "forward ▶"))
            self.speed_slider = gui.add_slider("speed ×", 0.05, 4.0, 0.05, st.speed)
            self.loop_checkbox = gui.add_checkbox("loop", st.loop)
        self.frame_slider.on_update(lambda e: a.select_frame(int(e.target.value)))
        self.play_button.on_click(lambda _: a.toggle_play())
        self.step_buttons.on_click(lambda e: a.step(-1 if "back" in e.target.value else 1))
        self.speed_slider.on_update(lambda e: a.set_speed(float(e.target.value)))
        self.loop_checkbox.on_update(lambda e: a.set_loop(bool(e.target.value)))

        with gui.add_folder("Overlays"):
            self.overlay_checkboxes = {}
            for key, label in OVERLAY_LABELS.items():
                if key in st.overlays:
                    cb = gui.add_checkbox(label, True)
                    cb.on_update(lambda e, k=key: a.set_overlay(k, bool(e.target.value)))
                    self.overlay_checkboxes[key] = cb
            self.time_label_checkbox = gui.add_checkbox("time label", True)
            self.time_label_checkbox.on_update(lambda e: a.set_time_label(bool(e.target.value)))
            self.force_slider = gui.add_slider("force scale [mm/N]", 0.01, 5.0, 0.01,
                                               float(np.clip(1e3 * st.force_scale, 0.01, 5.0)))
            self.force_slider.on_update(lambda e: a.set_force_scale(e.target.value / 1e3))
            self.trail_slider = gui.add_slider("trail [s]", 0.0, 10.0, 0.1, st.trail_seconds)
            self.trail_slider.on_update(lambda e: a.set_trail_seconds(e.target.value))
            self.hidden_checkbox = gui.add_checkbox("geom groups 3-5", False)
            self.hidden_checkbox.on_update(lambda e: a.show_hidden_geoms(bool(e.target.value)))

        if st.batch:
            names = list(st.metrics)
            with gui.add_folder("Rollouts"):
                self.rollout_slider = gui.add_slider("rollout", 0, max(st.batch - 1, 1), 1,
                                                     st.rollout)
                self.metric_dropdown = gui.add_dropdown("metric", names, initial_value=names[0])
                self.pick_buttons = gui.add_button_group("pick by metric", ("min", "max"))
                self.ghost_slider = gui.add_slider("ghosts", 0,
                                                   min(st.batch - 1, MAX_GHOSTS) or 1, 1, 0)
                self.metric_text = gui.add_markdown(metrics_markdown(st.metrics, st.rollout,
                                                                     st.batch))
            self.rollout_slider.on_update(lambda e: a.set_rollout(int(e.target.value)))
            self.pick_buttons.on_click(lambda e: a.pick(self.metric_dropdown.value,
                                                        e.target.value))
            self.ghost_slider.on_update(lambda e: self._on_ghost_slider())
            self.metric_dropdown.on_update(lambda e: a.set_ghosts(a.ghost_count()))

    def _on_ghost_slider(self):
        n = int(self.ghost_slider.value)
        if n != self.actions.ghost_count():  # an explicit list of ghosts keeps its rollouts
            self.actions.set_ghosts(n)

    @property
    def metric(self) -> str | None:
        """The metric chosen in the Rollouts folder (None for an unbatched run)."""
        return self.metric_dropdown.value if self.start.batch else None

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
        if int(self.rollout_slider.value) != b:
            self.rollout_slider.value = b
        self.metric_text.content = metrics_markdown(self.start.metrics, b, self.start.batch)

    def show_ghost_count(self, n: int) -> None:
        """Show ``n`` in the ghost slider."""
        if int(self.ghost_slider.value) != n:
            self.ghost_slider.value = n
