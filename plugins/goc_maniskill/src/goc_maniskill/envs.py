"""ManiSkill environments built from goc-framework task files (registered on import).

``GocTaskScene-v1`` builds any task file's ``scene``: a table whose top is ``z = 0``, one Panda
per agent at its ``base`` facing the table centre, and the ``scene.objects`` as rigid bodies
(cubes and boxes solid, cups open at the top), each in its ``color`` (the palette's default
for its place when the task file names none: red, green, blue, ...). The named environments
are that scene for one task each. All share one success check: the task's goal constraints
hold on the bodies' true positions, every body is at rest, and every gripper is open.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building import actors
from mani_skill.utils.building.ground import build_ground
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from goc_framework.errors import ConfigError, choices
from goc_framework.model.colors import default_color
from goc_framework.model.geometry import quat_to_matrix as quat_matrix
from goc_framework.model.graph import TaskGraph
from goc_framework.model.scene import ObjectSpec, jittered_xy, parse_objects, stacked_centres
from goc_framework.model.task_file import load_task
from goc_maniskill.binding import body_point
from goc_maniskill.kinematics import home_qpos

REST_QPOS = np.array(
    [0.0, np.pi / 8, 0.0, -5 * np.pi / 8, 0.0, 3 * np.pi / 4, np.pi / 4, 0.04, 0.04]
)
"""The Panda's rest joint positions [rad] (fingers open, [m])."""
TABLE_DEPTH = 0.9
"""Thickness of the table; the floor lies this far below its top [m]."""
GOAL_SLACK = 0.005
"""Extra tolerance of the goal constraints on physical poses [m]."""
REST_SPEED = 0.05
"""A body with a slower linear speed counts as at rest [m/s]."""
OPEN_FINGER = 0.035
"""A gripper counts as open when both finger joints exceed this [m]."""
CUP_WALL = 0.006
"""Wall thickness of a cup [m]."""
CUP_DENSITY = 400.0
"""Density of a cup's walls [kg/m^3] (light plastic: a cup held by its handle stays level)."""
LIQUID_FRACTION = 0.8
"""Default share of the drops that must end in the container (``scene.liquid.fraction``)."""


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion ``(w, x, y, z)`` of a rotation by ``yaw`` [rad] about ``z``."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def base_pose(base: np.ndarray) -> sapien.Pose:
    """An arm's base pose: at ``base``, its ``x`` axis toward the table centre."""
    yaw = float(np.arctan2(-base[1], -base[0]))
    return sapien.Pose(p=[float(base[0]), float(base[1]), float(base[2])], q=yaw_quat(yaw))


def _task(task: TaskGraph | str) -> TaskGraph:
    graph = load_task(task) if isinstance(task, str) else task
    if not graph.scene or "objects" not in graph.scene:
        raise ConfigError(f"task {graph.name!r} has no `scene.objects`; ManiSkill needs a scene")
    missing = [a.name for a in graph.agents if a.base is None]
    if missing:
        raise ConfigError(
            f"task {graph.name!r}: agents {missing} have no `base`; the ManiSkill world "
            "mounts one Panda per agent at its base"
        )
    return graph


def _liquid(raw: Any, specs: list[ObjectSpec]) -> dict[str, Any]:
    """Validate ``scene.liquid`` (``{cup, container, count, radius, fraction}``); ``{}`` if absent.

    Raises:
        ConfigError: A field is missing or names an object that is not a cup.
    """
    if not raw:
        return {}
    cups = [s.name for s in specs if s.kind == "cup"]
    where = "scene.liquid"
    if not isinstance(raw, dict):
        raise ConfigError(f"{where} must be a mapping {{cup, container, count, radius}}")
    for key in ("cup", "container"):
        if raw.get(key) not in cups:
            raise ConfigError(f"{where}.{key}={raw.get(key)!r}; valid (cups): {choices(cups)}")
    unknown = sorted(set(raw) - {"cup", "container", "count", "radius", "fraction"})
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {unknown}; valid: cup, container, count, radius, fraction"
        )
    count, radius = int(raw.get("count", 8)), float(raw.get("radius", 0.008))
    fraction = float(raw.get("fraction", LIQUID_FRACTION))
    if count < 1 or radius <= 0 or not 0 < fraction <= 1:
        raise ConfigError(
            f"{where}: count must be >= 1, radius > 0 and fraction in (0, 1], got "
            f"{count}, {radius}, {fraction}"
        )
    return {
        "cup": raw["cup"],
        "container": raw["container"],
        "count": count,
        "radius": radius,
        "fraction": fraction,
    }


