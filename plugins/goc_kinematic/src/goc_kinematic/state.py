"""The mutable state of the kinematic world: gripper configurations, objects and grasps."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from goc_kinematic.cloth import Cloth
from goc_kinematic.scene import Body, settle

logger = logging.getLogger(__name__)


@dataclass
class State:
    """Grippers, objects and who holds what.

    Attributes:
        q: ``(M, 4)`` configurations ``(x, y, z, theta)`` ([m], [rad]).
        qd: ``(M, 4)`` velocities ([m/s], [rad/s]).
        closed: ``(M,)`` whether each gripper is closed.
        bases: ``(M, 2)`` effective base positions [m].
        bodies: Object name -> body, in scene order.
        table_height: Height of the table surface [m].
        holder: Held object -> agent index.
        offset: Held object -> ``centre - gripper position`` at the grasp [m].
        cloths: Cloth name -> cloth (its grasped particles are in :attr:`Cloth.pins`).
        grasp_points: Object name -> offsets ``r_o`` [m] of the points besides its centre
            where a gripper may take it (keypoints with an ``offset``, such as a handle).
    """

    q: np.ndarray
    qd: np.ndarray
    closed: np.ndarray
    bases: np.ndarray
    bodies: dict[str, Body]
    table_height: float
    holder: dict[str, int] = field(default_factory=dict)
    offset: dict[str, np.ndarray] = field(default_factory=dict)
    cloths: dict[str, Cloth] = field(default_factory=dict)
    grasp_points: dict[str, list[np.ndarray]] = field(default_factory=dict)

    def distance(self, name: str, pos: np.ndarray) -> float:
        """Distance [m] from ``pos`` to the nearest grasp point of body ``name``."""
        centre = self.bodies[name].centre
        points = [centre, *(centre + r for r in self.grasp_points.get(name, ()))]
        return min(float(np.linalg.norm(p - pos)) for p in points)

    def free(self) -> list[str]:
        """Objects no gripper holds, in scene order."""
        return [n for n in self.bodies if n not in self.holder]

    def held_by_agent(self, j: int) -> list[str]:
        """Objects agent ``j`` holds, in scene order."""
        return [n for n in self.bodies if self.holder.get(n) == j]

    def held(self) -> list[tuple[str, int]]:
        """``(object, agent)`` of every held object and every held cloth."""
        out = list(self.holder.items())
        for name, cloth in self.cloths.items():
            out += [(name, j) for j in sorted({a for a, _ in cloth.pins.values()})]
        return out

    def apply_grippers(self, close: np.ndarray, grasp_radius: float) -> bool:
        """Process gripper transitions at the current configurations, agents in index order.

        A gripper that closes grasps (see :meth:`grasp`); one that opens releases what it
        holds, which then drops onto its support.

        Args:
            close: ``(M,)`` desired gripper states.
            grasp_radius: Largest gripper-to-centroid distance of a grasp [m].

        Returns:
            Whether any gripper changed state.
        """
        changed = False
        for j, want in enumerate(close):
            if want and not self.closed[j]:
                self.closed[j] = changed = True
                self.grasp(j, grasp_radius)
            elif not want and self.closed[j]:
                self.closed[j], changed = False, True
                for name in self.held_by_agent(j):
                    self.detach(name)
                for cloth in self.cloths.values():
                    cloth.release(j)
        if changed:
            self.settle()
        return changed

    def grasp(self, j: int, grasp_radius: float) -> str | None:
        """Attach the nearest free object within ``grasp_radius`` [m] of gripper ``j``.

        A body counts by the nearest of its centre and its :attr:`grasp_points`.

        A cloth counts by its nearest particle; grasping it pinches that particle and the
        layers folded onto it (:meth:`Cloth.pinch`).

        Returns:
            The grasped object, or ``None`` when nothing is in reach.
        """
        pos = self.q[j, :3]
        dist = {n: self.distance(n, pos) for n in self.free()}
        dist.update({n: c.nearest(pos)[1] for n, c in self.cloths.items()})
        reach = [n for n, d in dist.items() if d <= grasp_radius]
        if not reach:
            logger.debug("agent %d closed with nothing in reach", j)
            return None
        name = min(reach, key=dist.__getitem__)
        if name in self.cloths:
            picked = self.cloths[name].pinch(j, pos)
            logger.debug("agent %d grasped cloth %s at particles %s", j, name, picked)
            return name
        self.holder[name] = j
        self.offset[name] = self.bodies[name].centre - pos
        logger.debug("agent %d grasped %s", j, name)
        return name

    def detach(self, name: str) -> int | None:
        """Free ``name`` from its gripper without moving it; the holder's index or ``None``."""
        self.offset.pop(name, None)
        return self.holder.pop(name, None)

    def carry(self) -> None:
        """Move every held object rigidly with its gripper (its tilt is the gripper's theta)."""
        for name, j in self.holder.items():
            body = self.bodies[name]
            body.centre = self.q[j, :3] + self.offset[name]
            body.tilt = float(self.q[j, 3])

    def settle(self) -> list[str]:
        """Drop every free object onto its support; the objects that moved."""
        return settle(self.bodies, self.free(), self.table_height)

    def unsettled(self) -> list[str]:
        """Free objects that are not at rest (they would move if settled); nothing changes."""
        trial = {n: Body(b.kind, b.half, b.centre.copy()) for n, b in self.bodies.items()}
        return settle(trial, self.free(), self.table_height)
