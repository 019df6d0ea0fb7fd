"""The perception suite: a source on the synthetic scene of :mod:`goc_framework.testing.scene`.

Each observation carries the true keypoints and, for every source, both cameras' frames
(``needs_frames`` sources read them; the others ignore them). Checks:

- the source is a ``Perception`` with its registered ``name`` and a boolean ``needs_frames``;
- ``observe`` returns an ``Observation`` with the world's time, configurations and grippers;
  every keypoint it delivers is one of the task's, at a finite ``(3,)``, with an age (finite,
  ``>= 0``) and a confidence in ``[0, 1]`` where it gives one;
- the first frame delivers every keypoint of the task within ``tol`` of the truth (the
  planner starts from a whole first frame), and a fixed keypoint exactly;
- ``reset`` starts the episode afresh: the same frames give the same estimates;
- ``summary()`` is a mapping with string keys.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from goc_framework.interfaces.perception import Perception
from goc_framework.interfaces.world import Observation
from goc_framework.testing import scene
from goc_framework.testing.backends import Backend, resolve
from goc_framework.testing.suites import suite_class

FRAMES = 4
"""Frames of an episode (``control_dt`` 0.05 s apart)."""


def episode(source: Perception) -> list[Observation]:
    """Reset ``source`` on the scene's task and observe :data:`FRAMES` static frames."""
    source.reset(scene.task())
    return [source.observe(scene.observation(0.05 * k)) for k in range(FRAMES)]


class PerceptionChecks:
    """The checks; :func:`perception_suite` binds them to sources (a ``backend`` argument)."""

    tol: float = 0.01

    @pytest.fixture
    def source(self, backend: Backend) -> Perception:
        """A fresh instance of the source."""
        made = backend.make()
        assert isinstance(made, Perception), f"{backend.name} is not a Perception"
        return made

    def test_is_a_perception_named_like_its_entry_point(
        self, source: Perception, backend: Backend
    ) -> None:
        """A ``Perception`` with a boolean ``needs_frames`` and its registered ``name``."""
        assert isinstance(source.needs_frames, bool)
        if backend.entry is not None:
            assert source.name == backend.entry

    def test_observations_keep_the_world_state(self, source: Perception) -> None:
        """Time, configurations and grippers pass through; keypoints are well-formed."""
        task = scene.task()
        for k, seen in enumerate(episode(source)):
            world = scene.observation(0.05 * k, with_frames=False)
            assert isinstance(seen, Observation)
            assert seen.t == world.t
            np.testing.assert_array_equal(seen.q, world.q)
            np.testing.assert_array_equal(seen.qd, world.qd)
            np.testing.assert_array_equal(seen.gripper_closed, world.gripper_closed)
            assert set(seen.keypoints) <= set(task.keypoints)
            for name, position in seen.keypoints.items():
                p = np.asarray(position, float)
                assert p.shape == (3,) and np.all(np.isfinite(p)), (name, p)
                age = seen.keypoint_age[name]
                assert np.isfinite(age) and age >= 0.0, (name, age)
                confidence = seen.keypoint_confidence.get(name, 1.0)
                assert 0.0 <= confidence <= 1.0, (name, confidence)

    def test_the_first_frame_is_whole_and_near_the_truth(self, source: Perception) -> None:
        """Every keypoint of the task within ``tol`` [m]; the fixed ``goal`` exactly."""
        first = episode(source)[0]
        truth = scene.truth()
        assert set(first.keypoints) == set(truth)
        for name, position in truth.items():
            error = float(np.linalg.norm(np.asarray(first.keypoints[name]) - position))
            assert error <= self.tol, (name, error)
        np.testing.assert_array_equal(first.keypoints["goal"], scene.GOAL)

    def test_reset_repeats_the_episode(self, source: Perception) -> None:
        """A second episode on the same frames gives the same estimates and ages."""
        one, two = episode(source), episode(source)
        for a, b in zip(one, two, strict=True):
            assert set(a.keypoints) == set(b.keypoints)
            for name in a.keypoints:
                np.testing.assert_array_equal(a.keypoints[name], b.keypoints[name])
                assert a.keypoint_age[name] == b.keypoint_age[name]

    def test_summary_is_a_mapping(self, source: Perception) -> None:
        """``summary()`` after an episode: string keys (it goes into ``metrics.json``)."""
        episode(source)
        summary = source.summary()
        assert isinstance(summary, dict)
        assert all(isinstance(k, str) for k in summary)


def perception_suite(
    *names: str | Backend,
    factory: Callable[[], Perception] | None = None,
    tol: float = 0.01,
    **params: Any,
) -> type:
    """The perception suite as a pytest class, for registered sources or a factory.

    ``TestRgbd = perception_suite("rgbd")``; ``perception_suite("rgbd", segmenter="color")``;
    ``perception_suite(factory=MySource, tol=0.02)``.

    Args:
        *names: Registered names (``goc_framework.perception``) or ready backends.
        factory: Builds the source under test.
        tol: Largest error of a first-frame estimate [m] (a noisy source needs more).
        **params: Constructor keywords of the one registered source.

    Returns:
        A class to bind to a ``Test*`` name in a test module.
    """
    cls = suite_class(
        "PerceptionSuite", (PerceptionChecks,), resolve("perception", names, factory, params)
    )
    cls.tol = float(tol)  # type: ignore[attr-defined]
    return cls