def layout(specs: list[ObjectSpec], seed: int, yaw_jitter: float) -> list[tuple[np.ndarray, float]]:
    """Seeded body centres [m] and yaws [rad]: the kinematic world's ``x, y`` layout, then yaws.

    Bodies whose footprints overlap stack, lowest nominal ``z`` first.
    """
    rng = np.random.default_rng(seed)
    xy = jittered_xy(specs, rng)
    yaws = (
        rng.uniform(-yaw_jitter, yaw_jitter, len(specs)) if yaw_jitter > 0 else np.zeros(len(specs))
    )
    centres = stacked_centres(specs, xy, 0.0)
    return [(c, float(yaw)) for c, yaw in zip(centres, yaws, strict=True)]


def _build_cup(scene: Any, spec: ObjectSpec, colour: tuple[float, ...]) -> Any:
    """An open-top box: a floor and four walls of thickness :data:`CUP_WALL`, and its handle."""
    hx, hy, hz = (float(v) for v in spec.half)
    w = CUP_WALL / 2
    parts: list[tuple[tuple[float, ...], tuple[float, ...]]] = [
        ((0.0, 0.0, -hz + w), (hx, hy, w)),
        ((hx - w, 0.0, 0.0), (w, hy, hz)),
        ((-hx + w, 0.0, 0.0), (w, hy, hz)),
        ((0.0, hy - w, 0.0), (hx, w, hz)),
        ((0.0, -hy + w, 0.0), (hx, w, hz)),
    ]
    handle = spec.handle_box()
    if handle is not None:
        parts.append((tuple(float(v) for v in handle[0]), tuple(float(v) for v in handle[1])))
    builder = scene.create_actor_builder()
    material = sapien.render.RenderMaterial(base_color=[*colour, 1.0])
    for centre, half in parts:
        builder.add_box_collision(
            sapien.Pose(p=list(centre)), half_size=list(half), density=CUP_DENSITY
        )
        builder.add_box_visual(sapien.Pose(p=list(centre)), half_size=list(half), material=material)
    builder.initial_pose = sapien.Pose(p=[0.0, 0.0, hz])
    return builder.build(name=spec.name)


