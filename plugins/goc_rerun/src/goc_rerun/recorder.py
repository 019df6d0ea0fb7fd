"""``viz=rerun``: one Rerun recording (``run.rrd``) of an episode.

Two timelines: ``world_time`` (the world's clock, a duration [s]) and ``cycle`` (the cycle
index). Entity paths (``docs/viz.md`` lists them with what each shows):

- ``world/table``, ``world/bodies`` (boxes at their true centres), ``world/grippers``
  (green open, red closed), ``world/keypoints`` (the world's true keypoints);
- ``planner/keypoints`` (the planner's estimates, labelled with age and confidence),
  ``planner/errors`` (a line from each estimate to its truth), ``perception/age/K``,
  ``perception/confidence/K`` and ``perception/error/K`` (series per keypoint);
- ``cameras/NAME`` (pose and pinhole) with ``rgb``, ``depth``, ``segmentation`` and
  ``keypoints`` (the estimates projected into the image);
- ``plan/AGENT/waypoints``, ``plan/AGENT/spline``, ``plan/AGENT/horizon`` (one per cycle),
  ``plan/AGENT/markers`` (wait, park, home points), ``plan/stage`` (the baseline's stages);
- ``graph/state`` (remaining nodes and the assignment, when they change),
  ``graph/remaining`` (a series), ``events`` (one text log per event, at the event's time),
  ``verdict`` (the run's outcome);
- ``timing/wall/STAGE`` and ``timing/cpu/STAGE`` (the cycle's times [s]) and
  ``timing/viz`` (what logging the cycle cost [s]).

Series are kept in memory and written as columns when the recording closes (one call per
series instead of one per cycle).
"""

from __future__ import annotations

import logging
import time
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from goc_framework.errors import PluginError
from goc_framework.interfaces.events import Event
from goc_framework.interfaces.options import integer_param
from goc_framework.interfaces.viz import CycleView, EpisodeStart, Visualizer
from goc_framework.model.graph import TaskGraph

try:
    import rerun as rr
except ImportError as exc:  # pragma: no cover - the distribution depends on it
    raise PluginError(
        "viz=rerun needs rerun-sdk==0.41.0, which is not installed "
        "(pip install -c constraints.txt -e plugins/goc_rerun)"
    ) from exc

from goc_rerun import scene
from goc_rerun.cameras import log_cameras
from goc_rerun.intent import Intent, intent_of

log = logging.getLogger(__name__)

FILE_NAME = "run.rrd"
"""The recording's name in the run directory."""
WORLD_TIME = "world_time"
"""The timeline of the world's clock (a duration [s])."""
CYCLE = "cycle"
"""The timeline of the cycle index."""
LEVELS = {
    "progress": "INFO",
    "reassign": "INFO",
    "backtrack": "WARN",
    "disturbance": "WARN",
    "tracking_fault": "WARN",
    "infeasible": "ERROR",
}
"""The text-log level of each event type (``DEBUG`` for others)."""
AGENT_RGB = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75))
"""Colours of the agents' plans, in agent order."""


def event_text(ev: Event | Mapping[str, Any], task: TaskGraph) -> str:
    """One line for an event, naming nodes, agents, the violated edge and its value."""
    agents = [a.name for a in task.agents]

    def who(indices: Any) -> str:
        return ", ".join(agents[i] if 0 <= i < len(agents) else str(i) for i in indices or [])

    kind = ev.get("type", "?")
    if kind == "progress":
        return f"progress: {ev['node']} done by {who(ev.get('agents'))}"
    if kind == "backtrack":
        return (
            f"backtrack: edge {ev['edge']} violated by {float(ev['violation']):.4g}; "
            f"{ev['node']} back into R ({who(ev.get('agents'))})"
        )
    if kind == "reassign":
        return f"reassign: {list(ev['from'])} -> {list(ev['to'])} (subtask -> agent)"
    if kind == "infeasible":
        return f"infeasible: {ev['reason']}"
    if kind == "tracking_fault":
        return (
            f"tracking fault: {who([ev['agent']])} off its command by "
            f"{float(ev['error']):.3f} m since t={float(ev['since']):.2f} s"
        )
    details = ", ".join(f"{k}={v}" for k, v in ev.items() if k not in ("type", "t"))
    return f"{kind}: {details}"


class _Series:
    """Scalar series kept until the recording closes: entity -> (cycles, times, values)."""

    def __init__(self) -> None:
        self.data: dict[str, tuple[list[int], list[float], list[float]]] = {}

    def add(self, entity: str, cycle: int, t: float, value: float) -> None:
        cycles, times, values = self.data.setdefault(entity, ([], [], []))
        cycles.append(cycle)
        times.append(t)
        values.append(float(value))

    def send(self, rec: rr.RecordingStream) -> None:
        for entity, (cycles, times, values) in self.data.items():
            rr.send_columns(
                entity,
                indexes=[
                    rr.TimeColumn(CYCLE, sequence=cycles),
                    rr.TimeColumn(WORLD_TIME, duration=times),
                ],
                columns=rr.Scalars.columns(scalars=values),
                recording=rec,
            )
        self.data.clear()


