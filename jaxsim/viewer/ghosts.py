"""Ghosts: other rollouts of a batched run drawn as translucent copies of the robot, coloured
by their rank under a metric (blue = low, red = high).

Ghost geometry is added when the set of ghosts changes, never per frame; per frame only the
ghosts' body poses (m, wxyz, world frame) are sent.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import mujoco
import numpy as np

from jaxsim.viewer.rollout import RolloutData
from jaxsim.viewer.scene import add_body_tree

__all__ = ["GHOST_OPACITY", "Ghost", "Ghosts", "MAX_GHOSTS", "ghost_color", "ghost_indices",
           "metric_ranks"]

MAX_GHOSTS = 16  # most ghosts shown at once
GHOST_OPACITY = 0.35  # opacity of every ghost geom


def ghost_color(rank: float) -> tuple[int, int, int]:
    """RGB 0-255 of a ghost at ``rank`` in [0, 1]: blue (0) -> purple -> red (1)."""
    r = float(np.clip(rank, 0, 1))
    return (int(40 + 200 * r), int(80 - 40 * abs(r - 0.5)), int(240 - 200 * r))


def metric_ranks(values: np.ndarray) -> np.ndarray:
    """(B,) rank of each rollout under ``values`` (0 = smallest; nan ranks last; ties keep
    rollout order)."""
    v = np.nan_to_num(np.asarray(values, np.float64), nan=np.inf)
    return np.argsort(np.argsort(v, kind="stable"), kind="stable")


def ghost_indices(values: np.ndarray, selected: int, n: int) -> list[int]:
    """``n`` rollouts other than ``selected``, spread evenly over the ranking by ``values``.

    Args:
      values: (B,) a metric per rollout (nan ranks last).
      selected: the rollout shown as the robot (never a ghost).
      n: how many (at most B - 1).

    Returns:
      Rollout indices, lowest-ranked first; the lowest and highest are included when n >= 2.
    """
    if n <= 0:
        return []
    v = np.nan_to_num(np.asarray(values, np.float64), nan=np.inf)
    order = [int(i) for i in np.argsort(v, kind="stable") if i != selected]
    n = min(n, len(order))
    pick = np.unique(np.linspace(0, len(order) - 1, n).round().astype(int))
    return [order[i] for i in pick]


@dataclasses.dataclass
class Ghost:
    """One ghost.

    Attributes:
      root: its scene path (``/ghost00_rollout3``).
      rollout: the rollout it shows.
      bodies: body id -> handle of the ghost's body frame (world pose, m and wxyz).
      handle: handle of the root frame.
    """

    root: str
    rollout: int
    bodies: dict[int, object]
    handle: object


class Ghosts:
    """The ghosts of a viewer.

    Args:
      scene: a ``viser.SceneApi``.
      mjm: compiled model.
      bodies: the body ids drawn for each ghost (the robot's).

    Attributes:
      nodes: the :class:`Ghost` s shown, in the order given to :meth:`replace`.
    """

    def __init__(self, scene, mjm: mujoco.MjModel, bodies: list[int]):
        self.scene, self.mjm, self.bodies = scene, mjm, list(bodies)
        self.nodes: list[Ghost] = []

    @property
    def rollouts(self) -> list[int]:
        """The rollouts shown as ghosts."""
        return [g.rollout for g in self.nodes]

    def replace(self, rollouts: list[int], ranks: np.ndarray, batch: int) -> bool:
        """Show exactly ``rollouts`` (at most :data:`MAX_GHOSTS`), each coloured by
        :func:`ghost_color` of its rank in ``ranks`` ((B,), see :func:`metric_ranks`) over
        ``batch`` rollouts. Ghosts already shown are kept when the list is unchanged.

        Returns:
          Whether the ghosts changed.
        """
        rollouts = [int(b) for b in rollouts][:MAX_GHOSTS]
        if rollouts == self.rollouts:
            return False
        for ghost in self.nodes:
            ghost.handle.remove()  # removes its body frames and geoms too
        self.nodes = []
        for j, b in enumerate(rollouts):
            root = f"/ghost{j:02d}_rollout{b}"
            color = ghost_color(ranks[b] / max(batch - 1, 1))
            tree = add_body_tree(self.scene, self.mjm, root, bodies=self.bodies, color=color,
                                 opacity=GHOST_OPACITY)
            self.nodes.append(Ghost(root=root, rollout=b, bodies=tree.bodies, handle=tree.root))
        return True

    def show_frame(self, k: int, data: Callable[[int], RolloutData]) -> None:
        """Put every ghost's bodies at frame ``k`` of its rollout (``data(b)`` gives rollout
        ``b``'s arrays)."""
        for ghost in self.nodes:
            gd = data(ghost.rollout)
            for b, h in ghost.bodies.items():
                h.position = gd.xpos[k, b]
                h.wxyz = gd.xquat[k, b]