@register_env("GocTaskScene-v1", max_episode_steps=1200)
class TaskSceneEnv(BaseEnv):
    """The scene of a goc-framework task file.

    **Task Description:**
    The task graph's agents are Pandas mounted at their ``base`` on a table (top at ``z = 0``),
    facing its centre; ``scene.objects`` are rigid bodies on the table. What to do is the task
    graph's: a planner (GoC-MPC) acts through ``pd_joint_pos``.

    **Randomizations:**
    - Each body's ``x, y`` is jittered by ``+-jitter`` of its ``scene.objects`` entry, with the
      same seeded draw as the kinematic world (same seed, same layout).
    - Each body's yaw is uniform in ``+-yaw_jitter`` [rad].

    **Success Conditions:**
    - Every goal constraint of the task holds on the bodies' true positions (tolerances plus
      :data:`GOAL_SLACK`);
    - every body is at rest (speed below :data:`REST_SPEED`);
    - every gripper is open (nothing held);
    - with ``scene.liquid``: at least ``fraction`` of the drops lie in the container and
      none outside both cups.

    Args:
        task: A task graph or the name/path of a task file.
        yaw_jitter: Half-width of the uniform body yaw [rad].
        render_size: Width and height of the video camera [px].
        camera_size: Width and height of the RGB-D cameras [px].
        num_cameras: RGB-D cameras above the table (1: ``base_camera``; 2: and
            ``opposite_camera`` across the table).
        home_inset: The arms start with the TCP this far in front of their base [m]
        home_height: ... and this high above the table, pointing down [m].
    """

    SUPPORTED_REWARD_MODES = ("none",)
    SUPPORTED_OBS_MODES = ("none", "state_dict", "state", "sensor_data", "rgb+depth+segmentation")
    default_task: str = ""

    def __init__(
        self,
        *args: Any,
        task: TaskGraph | str | None = None,
        yaw_jitter: float = 0.4,
        render_size: int = 384,
        camera_size: int = 256,
        num_cameras: int = 2,
        home_inset: float = 0.3,
        home_height: float = 0.2,
        robot_uids: Any = None,
        **kwargs: Any,
    ) -> None:
        chosen = task if task is not None else self.default_task
        if not chosen:
            raise ConfigError("GocTaskScene-v1 needs a task (task=<name, path or TaskGraph>)")
        self.task = _task(chosen)
        self.specs = parse_objects(self.task.scene["objects"])
        self.yaw_jitter = float(yaw_jitter)
        self.home = (float(home_inset), float(home_height))
        self._home_qpos: list[np.ndarray] = []
        self.render_size = int(render_size)
        self.camera_size = int(camera_size)
        self.num_cameras = int(num_cameras)
        self.fixed = {
            k: np.asarray(s.position, float)
            for k, s in self.task.keypoints.items()
            if s.object is None and s.position is not None
        }
        self.bodies: dict[str, Any] = {}
        self.liquid = _liquid(self.task.scene.get("liquid"), self.specs)
        uids = tuple(["panda"] * self.task.num_agents)
        super().__init__(*args, robot_uids=uids if len(uids) > 1 else uids[0], **kwargs)

    # -- scene ------------------------------------------------------------------------------
    @property
    def _default_sensor_configs(self) -> list[CameraConfig]:
        # high above two opposite table edges, looking down at its centre: what one arm
        # hides from one camera, the other usually sees
        size = self.camera_size
        eyes = {"base_camera": [0.45, 0.0, 1.0], "opposite_camera": [-0.45, 0.0, 1.0]}
        return [
            CameraConfig(
                name,
                sapien_utils.look_at(eye=eye, target=[0.0, 0.0, 0.0]),
                size,
                size,
                1.0,
                0.01,
                100,
            )
            for name, eye in list(eyes.items())[: self.num_cameras]
        ]

    @property
    def _default_human_render_camera_configs(self) -> CameraConfig:
        pose = sapien_utils.look_at(eye=[0.8, -0.8, 1.0], target=[0.0, 0.0, 0.05])
        size = self.render_size
        return CameraConfig("render_camera", pose, size, size, 1.0, 0.01, 100)

    def _load_agent(self, options: dict) -> None:
        poses = [base_pose(np.asarray(a.base, float)) for a in self.task.agents]
        super()._load_agent(options, poses if len(poses) > 1 else poses[0])

    def _load_scene(self, options: dict) -> None:
        extent = max(
            0.9, *(np.abs(np.asarray(a.base, float)[:2]).max() + 0.3 for a in self.task.agents)
        )
        builder = self.scene.create_actor_builder()
        half = [extent, extent, TABLE_DEPTH / 2]
        pose = sapien.Pose(p=[0.0, 0.0, -TABLE_DEPTH / 2])
        builder.add_box_collision(pose, half_size=half)
        table_mat = sapien.render.RenderMaterial(base_color=[0.75, 0.65, 0.5, 1.0])
        builder.add_box_visual(pose, half_size=half, material=table_mat)
        builder.initial_pose = sapien.Pose()
        self.table = builder.build_kinematic(name="table")
        self.ground = build_ground(self.scene, altitude=-TABLE_DEPTH)
        for spec in self.specs:
            colour = spec.color or default_color(0)  # parse_objects gives every spec one
            if spec.kind == "cup":
                self.bodies[spec.name] = _build_cup(self.scene, spec, colour)
            else:
                self.bodies[spec.name] = actors.build_box(
                    self.scene,
                    half_sizes=[float(h) for h in spec.half],
                    color=[*colour, 1.0],
                    name=spec.name,
                    initial_pose=sapien.Pose(p=[0.0, 0.0, float(spec.half[2])]),
                )
        self.drops = self._build_liquid()
        self.markers = {
            k: actors.build_red_white_target(
                self.scene,
                radius=0.03,
                thickness=1e-4,
                name=f"marker_{k}",
                add_collision=False,
                body_type="kinematic",
                initial_pose=sapien.Pose(p=[float(p[0]), float(p[1]), 1e-3]),
            )
            for k, p in self.fixed.items()
            if p[2] <= 0.05
        }

    def _build_liquid(self) -> list[Any]:
        """``scene.liquid``: small spheres in a cup (``{cup, container, count, radius}``)."""
        spec = self.liquid
        if not spec:
            return []
        return [
            actors.build_sphere(
                self.scene,
                radius=spec["radius"],
                color=[0.2, 0.5, 1.0, 1.0],
                name=f"drop{i}",
                initial_pose=sapien.Pose(p=[0.0, 0.0, 1.0 + i]),
            )
            for i in range(spec["count"])
        ]

    def _fill_cup(self) -> None:
        """Stack the drops in the cup: a 2 x 2 grid per layer, from its floor up."""
        spec = self.liquid
        cup = self.bodies[spec["cup"]]
        centre = cup.pose.p[0].cpu().numpy().astype(float)
        half = next(s.half for s in self.specs if s.name == spec["cup"])
        r = spec["radius"]
        step = min(half[0], half[1]) - CUP_WALL - r
        offsets = [(-1, -1), (1, 1), (-1, 1), (1, -1)]
        for i, drop in enumerate(self.drops):
            ox, oy = offsets[i % 4]
            z = centre[2] - half[2] + CUP_WALL + r + 2.05 * r * (i // 4)
            p = [centre[0] + 0.5 * ox * step, centre[1] + 0.5 * oy * step, z]
            drop.set_pose(Pose.create_from_pq(p=torch.tensor([p], dtype=torch.float32)))
            drop.set_linear_velocity(torch.zeros((1, 3)))

    def liquid_state(self) -> dict[str, int]:
        """How many drops are in the container, in the cup, and spilled (anywhere else)."""
        spec = self.liquid
        if not spec:
            return {}
        counts = {"in_container": 0, "in_cup": 0, "spilled": 0}
        boxes = {}
        for key in ("container", "cup"):
            name = spec[key]
            pose = self.bodies[name].pose
            c = pose.p[0].cpu().numpy().astype(float)
            rot = quat_matrix(pose.q[0].cpu().numpy().astype(float))
            boxes[key] = (c, rot, next(s.half for s in self.specs if s.name == name))
        for drop in self.drops:
            p = drop.pose.p[0].cpu().numpy().astype(float)
            inside = [
                k for k, (c, rot, h) in boxes.items() if np.all(np.abs(rot.T @ (p - c)) <= h + 1e-3)
            ]
            if "container" in inside:
                counts["in_container"] += 1
            elif "cup" in inside:
                counts["in_cup"] += 1
            else:
                counts["spilled"] += 1
        return counts

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict) -> None:
        seed = int(options.get("layout_seed", int(self._episode_seed[0])))
        for spec, (centre, yaw) in zip(
            self.specs, layout(self.specs, seed, self.yaw_jitter), strict=True
        ):
            body = self.bodies[spec.name]
            body.set_pose(
                Pose.create_from_pq(
                    p=torch.tensor(centre[None], dtype=torch.float32),
                    q=torch.tensor(yaw_quat(yaw)[None], dtype=torch.float32),
                )
            )
            body.set_linear_velocity(torch.zeros((1, 3)))
            body.set_angular_velocity(torch.zeros((1, 3)))
        if self.drops:
            self._fill_cup()
        agents = self.arm_agents
        for agent, agent_spec in zip(agents, self.task.agents, strict=True):
            agent.robot.set_pose(base_pose(np.asarray(agent_spec.base, float)))
        if not self._home_qpos:
            self._home_qpos = [home_qpos(a.robot, *self.home, REST_QPOS) for a in agents]
        for agent, qpos in zip(agents, self._home_qpos, strict=True):
            agent.reset(torch.tensor(qpos[None], dtype=torch.float32))

    @property
    def arm_agents(self) -> list[Any]:
        """The Panda agents, in task order."""
        return list(self.agent.agents) if hasattr(self.agent, "agents") else [self.agent]

    def set_fixed(self, name: str, position: np.ndarray) -> None:
        """Move the fixed keypoint ``name`` (and its marker) to ``position`` [m]."""
        self.fixed[name] = np.asarray(position, float).copy()
        if name in self.markers:
            p = torch.tensor([[position[0], position[1], 1e-3]], dtype=torch.float32)
            self.markers[name].set_pose(Pose.create_from_pq(p=p, q=self.markers[name].pose.q))

    # -- success ----------------------------------------------------------------------------
    def keypoints(self) -> dict[str, np.ndarray]:
        """Keypoint name -> true position [m]: body points (centres, offsets) and fixed points."""
        out = {k: p.copy() for k, p in self.fixed.items()}
        for k, s in self.task.keypoints.items():
            if s.object is not None:
                pose = self.bodies[s.object].pose
                if s.offset is None:
                    out[k] = pose.p[0].cpu().numpy().astype(float)
                else:
                    out[k] = body_point(pose, s.offset)
        return out

    def evaluate(self) -> dict[str, torch.Tensor]:
        """Goal constraints, bodies at rest, grippers open (see the class docstring)."""
        kps = self.keypoints()
        worst = 0.0
        for c in self.task.goal:
            z = np.concatenate([kps[op.ref] for op in c.operands])
            phi = c.value(z)
            if phi.size:
                worst = max(worst, float(phi.max()))
        speeds = [float(torch.linalg.norm(b.linear_velocity[0])) for b in self.bodies.values()]
        at_rest = max(speeds, default=0.0) < REST_SPEED
        fingers = [a.robot.get_qpos()[0, 7:9] for a in self.arm_agents]
        released = all(bool((f > OPEN_FINGER).all()) for f in fingers)
        goal = worst <= GOAL_SLACK
        out = {
            "goal_holds": torch.tensor([goal]),
            "goal_violation": torch.tensor([worst]),
            "at_rest": torch.tensor([at_rest]),
            "released": torch.tensor([released]),
        }
        poured = True
        if self.liquid:
            drops = self.liquid_state()
            need = int(np.ceil(self.liquid["fraction"] * self.liquid["count"]))
            poured = drops["in_container"] >= need and drops["spilled"] == 0
            out["poured"] = torch.tensor([poured])
            out.update({f"drops_{k}": torch.tensor([v]) for k, v in drops.items()})
        out["success"] = torch.tensor([goal and at_rest and released and poured])
        return out

    def _get_obs_extra(self, info: dict) -> dict:
        return {}


