"""The sample bags goc-bag ships (``goc_bag/samples/``) replay with the recorded decisions.

The recorded decisions are regenerated with the bags whenever behaviour changes, so a
replay that matches them says nothing about whether the decisions are right. The oracle
tests below judge each replay's decisions on their own: every ``progress`` event against the
constraint functions (on the planner's estimates and on the bag's true keypoints at that
cycle), and the order of the events against the graph's edges.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from goc_bag.decisions import decisions, same_decisions
from goc_bag.reader import Bag
from goc_bag.samples import samples_dir
from goc_bag.topics import Topics
from hydra import compose, initialize_config_dir

from goc_framework.cli import CONF_DIR
from goc_framework.cli.hydra_configs import register_plugin_configs
from goc_framework.experiments.episode import EpisodeResult, run_episode
from goc_framework.experiments.run import build, run_from_config
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.planning.observed import operand_vector

DATA = samples_dir()  # the sample bags goc-bag ships
BAGS = sorted(DATA.glob("*.mcap"))


def replay_config(bag: Path, *overrides: str):
    register_plugin_configs([CONF_DIR])
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        return compose("config", overrides=["perception=replay", f"replay.path={bag}", *overrides])


def test_sample_bags_exist_and_are_small() -> None:
    assert {b.stem for b in BAGS} >= {"block_stacking", "pick_and_pour", "cloth_folding"}
    assert all(b.stat().st_size < 2_000_000 for b in BAGS)


@pytest.mark.slow
@pytest.mark.parametrize("bag", BAGS, ids=[b.stem for b in BAGS])
def test_sample_bag_replays_with_the_recorded_decisions(bag: Path, tmp_path: Path) -> None:
    cfg = replay_config(bag)
    recorded = Bag(bag, Topics(), [])
    meta, expected = recorded.meta, recorded.decisions()
    recorded.close()
    assert cfg.task == meta["task"] and cfg.seed == meta["seed"]  # taken from the bag
    assert cfg.perception.source == meta["perception"] and cfg.env.name == "replay"
    result = run_from_config(cfg, tmp_path)
    assert expected, "the bag holds the recorded run's decisions"
    assert same_decisions(expected, decisions(result.records)) == ""
    assert result.metrics["success"], result.metrics["reason"]
    assert (tmp_path / "metrics.json").exists() and (tmp_path / "cycles.csv").exists()


# --------------------------------------------------- oracles independent of the stored decisions


@dataclass
class Replayed:
    """One replay of a sample bag, with what each cycle saw.

    Attributes:
        task: The task graph.
        result: The episode's result (records one per cycle).
        truth: Per cycle, the recorded observation with the bag's true keypoints.
        seen: Per cycle, the observation the planner was given (after perception).
        estimates: Per cycle, the planner's keypoint estimates after the cycle (its
            :class:`~goc_framework.planning.observed.KeypointMemory`: unseen keypoints held
            or carried with their gripper).
        offsets: Per cycle, the planner's grasp offsets after the cycle.
        epsilon: The planner's progression tolerance.
        goal_tol: The slack the replay's verdict allows on the true keypoints [m].
    """

    task: TaskGraph
    result: EpisodeResult
    truth: list[Observation]
    seen: list[Observation]
    estimates: list[dict[str, np.ndarray]]
    offsets: list[dict[str, np.ndarray]]
    epsilon: float
    goal_tol: float


def replay_with_states(bag: Path) -> Replayed:
    """Replay ``bag`` as ``goc run perception=replay`` does, keeping each cycle's state."""
    cfg = replay_config(bag)
    parts = build(cfg)
    planner, world = parts["planner"], parts["world"]
    truth: list[Observation] = []
    seen: list[Observation] = []
    estimates: list[dict[str, np.ndarray]] = []
    offsets: list[dict[str, np.ndarray]] = []
    step = planner.step

    def observed_step(obs: Observation) -> Any:
        out = step(obs)
        seen.append(obs)
        estimates.append({k: p.copy() for k, p in planner.mpc.memory.known.items()})
        offsets.append({k: r.copy() for k, r in planner.mpc.offsets.items()})
        return out

    def keep_truth(_: Any, obs: Observation) -> None:
        truth.append(dataclasses.replace(obs, keypoints=dict(obs.keypoints)))

    planner.step = observed_step
    result = run_episode(
        world,
        parts["perception"],
        planner,
        parts["task"],
        int(cfg.seed),
        float(cfg.max_time),
        on_observation=keep_truth,
    )
    goal_tol = world._goal_tol()
    world.close()
    return Replayed(
        parts["task"], result, truth, seen, estimates, offsets, planner.mpc.opts.epsilon, goal_tol
    )