class RerunVisualizer(Visualizer):
    """Writes ``run.rrd`` into the run directory.

    Args:
        run_dir: The run directory.
        images_every: Log camera images every this many cycles (0: never; the cameras'
            poses are logged every cycle).

    Raises:
        ConfigError: ``images_every`` not an integer >= 0 (``viz.images_every``).
    """

    name = "rerun"
    file_name = FILE_NAME

    def __init__(self, run_dir: Path, images_every: int = 1) -> None:
        self.images_every = integer_param("images_every", images_every, low=0)
        self.path = Path(run_dir) / FILE_NAME
        self.rec: rr.RecordingStream | None = None
        self.task: TaskGraph | None = None
        self.bodies: list[scene.Body] = []
        self.series = _Series()
        self.graph_state: tuple[Any, ...] = ()
        self.stage = ""
        self.cycles = 0

    # -- the episode ------------------------------------------------------------------------
    def on_reset(self, start: EpisodeStart) -> None:
        """Open the recording; log the static scene and the task's graph."""
        task = start.task
        self.task = task
        self.rec = rr.RecordingStream(
            "goc-framework", recording_id=f"{task.name}-seed{start.seed}-{uuid.uuid4().hex[:8]}"
        )
        self.rec.save(self.path)
        rec = self.rec
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        height = scene.table_height(start.world)
        rec.log(
            "world/table",
            rr.Boxes3D(
                centers=[[0.0, 0.0, height - scene.TABLE_HALF[2]]],
                half_sizes=[scene.TABLE_HALF],
                colors=[scene.TABLE_RGB],
                fill_mode="solid",
            ),
            static=True,
        )
        rec.log("task", rr.TextDocument(_task_text(task), media_type="text/markdown"), static=True)
        self.bodies = scene.bodies(task, start.truth.frames)

    def on_cycle(self, cycle: CycleView) -> None:
        """Log the cycle: scene, estimates, intent, graph, events, timings."""
        assert self.rec is not None and self.task is not None, "on_reset first"
        began = time.perf_counter()
        rec, t = self.rec, float(cycle.truth.t)
        self._at(cycle.index, t)
        self._scene(cycle)
        self._keypoints(cycle)
        if cycle.observed.frames or cycle.truth.frames:
            frames = cycle.truth.frames or cycle.observed.frames
            every = self.images_every
            images = every > 0 and cycle.index % every == 0
            log_cameras(rec, frames, cycle.observed.keypoints, images)
        names = [a.name for a in self.task.agents]
        self._intent(intent_of(cycle.planner, cycle.observed, cycle.command, cycle.solves, names))
        self._graph(cycle)
        self._events(cycle, t)
        self._timings(cycle, t)
        self.cycles += 1
        self.series.add("timing/viz", cycle.index, t, time.perf_counter() - began)

    def on_end(self, metrics: Mapping[str, Any]) -> None:
        """Log the verdict (success, or why not) as a text document."""
        if self.rec is None:
            return
        ok = bool(metrics.get("success"))
        text = "success" if ok else f"failed: {metrics.get('reason', '')}"
        self.rec.log("verdict", rr.TextDocument(f"{text}\n\ncycles: {metrics.get('cycles')}"))

    def close(self) -> None:
        """Write the series and close the file (a no-op when never opened)."""
        if self.rec is None:
            return
        self.series.send(self.rec)
        self.rec.flush()
        self.rec.disconnect()
        self.rec = None
        size = self.path.stat().st_size if self.path.exists() else 0
        log.info("viz=rerun: %d cycles, %.2f MB -> %s", self.cycles, size / 1e6, self.path)

    # -- parts of a cycle -----------------------------------------------------------------
    def _at(self, index: int, t: float) -> None:
        assert self.rec is not None
        self.rec.set_time(CYCLE, sequence=index)
        self.rec.set_time(WORLD_TIME, duration=t)

    def _scene(self, cycle: CycleView) -> None:
        assert self.rec is not None and self.task is not None
        rec, truth = self.rec, cycle.truth
        centres, halves, colors = scene.gripper_boxes(truth)
        closed = np.asarray(truth.gripper_closed, bool).reshape(-1)
        labels = [
            f"{a.name} ({'closed' if c else 'open'})"
            for a, c in zip(self.task.agents, closed, strict=False)
        ]
        rec.log(
            "world/grippers",
            rr.Boxes3D(centers=centres, half_sizes=halves, colors=colors, labels=labels),
        )
        shown = [b for b in self.bodies if b.keypoint in truth.keypoints]
        if shown:
            rec.log(
                "world/bodies",
                rr.Boxes3D(
                    centers=[np.asarray(truth.keypoints[b.keypoint], float) for b in shown],
                    half_sizes=[b.half for b in shown],
                    colors=[b.rgb for b in shown],
                    labels=[b.name for b in shown],
                    fill_mode="solid",
                ),
            )

    def _keypoints(self, cycle: CycleView) -> None:
        assert self.rec is not None
        rec, truth, seen = self.rec, cycle.truth.keypoints, cycle.observed
        i, t = cycle.index, float(cycle.truth.t)
        if truth:
            names = list(truth)
            rec.log(
                "world/keypoints",
                rr.Points3D(
                    [np.asarray(truth[k], float) for k in names],
                    labels=names,
                    colors=[(120, 120, 120)] * len(names),
                    radii=0.006,
                ),
            )
        names = list(seen.keypoints)
        if not names:
            return
        labels, colors, lines = [], [], []
        for k in names:
            age = float(seen.keypoint_age.get(k, 0.0))
            conf = float(seen.keypoint_confidence.get(k, 1.0))
            labels.append(f"{k} age={age:.2f} s conf={conf:.2f}")
            colors.append((int(255 * (1 - conf)), int(200 * conf), 60))
            self.series.add(f"perception/age/{k}", i, t, age)
            self.series.add(f"perception/confidence/{k}", i, t, conf)
            if k in truth:
                est, true = np.asarray(seen.keypoints[k], float), np.asarray(truth[k], float)
                self.series.add(f"perception/error/{k}", i, t, float(np.linalg.norm(est - true)))
                lines.append([est, true])
        rec.log(
            "planner/keypoints",
            rr.Points3D(
                [np.asarray(seen.keypoints[k], float) for k in names],
                labels=labels,
                colors=colors,
                radii=0.008,
            ),
        )
        rec.log("planner/errors", rr.LineStrips3D(lines, colors=[(255, 0, 255)] * len(lines)))

    def _intent(self, intent: Intent) -> None:
        assert self.rec is not None and self.task is not None
        rec = self.rec
        for j, (agent, plan) in enumerate(zip(self.task.agents, intent.agents, strict=False)):
            rgb = AGENT_RGB[j % len(AGENT_RGB)]
            base = f"plan/{agent.name}"
            rec.log(
                f"{base}/waypoints",
                rr.Points3D(
                    plan.waypoints, labels=plan.nodes, colors=[rgb] * len(plan.nodes), radii=0.012
                ),
            )
            rec.log(
                f"{base}/spline",
                rr.LineStrips3D([plan.spline] if len(plan.spline) else [], colors=[rgb]),
            )
            rec.log(
                f"{base}/horizon", rr.LineStrips3D([plan.horizon], colors=[(0, 0, 0)], radii=0.003)
            )
            rec.log(
                f"{base}/markers",
                rr.Points3D(
                    plan.markers,
                    labels=plan.marker_labels,
                    colors=[(255, 215, 0)] * len(plan.marker_labels),
                    radii=0.01,
                ),
            )
        if intent.stage and intent.stage != self.stage:
            rec.log("plan/stage", rr.TextLog(f"stage {intent.stage}", level="INFO"))
            self.stage = intent.stage

    def _graph(self, cycle: CycleView) -> None:
        assert self.rec is not None and self.task is not None
        record, task = cycle.record, self.task
        self.series.add("graph/remaining", cycle.index, float(cycle.truth.t), len(record.remaining))
        state = (tuple(record.remaining), tuple(record.assign))
        if state == self.graph_state:
            return
        self.graph_state = state
        agents = [a.name for a in task.agents]
        assign = ", ".join(
            f"{s} -> {agents[a] if 0 <= a < len(agents) else a}"
            for s, a in zip(task.subtasks, record.assign, strict=False)
        )
        text = (
            f"**remaining** ({len(record.remaining)}): {', '.join(record.remaining) or '-'}\n\n"
            f"**assignment**: {assign or '-'}"
        )
        self.rec.log("graph/state", rr.TextDocument(text, media_type="text/markdown"))

    def _events(self, cycle: CycleView, t: float) -> None:
        assert self.rec is not None and self.task is not None
        for ev in cycle.events:
            at = ev.get("t", t)
            self.rec.set_time(WORLD_TIME, duration=float(at) if at is not None else t)
            kind = str(ev.get("type", ""))
            self.rec.log(
                "events", rr.TextLog(event_text(ev, self.task), level=LEVELS.get(kind, "DEBUG"))
            )
        self.rec.set_time(WORLD_TIME, duration=t)

    def _timings(self, cycle: CycleView, t: float) -> None:
        for clock, values in (("wall", cycle.record.times), ("cpu", cycle.record.cpu)):
            for stage, value in values.items():
                self.series.add(f"timing/{clock}/{stage}", cycle.index, t, value)


def _task_text(task: TaskGraph) -> str:
    """The task's graph as Markdown: agents, nodes in order, edges."""
    lines = [f"# {task.name}", "", "agents: " + ", ".join(a.name for a in task.agents), ""]
    lines += ["nodes (topological order):", ""]
    lines += [f"- {v}" for v in task.order]
    lines += ["", "edges:", ""]
    lines += [f"- {e.source} -> {e.target}" for e in task.edges]
    return "\n".join(lines)


def entity_paths(agents: Sequence[str]) -> list[str]:
    """The per-cycle entities of a recording of agents ``agents`` (for checks and docs)."""
    out = ["world/grippers", "planner/keypoints", "graph/remaining"]
    for a in agents:
        out += [f"plan/{a}/{part}" for part in ("waypoints", "spline", "horizon", "markers")]
    return out