@register_env("GocBlockStacking-v1", max_episode_steps=1200)
class BlockStackingEnv(TaskSceneEnv):
    """Block stacking (paper Table I): ``tasks/block_stacking.yaml``.

    **Task Description:**
    Two Pandas face each other across a table with three cubes (red, green, blue); the cubes
    end as a tower of three at the goal marker, red at the bottom, blue on top.

    **Randomizations:**
    - Each cube's ``x, y`` is jittered by +-3 cm; its yaw is uniform in ``+-yaw_jitter``.

    **Success Conditions:**
    - red within 1 cm (per axis) of the goal, green on red and blue on green (``x, y`` within
      1 cm, height 4 cm +- 1 cm), each with 5 mm slack;
    - every cube at rest and both grippers open.
    """

    default_task = "block_stacking"


@register_env("GocPickAndPour-v1", max_episode_steps=1500)
class PickAndPourEnv(TaskSceneEnv):
    """Pick-and-pour (paper Table II): ``tasks/pick_and_pour.yaml``.

    **Task Description:**
    Two Pandas face each other across a table. The left one's cup holds small spheres (the
    "liquid"); the right one's container has a handle. Both grasp their cup (the container
    by its handle, so the hand stays off the opening); they meet at the pouring spot, where
    the container stands on the table still held, the cup is tilted over it until the
    spheres run out and comes back upright; both cups are put down apart.

    **Randomizations:**
    - Each cup's ``x, y`` is jittered by +-3 cm; its yaw is uniform in ``+-yaw_jitter``.

    **Success Conditions:**
    - at least 80 % of the spheres in the container, none outside both cups;
    - both cups at their put-down spots (1 cm per axis, 5 mm slack), at rest, both grippers
      open.
    """

    default_task = "pick_and_pour"