@pytest.fixture(scope="module", params=BAGS, ids=[b.stem for b in BAGS])
def replayed(request: pytest.FixtureRequest) -> Replayed:
    """Each sample bag, replayed once for the oracle tests of this module."""
    return replay_with_states(request.param)


def progress_events(run: Replayed) -> list[tuple[int, Any]]:
    """``(cycle, event)`` of every progress event of the replay."""
    return [
        (i, e) for i, r in enumerate(run.result.records) for e in r.events if e.type == "progress"
    ]


@pytest.mark.slow
def test_sample_bag_progress_holds_on_the_planners_estimates(replayed: Replayed) -> None:
    """Every node's constraints hold to ``epsilon`` on what the planner knew when it progressed.

    The state is the observation the cycle was given (its ``q``) with the planner's keypoint
    estimates and grasp offsets; the acting agents are the event's own.
    """
    events = progress_events(replayed)
    assert events, "a sample bag shows its task being done"
    for i, e in events:
        obs = dataclasses.replace(replayed.seen[i], keypoints=replayed.estimates[i])
        for c in replayed.task.nodes[e.node].constraints:
            z = operand_vector(c, tuple(e.agents), obs, replayed.offsets[i])
            assert c.violation(z) <= replayed.epsilon, f"cycle {i}: {e.node} {c!r}"


@pytest.mark.slow
def test_sample_bag_progress_holds_on_the_true_keypoints(replayed: Replayed) -> None:
    """Every node's constraints hold on the bag's true keypoints at its progress cycle.

    Within the slack the replay's own verdict allows the goal on the true keypoints
    (``replay.goal_tol``: the recorded world's goal slack), as the goal is judged.
    """
    assert all(obs.keypoints for obs in replayed.truth), "the sample bags hold true keypoints"
    for i, e in progress_events(replayed):
        truth = replayed.truth[i]
        assert truth.t == replayed.result.records[i].t  # the cycle's own observation
        for c in replayed.task.nodes[e.node].constraints:
            z = operand_vector(c, tuple(e.agents), truth, replayed.offsets[i])
            viol = c.violation(z)
            assert viol <= replayed.goal_tol, f"cycle {i}: {e.node} {c!r} violated by {viol:.4f}"


@pytest.mark.slow
def test_sample_bag_events_follow_the_graph(replayed: Replayed) -> None:
    """``R`` rebuilt from the events alone: a node progresses only from ``R`` and after every
    predecessor; a backtrack returns a completed node; the records' ``R`` and the event's
    agents (the node's actors under the cycle's assignment) agree; the planner is done
    exactly when ``R`` is empty."""
    task = replayed.task
    preds = {v: {e.source for e in task.edges if e.target == v} for v in task.nodes}
    remaining = set(task.nodes)
    for i, r in enumerate(replayed.result.records):
        for e in r.events:
            if e.type == "progress":
                assert e.node in remaining, f"cycle {i}: {e.node} progressed twice"
                assert not preds[e.node] & remaining, f"cycle {i}: {e.node} before a predecessor"
                assert e.agents == list(task.actors_of(task.nodes[e.node], r.assign))
                remaining.discard(e.node)
            elif e.type == "backtrack":
                assert e.node not in remaining, f"cycle {i}: backtrack of remaining {e.node}"
                assert e.edge.split("->")[0] == e.node
                remaining.add(e.node)
        assert set(r.remaining) == remaining, f"cycle {i}"
    assert (not remaining) == (replayed.result.metrics["planner_status"] == "done")
