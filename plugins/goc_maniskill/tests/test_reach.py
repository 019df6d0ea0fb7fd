"""The Panda workspace: points sampled inside it are reachable by the arm within its limits.

The oracle is the world's own kinematics: SAPIEN's pinocchio IK of each arm, walked out from
a point well inside the reach to the sampled one, checked by :class:`PandaArm`'s forward
kinematics in the world frame (TCP on the point, approach axis within the region's tilt of
straight down, joints within their limits).
"""

from __future__ import annotations

import numpy as np
import pytest
from goc_maniskill.binding import arm_agents
from goc_maniskill.kinematics import ARM_DOF, TCP_LINK, PandaArm
from goc_maniskill.reach import TILT_MAX, TILTS, grasp_rotation

from goc_framework.model.workspace import Workspace

pytestmark = pytest.mark.slow

SAMPLES = 30
"""Points sampled inside each arm's workspace."""
POSITION_TOL = 2e-3
"""Largest distance between the TCP and the sampled point [m]."""


def _sample(ws: Workspace, rng: np.random.Generator, n: int) -> np.ndarray:
    """``(n, 3)`` points drawn uniformly inside ``ws`` (rejection from its bounding box)."""
    lo, hi = ws.box
    lo = np.maximum(lo, ws.centre - ws.r_max)
    hi = np.minimum(hi, ws.centre + ws.r_max)
    out: list[np.ndarray] = []
    while len(out) < n:
        p = rng.uniform(lo, hi)
        if ws.contains(p):
            out.append(p)
    return np.array(out)


def _reach(arm: PandaArm, robot, p_world: np.ndarray) -> np.ndarray | None:
    """Joints putting the TCP at ``p_world`` (any sampled yaw and tilt), or ``None``."""
    import sapien

    model = robot.create_pinocchio_model()
    tcp = [link.name for link in robot.links].index(TCP_LINK)
    rest = np.asarray(robot.get_qpos()[0].cpu(), float)
    mask = np.array([1] * ARM_DOF + [0] * (len(rest) - ARM_DOF), dtype=np.int32)
    p = arm.base_r.T @ (p_world - arm.base_p)  # base frame
    phi = float(np.arctan2(p[1], p[0]))
    rz = np.array([[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0], [0, 0, 1]])
    rho = float(np.hypot(p[0], p[1]))
    for tilt in TILTS:
        for yaw in (0.0, np.pi / 2):
            start = rest.copy()
            start[0] = phi
            rot = rz @ grasp_rotation(yaw, tilt)
            for r in [*np.arange(0.45, rho, 0.02 if rho > 0.45 else -0.02), rho]:
                pose = np.eye(4)
                pose[:3, :3] = rot
                pose[:3, 3] = rz @ np.array([r, 0.0, p[2]])
                q, ok, _ = model.compute_inverse_kinematics(
                    tcp, sapien.Pose(pose), initial_qpos=start, active_qmask=mask
                )
                if not ok:
                    break
                start = np.asarray(q, float)
            else:
                if _checked(arm, start[:ARM_DOF], p_world):
                    return start[:ARM_DOF]
    return None


def _checked(arm: PandaArm, q: np.ndarray, p_world: np.ndarray) -> bool:
    """The world's forward kinematics: within limits, on the point, tilted at most TILT_MAX."""
    if np.any(q < arm.q_min) or np.any(q > arm.q_max):
        return False
    state = arm.state(q)
    tilt = float(np.arccos(np.clip(-state.rot[2, 2], -1.0, 1.0)))
    return bool(np.linalg.norm(state.tcp - p_world) <= POSITION_TOL and tilt <= TILT_MAX + 1e-3)


@pytest.fixture
def region_world(stacking_world):
    """The block-stacking world with its Pandas' regions on (``env.workspaces=true``)."""
    world, task = stacking_world
    assert world.workspaces == {}  # auto: a scene built from the task file gives none
    world.use_workspaces = True
    yield world, task
    world.use_workspaces = "auto"


def test_a_bad_workspaces_option_names_the_choices() -> None:
    from goc_maniskill.world import ManiSkillWorld

    from goc_framework.errors import ConfigError

    with pytest.raises(ConfigError, match=r"env.workspaces='always'; valid: auto, true, false"):
        ManiSkillWorld(workspaces="always")


@pytest.mark.parametrize("agent", [0, 1])
def test_points_inside_the_workspace_are_reachable(region_world, agent: int) -> None:
    world, task = region_world
    ws = world.workspaces[task.agents[agent].name]
    arm, robot = world.arms[agent], arm_agents(world.env)[agent].robot
    rng = np.random.default_rng(agent)
    missed = [p for p in _sample(ws, rng, SAMPLES) if _reach(arm, robot, p) is None]
    assert not missed, f"{len(missed)} of {SAMPLES} points unreachable, e.g. {missed[0]}"


def test_the_workspace_sits_at_each_base_and_reaches_the_table(region_world) -> None:
    world, task = region_world
    for agent, arm in zip(task.agents, world.arms, strict=True):
        ws = world.workspaces[agent.name]
        np.testing.assert_allclose(ws.centre[:2], arm.base_p[:2], atol=1e-6)
        lo, hi = ws.box
        assert lo[2] == pytest.approx(arm.base_p[2]) and hi[2] > lo[2] + 0.2
        # the table in front of the base, 0.3 m to 0.75 m out, is inside
        ahead = arm.base_r[:, 0]
        for rho in (0.3, 0.5, 0.75):
            assert ws.contains(arm.base_p + rho * ahead + np.array([0.0, 0.0, 0.02]))
        assert not ws.contains(arm.base_p - 0.5 * ahead + np.array([0.0, 0.0, 0.02]))


def test_the_region_is_computed_once_per_robot_model(region_world, monkeypatch) -> None:
    from goc_maniskill import reach

    world, _ = region_world
    calls: list[object] = []
    sample = reach._sample

    def counted(solver):
        calls.append(solver)
        return sample(solver)

    monkeypatch.setattr(reach, "_CACHE", {})
    monkeypatch.setattr(reach, "_sample", counted)
    first = world.workspaces
    second = world.workspaces
    assert len(calls) == 1  # two arms of one model, asked twice: sampled once
    for name, ws in first.items():
        assert ws.r_min == second[name].r_min and ws.r_max == second[name].r_max