@register_env("GocMultiArmStacking-v1", max_episode_steps=4000)
class MultiArmStackingEnv(TaskSceneEnv):
    """Multi-arm stacking (paper Table IV): ``tasks/multi_stacking_{N}x{M}.yaml``.

    **Task Description:**
    ``M`` in {2, 3, 4} Pandas around a round table, ``N`` in {5, 8, 11} cubes on a ring; the
    cubes end in towers of up to three at goal markers near the centre (the task graph of
    :func:`goc_framework.model.generators.multi_arm_stacking`).

    **Randomizations:**
    - Each cube's ``x, y`` is jittered by +-2 cm; its yaw is uniform in ``+-yaw_jitter``.

    **Success Conditions:**
    - every tower's cubes in place (goal and stacking constraints with 5 mm slack);
    - every cube at rest and every gripper open.

    Args:
        num_cubes: ``N``.
        num_arms: ``M``.
    """

    def __init__(self, *args: Any, num_cubes: int = 8, num_arms: int = 3, **kwargs: Any) -> None:
        if "task" not in kwargs or kwargs["task"] is None:
            kwargs["task"] = f"multi_stacking_{int(num_cubes)}x{int(num_arms)}"
        super().__init__(*args, **kwargs)


def missing_assets(env_id: str) -> list[str]:
    """The asset ids a registered ManiSkill env needs that are not downloaded.

    ManiSkill's own check, which would otherwise ask on stdin and exit.
    """
    from mani_skill.utils import assets
    from mani_skill.utils.registration import REGISTERED_ENVS

    missing: list[str] = []
    for asset_id in REGISTERED_ENVS[env_id].asset_download_ids or []:
        ids = (
            assets.expand_data_group_into_individual_data_source_ids(asset_id)
            if asset_id in assets.DATA_GROUPS
            else [asset_id]
        )
        missing += [a for a in ids if not assets.is_data_source_downloaded(a)]
    return missing


