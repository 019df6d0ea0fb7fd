"""An actor's half extents from its collision shapes (goc_maniskill.shapes)."""

from __future__ import annotations

import numpy as np
import pytest

sapien = pytest.importorskip("sapien")


def _material():
    return sapien.physx.get_default_material()


def _turned(shape, axis: str, angle: float, p=(0.0, 0.0, 0.0)):
    """``shape`` with its local pose turned by ``angle`` [rad] about ``axis`` and moved to ``p``."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_euler(axis, angle).as_quat()
    shape.set_local_pose(sapien.Pose(list(p), [w, x, y, z]))
    return shape


def test_a_box_turned_a_quarter_about_z_swaps_its_x_and_y():
    from goc_maniskill.shapes import shape_bounds

    box = _turned(
        sapien.physx.PhysxCollisionShapeBox([0.01, 0.03, 0.02], _material()), "z", np.pi / 2
    )
    lo, hi = shape_bounds(box)
    np.testing.assert_allclose((hi - lo) / 2, [0.03, 0.01, 0.02], atol=1e-6)


def test_capsules_and_cylinders_lie_along_their_local_x():
    from goc_maniskill.shapes import shape_bounds

    capsule = sapien.physx.PhysxCollisionShapeCapsule(0.01, 0.05, _material())
    lo, hi = shape_bounds(capsule)
    np.testing.assert_allclose((hi - lo) / 2, [0.06, 0.01, 0.01], atol=1e-6)
    standing = _turned(
        sapien.physx.PhysxCollisionShapeCylinder(0.02, 0.04, _material()), "y", np.pi / 2
    )
    lo, hi = shape_bounds(standing)
    np.testing.assert_allclose((hi - lo) / 2, [0.02, 0.02, 0.04], atol=1e-6)


def test_a_convex_mesh_counts_its_scale(tmp_path):
    from goc_maniskill.shapes import shape_bounds

    trimesh = pytest.importorskip("trimesh")
    path = tmp_path / "box.obj"
    trimesh.creation.box([1.0, 1.0, 1.0]).export(path)
    (mesh,) = sapien.physx.PhysxCollisionShapeConvexMesh.load_multiple(
        str(path), scale=[0.02, 0.04, 0.06], material=_material()
    )
    lo, hi = shape_bounds(mesh)
    np.testing.assert_allclose((hi - lo) / 2, [0.01, 0.02, 0.03], atol=1e-6)


@pytest.mark.slow
def test_maniskill_actors_have_the_sizes_their_envs_build():
    """Sizes from mani_skill's env source: cubes, a sphere, a bin of five boxes, a disc.

    StackCube's cubes have half size 0.02, PlaceSphere's sphere radius 0.02, and
    TwoRobotStackCube's visual-only goal disc its ``goal_radius``. The bin (mani_skill's
    place_sphere.py) is a bottom plate and four walls: half extents ``(0.025, 0.025,
    0.0075)`` around a centre 5 mm above its origin.
    """
    import gymnasium as gym
    import mani_skill.envs  # noqa: F401  (registers the envs)
    from goc_maniskill.shapes import actor_box, actor_half, actor_upright_half

    env = gym.make("StackCube-v1", obs_mode="none", num_envs=1)
    try:
        env.reset(seed=0)
        for name in ("cubeA", "cubeB"):
            half = actor_half(env.unwrapped.scene.actors[name])
            np.testing.assert_allclose(half, [0.02] * 3, atol=1e-6)
    finally:
        env.close()
    env = gym.make("PlaceSphere-v1", obs_mode="none", num_envs=1)
    try:
        env.reset(seed=0)
        np.testing.assert_allclose(actor_half(env.unwrapped.obj), [0.02] * 3, atol=1e-6)
        half, centre = actor_box(env.unwrapped.bin)
        np.testing.assert_allclose(half, [0.025, 0.025, 0.0075], atol=1e-6)
        np.testing.assert_allclose(centre, [0.0, 0.0, 0.005], atol=1e-6)
    finally:
        env.close()
    env = gym.make("TwoRobotStackCube-v1", obs_mode="none", num_envs=1)
    try:
        env.reset(seed=0)
        disc = env.unwrapped.goal_region
        radius = float(env.unwrapped.goal_radius)
        half = actor_upright_half(disc)
        np.testing.assert_allclose(half[:2], [radius, radius], atol=1e-6)
        assert half[2] < 1e-4
    finally:
        env.close()


@pytest.mark.slow
def test_the_world_reports_each_size_and_its_source():
    """Our scene's sizes come from the task file, ManiSkill's own env's from the actors."""
    from goc_maniskill.frames import object_sizes
    from goc_maniskill.world import ManiSkillWorld

    from goc_framework.model.task_file import load_task

    for env_id, task_name, source, want in (
        ("StackCube-v1", "stack_cube", "world", {"cubeA": 0.02, "cubeB": 0.02}),
        (None, "block_stacking", "task", None),
    ):
        world = ManiSkillWorld(id=env_id)
        try:
            task = load_task(task_name)
            world.reset(task, 0)
            specs = getattr(world.env, "specs", [])
            sizes = object_sizes(world.binding.objects, specs)
            assert {s for _, s in sizes.values()} == {source}
            if want is None:
                want = {s.name: np.asarray(s.half, float) for s in specs}
            for name, (half, _) in sizes.items():
                np.testing.assert_allclose(half, np.broadcast_to(want[name], (3,)), atol=1e-6)
        finally:
            world.close()


def test_a_disc_built_along_x_and_turned_flat_is_thin_in_z():
    """A ManiSkill target (cylinders along local ``x``, turned by pi/2 about ``y``)."""
    from goc_maniskill.shapes import upright_half

    w, y = np.cos(np.pi / 4), np.sin(np.pi / 4)  # pi/2 about y
    np.testing.assert_allclose(upright_half([1e-5, 0.1, 0.1], [w, 0, y, 0]), [0.1, 0.1, 1e-5])
    turned = [np.cos(0.3), 0, 0, np.sin(0.3)]  # 0.6 rad about z: upright, nothing changes
    np.testing.assert_allclose(upright_half([0.01, 0.02, 0.03], turned), [0.01, 0.02, 0.03])
