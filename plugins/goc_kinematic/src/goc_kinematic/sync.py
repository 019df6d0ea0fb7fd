"""When agents arrive at their release points: the measured synchronisation of ``E=`` nodes.

Every step the world logs the gripper positions. When gripper ``j`` opens at time ``t_r``
at ``p_j = q_j(t_r)``, its arrival is ``t_a = min {t <= t_r : |q_j(t') - p_j| <= ARRIVED for
all t' in [t, t_r]}`` (linear between the logged steps). A node with several actors whose
``release`` keypoints the agents let go of in the same step gets
``gap = max_j t_a - min_j t_a`` [s].
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from goc_framework.model.constraints import Release

if TYPE_CHECKING:
    from goc_framework.model.graph import TaskGraph

ARRIVED = 0.01
"""Distance from its release point within which an agent has arrived [m] (a node's
planning tolerance: agents pass their release points without stopping)."""


class SyncRecord:
    """The gripper trajectory and the release events of one episode.

    Args:
        task: The episode's task; only one with a synchronised release node is recorded
            (:attr:`wanted`), so other episodes pay nothing.
    """

    def __init__(self, task: TaskGraph | None) -> None:
        self.wanted = task is not None and any(
            len(n.actors) > 1 and any(isinstance(c, Release) for c in n.constraints)
            for n in task.nodes.values()
        )
        self.times: list[float] = []
        self.q: list[np.ndarray] = []
        self.releases: list[tuple[float, dict[int, set[str]], dict[int, float]]] = []

    def visit(self, t: float, q: np.ndarray) -> None:
        """Log the gripper positions ``q[:, :3]`` [m] at time ``t`` [s] (when wanted)."""
        if not self.wanted:
            return
        self.times.append(float(t))
        self.q.append(np.asarray(q, float)[:, :3].copy())

    def released(self, t: float, keypoints: dict[int, set[str]]) -> None:
        """Grippers ``keypoints`` (agent -> the keypoints it held) open at time ``t`` [s]."""
        if keypoints:
            arrivals = {j: self.arrival(j) for j in keypoints}
            self.releases.append((float(t), keypoints, arrivals))

    def arrival(self, j: int) -> float:
        """When agent ``j`` arrived where it is now (module docstring) [s]."""
        if not self.q:
            return 0.0
        here = self.q[-1][j]
        k = len(self.q) - 1
        while k > 0 and np.linalg.norm(self.q[k - 1][j] - here) <= ARRIVED:
            k -= 1
        if k == 0:
            return self.times[0]
        before = float(np.linalg.norm(self.q[k - 1][j] - here))
        after = float(np.linalg.norm(self.q[k][j] - here))
        share = (before - ARRIVED) / max(before - after, 1e-12)  # linear between the steps
        return self.times[k - 1] + share * (self.times[k] - self.times[k - 1])

    def arrivals(self, task: TaskGraph) -> dict[str, dict[int, float]]:
        """Synchronised release node -> agent index -> arrival time [s] (first release)."""
        out: dict[str, dict[int, float]] = {}
        for node in task.nodes.values():
            wanted = {c.keypoint_name for c in node.constraints if isinstance(c, Release)}
            if len(node.actors) < 2 or not wanted:
                continue
            for _, held, arrivals in self.releases:
                agents = [j for j, kps in held.items() if kps & wanted]
                let_go = set().union(*(held[j] for j in agents)) if agents else set()
                if len(agents) >= 2 and wanted <= let_go and node.id not in out:
                    out[node.id] = {int(j): arrivals[j] for j in agents}
        return out

    def gaps(self, task: TaskGraph) -> dict[str, float]:
        """Synchronised release node -> spread of its agents' arrivals [s]."""
        return {v: float(max(t.values()) - min(t.values())) for v, t in self.arrivals(task).items()}
