"""The world suite: the ``reset`` / ``step`` / ``disturb`` contract of an ``env`` plugin.

Checks:

- a reset returns an observation of the task's shapes: ``q``, ``qd`` ``(M, 4)``,
  ``gripper_closed`` ``(M,)``, finite, and every task keypoint at a finite ``(3,)``;
- a seeded reset is reproducible: the same seed gives the same observation, also after
  steps and a reset with another seed;
- a step with a well-formed command (hold still) returns an observation of the same shapes,
  ``control_dt`` later;
- ``step`` before any ``reset`` raises a :class:`~goc_framework.errors.GocError`;
- ``step`` rejects a command with a field of the wrong shape (``positions``,
  ``velocities``, ``gripper_close``) with a ``GocError`` naming the field;
- an unknown disturbance raises a ``GocError`` naming it and listing the valid kinds
  (``disturbance_kinds``); a known kind with an unknown parameter lists its parameters;
- ``evaluate()`` after a reset returns an :class:`~goc_framework.interfaces.world.Evaluation`.

A world that knowingly does not check a field names it in ``known_gaps`` (field -> why):
that check is then an expected failure (strict: it fails once the world checks it).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import replace
from types import MappingProxyType
from typing import Any

import numpy as np
import pytest

from goc_framework.errors import GocError
from goc_framework.interfaces.world import Command, Evaluation, Observation, World
from goc_framework.model.graph import TaskGraph
from goc_framework.model.task_file import load_task
from goc_framework.testing.backends import Backend, resolve
from goc_framework.testing.suites import suite_class

FIELDS = ("positions", "velocities", "gripper_close")
"""The command fields whose shapes ``step`` must check."""
UNKNOWN = "no_such_disturbance"


def hold_still(obs: Observation, dt: float) -> Command:
    """A one-sample command that keeps every agent where ``obs`` has it, grippers unchanged."""
    m = obs.q.shape[0]
    return Command(
        dt=dt,
        positions=np.asarray(obs.q, float)[None].copy(),
        velocities=np.zeros((1, m, 4)),
        gripper_close=np.asarray(obs.gripper_closed, bool).copy(),
    )


def misshapen(command: Command, field: str) -> Command:
    """``command`` with ``field`` for one agent too many (and, for trajectories, 3 columns)."""
    m = command.gripper_close.shape[0]
    if field == "gripper_close":
        return replace(command, gripper_close=np.zeros(m + 1, dtype=bool))
    bad = np.zeros((1, m + 1, 3))
    if field == "positions":
        return replace(command, positions=bad)
    return replace(command, velocities=bad)


def assert_shapes(obs: Observation, task: TaskGraph) -> None:
    """``obs`` has the task's agents and keypoints, all finite."""
    assert isinstance(obs, Observation)
    m = task.num_agents
    assert np.asarray(obs.q).shape == (m, 4) and np.all(np.isfinite(obs.q))
    assert np.asarray(obs.qd).shape == (m, 4) and np.all(np.isfinite(obs.qd))
    assert np.asarray(obs.gripper_closed).shape == (m,)
    assert np.isfinite(obs.t)
    missing = set(task.keypoints) - set(obs.keypoints)
    assert not missing, f"keypoints missing from the observation: {sorted(missing)}"
    for name, position in obs.keypoints.items():
        p = np.asarray(position, float)
        assert p.shape == (3,) and np.all(np.isfinite(p)), (name, p)


def assert_same(a: Observation, b: Observation, atol: float) -> None:
    """Two observations equal to ``atol``: time, configurations, grippers and keypoints."""
    assert a.t == pytest.approx(b.t, abs=atol)
    np.testing.assert_allclose(a.q, b.q, atol=atol, rtol=0.0)
    np.testing.assert_allclose(a.qd, b.qd, atol=atol, rtol=0.0)
    np.testing.assert_array_equal(a.gripper_closed, b.gripper_closed)
    assert set(a.keypoints) == set(b.keypoints)
    for name in a.keypoints:
        np.testing.assert_allclose(a.keypoints[name], b.keypoints[name], atol=atol, rtol=0.0)