def make_env(
    env_id: str | None,
    task: TaskGraph,
    control_mode: str,
    max_episode_steps: int | None,
    backends: tuple[str, str],
    render_size: int,
    video_dir: str | None,
    obs_mode: str = "none",
) -> Any:
    """``gym.make`` a ManiSkill env for ``task`` (ours get the task), wrapped for video if asked.

    Args:
        env_id: Registered env id; ``None`` for ``GocTaskScene-v1``.
        task: The task graph (passed to our envs; others are bound by actor names).
        control_mode: ManiSkill control mode.
        max_episode_steps: Step limit; ``None`` keeps the env's.
        backends: ``(sim_backend, render_backend)``.
        render_size: Video frame size of our envs [px].
        video_dir: Record mp4 videos there (``RecordEpisode``); ``None`` for none.
        obs_mode: ManiSkill observation mode.

    Raises:
        ConfigError: ``env_id`` is not a registered ManiSkill env (the message lists them).
    """
    import gymnasium as gym
    from mani_skill.utils.registration import REGISTERED_ENVS

    torch.set_num_threads(1)
    eid = env_id or "GocTaskScene-v1"
    if eid not in REGISTERED_ENVS:
        raise ConfigError(
            f"env.id={eid!r} is not a registered ManiSkill env; valid: {choices(REGISTERED_ENVS)}"
        )
    kwargs: dict[str, Any] = {
        "obs_mode": obs_mode,
        "sim_backend": backends[0],
        "render_backend": backends[1],
        "control_mode": control_mode,
    }
    if missing := missing_assets(eid):
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        raise ConfigError(
            f"env.id={eid!r} needs ManiSkill assets that are not installed here: "
            f"{', '.join(missing[:5])}{more} (python -m mani_skill.utils.download_asset "
            f"{eid}, where the network reaches ManiSkill's asset hosts)"
        )
    if issubclass(REGISTERED_ENVS[eid].cls, TaskSceneEnv):
        kwargs.update(task=task, render_size=render_size, reward_mode="none")
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = int(max_episode_steps)
    if video_dir is not None:
        kwargs["render_mode"] = "rgb_array"
    try:
        env = gym.make(eid, **kwargs)
    except ImportError as exc:
        raise ConfigError(f"env.id={eid!r} needs a package that is not installed: {exc}") from exc
    if video_dir is not None:
        from mani_skill.utils.wrappers.record import RecordEpisode

        base: Any = env.unwrapped  # a ManiSkill BaseEnv (mani_skill has no type information)
        fps = round(float(base.control_freq))
        env = RecordEpisode(
            env, output_dir=video_dir, save_trajectory=False, save_video=True, video_fps=fps
        )
    return env
