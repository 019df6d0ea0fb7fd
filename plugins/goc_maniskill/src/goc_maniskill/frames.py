"""ManiSkill camera observations as the framework's ``Observation.frames``.

``frames = {"cameras": {NAME: {"rgb", "depth", "segmentation", "intrinsic", "extrinsic"}},
"objects": {OBJECT: {"id", "half", "half_source", "color"}}}``: ``rgb`` ``(H, W, 3)``
uint8, ``depth`` ``(H, W)`` [m] (0 = no return), ``segmentation`` ``(H, W)`` int (an
object's pixels carry its ``id``), ``intrinsic`` ``K`` ``(3, 3)`` and ``extrinsic``
``[R | t]`` ``(3, 4)`` (world -> camera, OpenCV axes: ``x`` right, ``y`` down, ``z``
forward), ``half`` the object's half extents [m] in its upright body frame (``z`` up,
turned with the body's yaw) and ``color`` its ``(r, g, b)`` in ``[0, 1]`` (``None`` where
unknown).

``half_source`` says where ``half`` comes from: ``"task"`` (a scene built from the task
file's specs), ``"world"`` (ManiSkill's own env ids: the box around the actor's collision
shapes, else its visual shapes, in its upright frame at reset,
:func:`goc_maniskill.shapes.actor_upright_half`) or ``None`` (no bounded shape). Colours
come only from the task's specs (``perception.colors`` gives them for ManiSkill's own env
ids).

``frames["given"] = {OBJECT: position (3,) [m]}``: the bound objects the env hides from its
cameras (ManiSkill's ``_hidden_objects``, e.g. ``goal_site`` of ``PickCube-v1``). Their
positions are part of the task the env states (its observation's ``goal_pos``), which no
camera can see (:func:`given_positions`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

MM = 1e-3


def _np(value: Any) -> np.ndarray:
    return np.asarray(value.cpu() if hasattr(value, "cpu") else value)


Size = tuple[np.ndarray | None, str | None]
"""An object's half extents ``h`` ``(3,)`` [m] (or ``None``) and their source."""


def object_sizes(objects: dict[str, Any], specs: list[Any]) -> dict[str, Size]:
    """Object -> ``(half, half_source)``: the task's spec where it has one, else the actor's.

    Args:
        objects: Object name -> bound ManiSkill actor.
        specs: The scene's object specs (those of a scene built from the task; else none).
    """
    from goc_maniskill.shapes import actor_upright_half

    given = {s.name: np.asarray(s.half, float) for s in specs}
    out: dict[str, Size] = {}
    for name, actor in objects.items():
        if name in given:
            out[name] = (given[name], "task")
            continue
        half = actor_upright_half(actor)
        out[name] = (half, None if half is None else "world")
    return out


def given_positions(env: Any, objects: dict[str, Any]) -> dict[str, np.ndarray]:
    """Object -> position ``(3,)`` [m] of the bound objects hidden from the env's cameras.

    Args:
        env: The (unwrapped) ManiSkill env; its ``_hidden_objects`` are not rendered.
        objects: Object name -> bound actor.
    """
    hidden = list(getattr(env, "_hidden_objects", []))
    names = {getattr(h, "name", None) for h in hidden}
    return {
        name: _np(actor.pose.p).reshape(-1, 3)[0].astype(float)
        for name, actor in objects.items()
        if any(h is actor for h in hidden) or getattr(actor, "name", None) in names
    }


def frames(
    obs: Any,
    objects: dict[str, Any],
    specs: list[Any],
    sizes: dict[str, Size] | None = None,
    given: dict[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Convert a ManiSkill ``rgb+depth+segmentation`` observation (batch of one).

    Args:
        obs: The env's observation.
        objects: Object name -> bound actor.
        specs: The scene's object specs (empty for ManiSkill's own env ids).
        sizes: :func:`object_sizes` of ``objects`` (computed here when ``None``; a world
            computes it once per reset, bodies being rigid).
        given: :func:`given_positions` of the hidden objects (``None``: none).
    """
    if sizes is None:
        sizes = object_sizes(objects, specs)
    colors = {s.name: s.color for s in specs}
    cams = {}
    for name, data in obs["sensor_data"].items():
        param = obs["sensor_param"][name]
        cams[name] = {
            "rgb": _np(data["rgb"])[0],
            "depth": _np(data["depth"])[0, ..., 0].astype(float) * MM,
            "segmentation": _np(data["segmentation"])[0, ..., 0].astype(int),
            "intrinsic": _np(param["intrinsic_cv"])[0].astype(float),
            "extrinsic": _np(param["extrinsic_cv"])[0].astype(float),
        }
    ids = {}
    for name, actor in objects.items():
        scene_id = _np(actor.per_scene_id).reshape(-1)
        half, source = sizes.get(name, (None, None))
        ids[name] = {
            "id": int(scene_id[0]),
            "half": half,
            "half_source": source,
            "color": colors.get(name),
        }
    return {"cameras": cams, "objects": ids, "given": dict(given or {})}
