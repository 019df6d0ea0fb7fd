"""Every ManiSkill env whose robots are Pandas is driven by the world (or refused cleanly).

The envs are found in ManiSkill's registry (their default ``robot_uids``), so an env a new
ManiSkill adds is covered without editing this file. Each gets a task of one ``grasp`` node
per robot at a point 5 cm beside and above where its TCP starts; the node must progress,
with no tracking fault, and the world's kinematics must put the TCP where the simulator
does. An env that needs assets or packages this machine lacks must be a ConfigError naming
them.
"""

from __future__ import annotations

import inspect
from pathlib import Path

import numpy as np
import pytest
import yaml

from goc_framework import registry
from goc_framework.errors import ConfigError
from goc_framework.experiments.episode import run_episode
from goc_framework.model.task_file import load_task
from goc_framework.mpc.planner import GocMpcPlanner
from goc_framework.perception.sources import GroundTruth

pytestmark = pytest.mark.slow


def panda_envs() -> list[tuple[str, int]]:
    """``(env id, robots)`` of every registered env whose default robots are all Pandas."""
    import mani_skill.envs  # noqa: F401 - registers the envs
    from mani_skill.utils.registration import REGISTERED_ENVS

    out = []
    for eid, spec in sorted(REGISTERED_ENVS.items()):
        param = inspect.signature(spec.cls.__init__).parameters.get("robot_uids")
        default = None if param is None else param.default
        uids = tuple(default) if isinstance(default, tuple | list) else (default,)
        if all(isinstance(u, str) and u.startswith("panda") for u in uids):
            out.append((eid, len(uids)))
    return out


def reach_task(path: Path, starts: np.ndarray):
    """One ``grasp`` node per robot at its start TCP + (5, 5, 5) cm."""
    n = len(starts)
    doc = {
        "name": "reach",
        "agents": [{"name": f"arm{j}"} for j in range(n)],
        "keypoints": {
            f"spot{j}": {"position": (starts[j, :3] + [0.05, 0.05, 0.05]).tolist()}
            for j in range(n)
        },
        "subtasks": [f"s{j}" for j in range(n)],
        "nodes": [
            {
                "id": f"reach{j}",
                "subtask": f"s{j}",
                "constraints": [{"type": "grasp", "keypoint": f"spot{j}"}],
            }
            for j in range(n)
        ],
        "edges": [],
    }
    path.write_text(yaml.safe_dump(doc))
    return load_task(str(path))


def test_the_registry_has_panda_envs_of_every_variant():
    envs = dict(panda_envs())
    assert {"StackCube-v1", "StackPyramid-v1", "PickCube-v1", "TwoRobotStackCube-v1"} <= set(envs)
    assert envs["TwoRobotStackCube-v1"] == 2


@pytest.mark.parametrize(("env_id", "robots"), panda_envs(), ids=[e for e, _ in panda_envs()])
def test_the_world_drives_every_panda_env(env_id: str, robots: int, tmp_path: Path) -> None:
    from goc_maniskill.envs import missing_assets
    from goc_maniskill.world import ManiSkillWorld

    world = ManiSkillWorld(id=env_id, max_episode_steps=200)
    try:
        if missing := missing_assets(env_id):
            with pytest.raises(ConfigError, match=missing[0]):
                world.reset(reach_task(tmp_path / "t.yaml", np.zeros((robots, 4))), 0)
            pytest.skip(f"{env_id} needs ManiSkill assets not installed here: {missing}")
        try:
            first = world.reset(reach_task(tmp_path / "probe.yaml", np.zeros((robots, 4))), 0)
        except ConfigError as exc:
            assert env_id in str(exc)
            assert "not installed" in str(exc) or "outside its joint limits" in str(exc)
            pytest.skip(str(exc))  # Empty-v1 starts the arm stretched up, joint 4 at 0
        for agent, arm, q in zip(
            world.env.agent.agents if robots > 1 else [world.env.agent],
            world.arms,
            world._qpos(),
            strict=True,
        ):
            assert np.allclose(arm.state(q).tcp, np.asarray(agent.tcp.pose.p[0], float), atol=1e-4)
        task = reach_task(tmp_path / "reach.yaml", first.q)
        planner = GocMpcPlanner(
            registry.create("waypoint", "sqp"),
            registry.create("timing", "varpro"),
            registry.create("horizon", "piqp"),
        )
        result = run_episode(world, GroundTruth(), planner, task, 0, 8.0)
    finally:
        world.close()
    done = {e["node"] for e in result.events if e["type"] == "progress"}
    assert done == {f"reach{j}" for j in range(robots)}, result.metrics["reason"]
    assert result.metrics["tracking_faults"] == 0
