"""The observed state as planners read it: keypoints held over gaps, constraint operands."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np

from goc_framework.errors import GocError, choices
from goc_framework.interfaces.world import Observation
from goc_framework.model.constraints import Constraint
from goc_framework.model.graph import TaskGraph


class KeypointMemory:
    """The task's fixed points plus the last estimate of every observed keypoint.

    Args:
        task: The task graph (its fixed keypoints are known from the start).
    """

    def __init__(self, task: TaskGraph) -> None:
        self.task = task
        self.known: dict[str, np.ndarray] = {
            k: np.asarray(spec.position, float)
            for k, spec in task.keypoints.items()
            if spec.position is not None
        }
        self.fixed = set(self.known)
        self.seen: dict[str, float] = {}
        self.fresh: set[str] = set()
        """The keypoints the last completed observation contained."""
        self.in_tool: dict[str, tuple[int, np.ndarray]] = {}
        """Held keypoint -> ``(holder h, R_h' (p_k - q_h))``: its offset [m] in the holder's
        tool frame when it was last seen held (worlds that give ``tool_rotations``)."""

    def complete(self, obs: Observation) -> Observation:
        """``obs`` with every keypoint of the task (unseen ones at their last estimate).

        ``keypoint_age`` of the result gives every keypoint's age [s]: ``t`` minus the time
        its estimate was made (observed ones: their own age; held ones: older by the time
        since; fixed points of the task file that were never observed: 0).

        Raises:
            GocError: A keypoint has never been observed.
        """
        self.fresh = set(obs.keypoints)
        for k, p in obs.keypoints.items():
            self.known[k] = np.asarray(p, float)
            self.seen[k] = obs.t - float(obs.keypoint_age.get(k, 0.0))
        missing = set(self.task.keypoints) - set(self.known)
        if missing:
            raise GocError(f"the observation has never shown keypoint(s) {choices(missing)}")
        age = {k: obs.t - self.seen[k] if k in self.seen else 0.0 for k in self.known}
        return dataclasses.replace(obs, keypoints=dict(self.known), keypoint_age=age)

    def carry(
        self, obs: Observation, held: Mapping[str, int], offsets: Mapping[str, np.ndarray]
    ) -> Observation:
        """``obs`` with the held keypoints it did not see moved with their gripper.

        ``p_k = q_h + r_k``: a gripper hides what it holds from a camera above. Where the
        world gives ``tool_rotations`` and ``k`` was seen in this grip, ``r_k = R_h u_k``
        instead: ``u_k = R_h'(p_k - q_h)`` is the offset in the tool frame when it was last
        seen, so a held object tilted out of the cameras' view (a cup pouring) turns with
        its gripper. The prediction also becomes the memory's estimate, so a released object
        stays where it was put until it is seen again. Its age goes on growing, and a
        knock-out is only seen once the keypoint is observed again.

        Args:
            obs: A completed observation (:meth:`complete`).
            held: Keypoint -> index of the agent holding it.
            offsets: Grasp offsets ``r_k`` [m]; a held keypoint without one is left as is.
        """
        rot = obs.tool_rotations
        self._track_in_tool(obs, held, offsets)
        moved = {}
        for k, h in held.items():
            if k not in obs.keypoints or k in self.fresh:
                continue
            q = np.asarray(obs.q[h][:3], float)
            if rot is not None and k in self.in_tool and self.in_tool[k][0] == h:
                moved[k] = q + np.asarray(rot[h], float) @ self.in_tool[k][1]
            elif k in offsets:
                moved[k] = q + offsets[k]
        if not moved:
            return obs
        self.known.update(moved)
        return dataclasses.replace(obs, keypoints={**obs.keypoints, **moved})

    def _track_in_tool(
        self, obs: Observation, held: Mapping[str, int], offsets: Mapping[str, np.ndarray]
    ) -> None:
        """Keep :attr:`in_tool` for the held keypoints; forget released ones.

        A keypoint seen this cycle takes its observed offset; one first held unseen (the
        hand hides what it grasps) takes its grasp offset ``r_k``, measured as the grip
        closed, in the tool frame of this cycle.
        """
        for k in [k for k, (h, _) in self.in_tool.items() if held.get(k) != h]:
            del self.in_tool[k]
        rot = obs.tool_rotations
        if rot is None:
            return
        for k, h in held.items():
            if k in self.fresh and k in obs.keypoints:
                r = np.asarray(obs.keypoints[k], float) - np.asarray(obs.q[h][:3], float)
            elif k not in self.in_tool and k in offsets:
                r = np.asarray(offsets[k], float)
            else:
                continue
            self.in_tool[k] = (h, np.asarray(rot[h], float).T @ r)


def operand_vector(
    c: Constraint,
    actors: Sequence[int],
    obs: Observation,
    offsets: Mapping[str, np.ndarray],
) -> np.ndarray:
    """The stacked operand vector ``z`` of ``c`` on the observed state.

    Args:
        c: The constraint.
        actors: Agent index of each of the node's (or edge source's) actors.
        obs: A completed observation.
        offsets: Grasp offsets by keypoint (the ``offset:<keypoint>`` parameters).
    """
    parts = []
    for op in c.operands:
        if op.kind == "keypoint":
            parts.append(np.asarray(obs.keypoints[op.ref], float))
        elif op.kind == "agent":
            parts.append(np.asarray(obs.q[actors[int(op.ref)]], float))
        else:
            parts.append(offsets.get(op.ref.split(":", 1)[-1], np.zeros(op.dim)))
    return np.concatenate(parts) if parts else np.zeros(0)