class WorldChecks:
    """The checks; :func:`world_suite` binds them to a world (``backend``, ``task``...)."""

    task_spec: Any = "block_stacking"
    seed: int = 0
    atol: float = 1e-9
    steps: int = 2
    known_gaps: Mapping[str, str] = MappingProxyType({})

    @pytest.fixture(scope="class")
    @classmethod
    def task(cls) -> TaskGraph:
        """The task the world is reset on."""
        return load_task(cls.task_spec)

    @pytest.fixture(scope="class")
    @classmethod
    def world(cls, backend: Backend) -> Iterator[World]:
        """One world for the class."""
        made = backend.make()
        assert isinstance(made, World), f"{backend.name} is not a World"
        yield made
        made.close()

    @pytest.fixture(scope="class")
    @classmethod
    def start(cls, world: World, task: TaskGraph) -> Observation:
        """The observation of the world's first reset (seed :attr:`seed`)."""
        return world.reset(task, cls.seed)

    def test_is_a_world_named_like_its_entry_point(self, world: World, backend: Backend) -> None:
        """A ``World`` with a positive ``control_dt`` and its registered ``name``."""
        assert world.control_dt > 0
        if backend.entry is not None:
            assert world.name == backend.entry

    def test_reset_observes_the_task(self, start: Observation, task: TaskGraph) -> None:
        """A reset's observation has the task's shapes and keypoints."""
        assert_shapes(start, task)

    def test_seeded_reset_is_reproducible(
        self, world: World, start: Observation, task: TaskGraph
    ) -> None:
        """The same seed, after steps and another seed's reset: the first reset's observation."""
        for _ in range(self.steps):
            world.step(hold_still(start, world.control_dt))
        world.reset(task, self.seed + 1)
        again = world.reset(task, self.seed)
        assert_same(start, again, self.atol)

    def test_a_well_formed_step_observes_control_dt_later(
        self, world: World, start: Observation, task: TaskGraph
    ) -> None:
        """Holding still: observations of the task's shapes, ``control_dt`` apart."""
        one = world.step(hold_still(start, world.control_dt))
        two = world.step(hold_still(one, world.control_dt))
        assert_shapes(one, task)
        assert_shapes(two, task)
        assert two.t == pytest.approx(one.t + world.control_dt, rel=1e-6)

    def test_step_before_reset_is_an_error(self, backend: Backend, task: TaskGraph) -> None:
        """A fresh world refuses a step with a ``GocError``."""
        fresh = backend.make()
        m = task.num_agents
        command = Command(0.05, np.zeros((1, m, 4)), np.zeros((1, m, 4)), np.zeros(m, bool))
        try:
            with pytest.raises(GocError):
                fresh.step(command)
        finally:
            fresh.close()

    @pytest.mark.parametrize("field", FIELDS)
    def test_step_rejects_a_misshapen_command_naming_the_field(
        self, world: World, start: Observation, field: str, request: pytest.FixtureRequest
    ) -> None:
        """One agent too many in ``field``: a ``GocError`` whose message names it."""
        if field in self.known_gaps:
            request.applymarker(pytest.mark.xfail(reason=self.known_gaps[field], strict=True))
        bad = misshapen(hold_still(start, world.control_dt), field)
        with pytest.raises(GocError, match=field):
            world.step(bad)

    def test_an_unknown_disturbance_lists_the_valid_ones(
        self, world: World, start: Observation
    ) -> None:
        """A ``GocError`` naming the unknown kind and every kind the world declares."""
        with pytest.raises(GocError) as raised:
            world.disturb(UNKNOWN)
        message = str(raised.value)
        assert UNKNOWN in message
        for kind in world.disturbance_kinds or {}:
            assert kind in message, f"{kind!r} not listed in: {message}"

    def test_an_unknown_disturbance_parameter_lists_the_valid_ones(
        self, world: World, start: Observation
    ) -> None:
        """Each declared kind refuses an unknown parameter, listing its parameters."""
        kinds = dict(world.disturbance_kinds or {})
        if not kinds:
            pytest.skip("the world declares no disturbances (disturbance_kinds)")
        for kind, names in kinds.items():
            with pytest.raises(GocError) as raised:
                world.disturb(kind, no_such_parameter=1)
            message = str(raised.value)
            assert "no_such_parameter" in message
            for name in names:
                assert name in message, f"{kind}: {name!r} not listed in: {message}"

    def test_evaluate_after_reset(self, world: World, start: Observation) -> None:
        """An ``Evaluation`` with a boolean verdict and a dict of measurements."""
        verdict = world.evaluate()
        assert isinstance(verdict, Evaluation)
        assert isinstance(verdict.success, bool) and isinstance(verdict.info, dict)


def world_suite(
    *names: str | Backend,
    factory: Callable[[], World] | None = None,
    task: Any = "block_stacking",
    seed: int = 0,
    atol: float = 1e-9,
    known_gaps: Mapping[str, str] | None = None,
    **params: Any,
) -> type:
    """The world suite as a pytest class, for an ``env`` entry point or a factory.

    ``TestKinematic = world_suite("kinematic")``; ``world_suite(factory=MyWorld,
    task="pick_and_pour")``. The world is built and reset once per class, and reset twice
    more by the reproducibility check (simulators take long to reset).

    Args:
        *names: Registered names (``goc_framework.envs``) or ready backends.
        factory: Builds the world under test.
        task: The task (a name, a path, a dict or a ``TaskGraph``'s source) it is reset on.
        seed: The seed of the resets.
        atol: Tolerance of the reproducibility check.
        known_gaps: Command fields the world does not check (field -> why): expected
            failures of the shape check.
        **params: Constructor keywords of the one registered world.

    Returns:
        A class to bind to a ``Test*`` name in a test module.
    """
    attrs = {
        "task_spec": task,
        "seed": int(seed),
        "atol": float(atol),
        "known_gaps": dict(known_gaps or {}),
    }
    cls = suite_class("WorldSuite", (WorldChecks,), resolve("env", names, factory, params))
    for key, value in attrs.items():
        setattr(cls, key, value)
    return cls
