"""The replay world (``env=replay``, selected by ``perception=replay``): a bag played back.

Task Description:
    Every :meth:`~ReplayWorld.step` returns the next recorded observation (see
    :mod:`goc_bag.reader`): ``t``, ``q``, ``qd``, grippers and camera frames as recorded. The
    planner's commands are not applied (open loop: the recording already holds what the
    arms did). The observation's ``keypoints`` are the recorded true keypoints when the bag
    has them, else the task's fixed keypoints; the perception source turns the frames into
    estimates. With ``realtime`` each step waits until ``t_k - t_0`` [s] of wall-clock time
    have passed since the first observation; a step that finds that moment already past
    counts as late.

Randomizations:
    None: the seed is ignored (the bag was recorded with its own).

Success Conditions:
    What a replay judges depends on what the bag holds:

    - with true keypoints (the project's recordings): the planner completes the graph and
      every goal constraint ``c`` holds on the last observation's true keypoints,
      ``max phi_c(z) <= goal_tol`` (by default the recorded world's ``goal_slack``, so a
      replay judges as that world did); ``judged_on: truth``;
    - without (a real robot's): the planner completes the graph on the estimates, every
      node's constraints holding on the perceived keypoints when it progressed;
      ``judged_on: graph``. The goal on the last estimates (``goal_on_estimates``) is
      reported beside it, not judged: an object hidden at the end (a cube under another)
      keeps an older estimate.

    :meth:`ReplayWorld.review` adds, where the bag carries the recorded run's decisions,
    each node's time in the replay against the recorded one (``node_times``) and whether
    the two runs made the same decisions (``recorded_decisions``); and always what the
    reader dropped or skipped (``bag_report``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from goc_bag.arms import ArmSpec, arm_specs
from goc_bag.reader import Bag, Step
from goc_bag.topics import Topics
from goc_framework.errors import ConfigError, GocError, ParameterError
from goc_framework.interfaces.options import flag_param, mapping_param, real_param
from goc_framework.interfaces.world import (
    Command,
    Evaluation,
    Observation,
    TrackingLimits,
    World,
)

if TYPE_CHECKING:
    from collections.abc import Iterator

    from goc_framework.model.graph import TaskGraph

log = logging.getLogger(__name__)

SOURCE = "replay_source"
"""Key of the bag's path in every observation's ``frames`` (for messages that name it)."""
SINK = "replay_sink"
"""Key of :meth:`ReplayWorld.note_estimates` in every observation's ``frames``: where
``perception=replay`` hands back the estimates the verdict is judged on."""


def _margins(margins: Mapping[str, Any] | None) -> dict[str, float] | None:
    """``replay.margins`` as names -> numbers [m] (``inf`` allowed: ``grasp_settle``).

    ``None`` when not given; ``{}``: given, and empty (the planner's own margins).

    Raises:
        ParameterError: Not a mapping, or a value that is not a number (naming its key).
    """
    if margins is None:
        return None
    if not isinstance(margins, Mapping):
        raise ParameterError("margins", f" must map margin names to numbers [m], got {margins!r}")
    return {str(k): real_param(f"margins.{k}", v, finite=False) for k, v in margins.items()}


class ReplayWorld(World):
    """A recorded bag as a world (see the module docstring).

    Args:
        path: The ``.mcap`` file (or rosbag2 directory).
        realtime: Pace steps at the recorded rate (else as fast as possible).
        topics: Topic names (:class:`~goc_bag.topics.Topics` fields).
        goal_tol: Tolerance of the goal check on the final keypoints [m]; ``None``: the
            recorded world's ``goal_slack`` (0 for a bag without it).
        task: The task the bag was recorded for (``None``: from its scene metadata; a bag
            without metadata needs it).
        objects: Object name -> ``{id, half}`` (segmentation id, half extents [m]) for a bag
            whose scene metadata does not give them.
        margins: The recorded world's planner margins (``{min_distance: 0.1, ...}`` [m])
            for a bag whose scene metadata does not give them (a real robot's: the
            planner must keep the margins it kept live to make the live decisions).
        tool_rotations: Whether the tool frames on ``tf`` carry the tools' orientations
            (observations then give them, as the recorded world did); ``None``: the scene
            metadata says, and a bag without it does not (a real robot's does: say so).
        profile: Topic layout (:data:`goc_bag.topics.PROFILES`) under ``topics``.
        arm: How every agent's arm is read (:meth:`goc_bag.arms.ArmSpec.from_config`; a
            template in ``{agent}``); ``None``: the project's own joints or tool frames.
        arms: Agent -> its arm's keys over ``arm``.
        slop: Largest header-stamp difference of a colour and a depth frame that pair [s].
        tolerance: How far past its samples a transform or joint state is read [s].

    Raises:
        ConfigError: No path, a bad profile, arm mapping, slop or tolerance.
    """

    name = "replay"
    disturbance_kinds: Mapping[str, tuple[str, ...]] = MappingProxyType({})
    """None: a recording holds what happened (``goc run`` refuses any before the episode)."""

    def __init__(
        self,
        path: str | None = None,
        realtime: bool = False,
        topics: dict[str, Any] | None = None,
        goal_tol: float | None = None,
        task: str | None = None,
        objects: dict[str, Any] | None = None,
        margins: dict[str, float] | None = None,
        tool_rotations: bool | None = None,
        profile: str = "goc",
        arm: dict[str, Any] | None = None,
        arms: dict[str, Any] | None = None,
        slop: float = 0.015,
        tolerance: float = 0.05,
    ) -> None:
        if not path:
            raise ConfigError("env=replay needs replay.path=FILE.mcap (a recorded bag)")
        self.path = Path(path)
        self.realtime = bool(realtime)
        self.topics = Topics.from_config(topics, str(profile))
        self.arm, self.arms = mapping_param("arm", arm), mapping_param("arms", arms)
        self.slop = real_param("slop", slop, low=0.0, high=1.0)
        self.tolerance = real_param("tolerance", tolerance, low=0.0, high=10.0)
        self.goal_tol = None if goal_tol is None else float(goal_tol)
        self.task = task
        self.objects = dict(objects or {})
        self.given_margins = _margins(margins)
        self.tool_rotations = (
            None if tool_rotations is None else flag_param("tool_rotations", tool_rotations)
        )
        self.bag: Bag | None = None
        self._steps: Iterator[Step] | None = None
        self._next: Step | None = None
        self._last: Step | None = None
        self._task: TaskGraph | None = None
        self.estimates: dict[str, np.ndarray] = {}
        self.count, self.late, self.wall0, self.t0 = 0, 0, 0.0, 0.0

    def reset(self, task: TaskGraph, seed: int) -> Observation:
        """Open the bag and return its first observation.

        Raises:
            GocError: The bag is unusable (see :class:`~goc_bag.reader.Bag`), was recorded
                for another task or other agents, or holds no observation.
        """
        self.close()
        names = [a.name for a in task.agents]
        self.bag = bag = Bag(
            self.path,
            self.topics,
            names,
            self.objects,
            self.tool_rotations,
            arms=self._specs(names),
            slop=self.slop,
            tolerance=self.tolerance,
        )
        recorded = (bag.meta.get("task") or self.task, bag.meta.get("agents", names))
        if recorded[0] is None:
            raise GocError(
                f"{self.path} names no task (no scene metadata on {self.topics.scene}); "
                "give replay.task=NAME"
            )
        if recorded != (task.name, names):
            raise GocError(
                f"{self.path} was recorded for task {recorded[0]!r} with agents {recorded[1]}, "
                f"not {task.name!r} with {names}; run with task={recorded[0]}"
            )
        if "margins" not in bag.meta and self.given_margins is None:
            log.warning(
                "%s: the recorded world's planner margins are unknown (no scene metadata): "
                "the planner keeps its own; give replay.margins (a ManiSkill recording: "
                "record.json's replay_overrides has them)",
                self.path,
            )
        self._task, self.estimates, self.count, self.late = task, {}, 0, 0
        self._steps = bag.steps()
        first = next(self._steps, None)
        if first is None:
            raise GocError(f"{self.path}: no recorded observation")
        self._next = next(self._steps, None)
        self.wall0, self.t0 = time.perf_counter(), first.t
        return self._observe(first)

    def _specs(self, agents: list[str]) -> dict[str, ArmSpec]:
        """Each agent's :class:`~goc_bag.arms.ArmSpec` (:func:`goc_bag.arms.arm_specs`)."""
        return arm_specs(agents, self.arm, self.arms, "replay")

    def step(self, command: Command) -> Observation:
        """The next recorded observation (``command`` is not applied).

        Raises:
            GocError: Called after the recording ended.
        """
        if self._next is None:
            raise GocError(f"{self.path}: the recording ended after {self.count} observations")
        step, self._next = self._next, next(self._steps, None) if self._steps else None
        if self.realtime:
            wait = self.wall0 + (step.t - self.t0) - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            else:
                self.late += 1
        return self._observe(step)

    def _observe(self, step: Step) -> Observation:
        self._last = step
        self.count += 1
        task = self._task
        assert task is not None
        kps = dict(step.keypoints) or {
            k: np.asarray(s.position, float)
            for k, s in task.keypoints.items()
            if s.position is not None
        }
        return Observation(
            t=step.t,
            q=step.q.copy(),
            qd=step.qd.copy(),
            gripper_closed=step.closed.copy(),
            keypoints=kps,
            keypoint_age=dict.fromkeys(kps, 0.0),
            frames={**step.frames, SINK: self.note_estimates, SOURCE: str(self.path)},
            tool_rotations=step.rotations,
        )

    @property
    def margins(self) -> dict[str, float]:
        """The recorded world's margins (the planner adopts them as it did live).

        The bag's scene metadata's, over ``margins`` (for a bag without metadata).
        """
        recorded = self.bag.meta.get("margins", {}) if self.bag is not None else {}
        return {**(self.given_margins or {}), **{str(k): float(v) for k, v in recorded.items()}}

    @property
    def tracking_limits(self) -> TrackingLimits:
        """Never a fault: a replay applies no command (the recorded arms did what they did)."""
        return TrackingLimits(max_error=1e9, min_travel=1e9)

    @property
    def episode_over(self) -> bool:
        """Whether the recording has no further observation."""
        return self._steps is not None and self._next is None

    def note_estimates(self, keypoints: Mapping[str, np.ndarray]) -> None:
        """Keep the perception source's latest estimate of each keypoint (for the verdict)."""
        self.estimates.update({k: np.asarray(p, float) for k, p in keypoints.items()})

    def evaluate(self) -> Evaluation:
        """The verdict on the recording (see the module docstring)."""
        task = self._task
        if task is None or self._last is None:
            raise GocError("env=replay: reset(task, seed) first")
        info: dict[str, Any] = {"observations": self.count, "realtime": self.realtime}
        info |= {"late_steps": self.late, "bag": str(self.path)}
        truth, verdicts = self._last.keypoints, {}
        for label, kps in (("estimates", self.estimates), ("truth", truth)):
            if kps:
                verdicts[label] = goal_verdict(task, kps, self._goal_tol())
                info |= {
                    f"goal_on_{label}": verdicts[label][0],
                    f"violations_on_{label}": verdicts[label][2],
                }
        if "truth" in verdicts:
            info["judged_on"] = "truth"
            ok, why, _ = verdicts["truth"]
            return Evaluation(ok, why, info)
        info["judged_on"] = "graph"  # the planner's completion decides (run_episode)
        return Evaluation(True, "", info)

    def review(self, events: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
        """The replay's node times against the recorded run's, and the reader's report.

        ``node_times``: node -> ``{replay_s, recorded_s, delta_s}`` (``None`` where one of
        the runs did not complete it), from the ``progress`` events; ``recorded_decisions``:
        ``same`` or where the two runs first differ (``None``: the bag has none).
        """
        from goc_bag.decisions import same_events

        out: dict[str, Any] = {"bag_report": dict(self.bag.report) if self.bag else {}}
        recorded = self.bag.decisions() if self.bag is not None else []
        if not recorded:
            out["recorded_decisions"] = None
            return out
        mine = _progress_times(events)
        theirs = _progress_times(e | {"t": r["t"]} for r in recorded for e in r["events"])
        out["node_times"] = {
            node: {
                "replay_s": mine.get(node),
                "recorded_s": theirs.get(node),
                "delta_s": mine[node] - theirs[node] if node in mine and node in theirs else None,
            }
            for node in sorted(set(mine) | set(theirs))
        }
        out["recorded_decisions"] = same_events(recorded, events) or "same"
        return out

    def _goal_tol(self) -> float:
        """``goal_tol``, or the recorded world's ``goal_slack`` (at least 1e-9 [m])."""
        if self.goal_tol is not None:
            return self.goal_tol
        recorded = self.bag.meta.get("goal_slack", 0.0) if self.bag is not None else 0.0
        return max(float(recorded), 1e-9)

    def disturb(self, kind: str, **params: Any) -> dict[str, Any]:
        """Disturbances cannot be applied to a recording.

        Raises:
            ConfigError: Always.
        """
        raise ConfigError(
            f"env=replay cannot apply disturbance {kind!r}: a recording holds what happened; "
            "use disturbance=none"
        )

    def close(self) -> None:
        """Close the bag."""
        if self.bag is not None:
            self.bag.close()
        self.bag, self._steps = None, None


def _progress_times(events: Any) -> dict[str, float]:
    """Node -> the world time [s] of its last ``progress`` event."""
    return {str(e["node"]): float(e["t"]) for e in events if e.get("type") == "progress"}


def goal_verdict(
    task: TaskGraph, keypoints: Mapping[str, np.ndarray], tol: float
) -> tuple[bool, str, dict[str, float]]:
    """Whether every goal constraint holds on ``keypoints``; the first failure; violations."""
    viol: dict[str, float] = {}
    why = ""
    for c in task.goal:
        missing = [op.ref for op in c.operands if op.kind != "keypoint" or op.ref not in keypoints]
        if missing:
            why = why or f"goal {c!r}: no estimate of {missing}"
            viol[repr(c)] = float("inf")
            continue
        phi = c.value(np.concatenate([np.asarray(keypoints[op.ref], float) for op in c.operands]))
        worst = max(0.0, float(phi.max()) if phi.size else 0.0)
        viol[repr(c)] = max(viol.get(repr(c), 0.0), worst)
        if worst > tol and not why:
            why = f"goal {c!r} violated by {worst:.4g}"
    return not why, why, viol
