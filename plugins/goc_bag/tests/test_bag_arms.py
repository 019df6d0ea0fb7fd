"""Arms as real robots publish them: joint states through a URDF, tool conventions, IK."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from goc_bag import arms
from goc_bag.arms import (
    CONVENTIONS,
    ArmModel,
    ArmSpec,
    chain_transforms,
    ik,
    load_urdf,
    rotation_of,
    theta_of,
)
from pytransform3d.urdf import UrdfTransformManager

from goc_framework.errors import ConfigError, GocError

HOME = (0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4)
"""A Panda's home configuration: TCP straight down, fingers along the world y axis."""
IDENTITY = np.hstack([np.eye(3), np.zeros((3, 1))])

TWO_LINK = """<?xml version="1.0"?>
<robot name="slider">
  <link name="base"/><link name="carriage"/><link name="wrist"/><link name="tip"/>
  <link name="finger"/>
  <joint name="slide" type="prismatic">
    <parent link="base"/><child link="carriage"/>
    <origin xyz="0.1 0 0.2" rpy="0 0 0.3"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-0.5" upper="0.5" effort="1" velocity="1"/>
  </joint>
  <joint name="spin" type="continuous">
    <parent link="carriage"/><child link="wrist"/>
    <origin xyz="0 0 0.3" rpy="0.2 -0.4 0"/><axis xyz="1 0 0"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="wrist"/><child link="tip"/><origin xyz="0 0 0.05"/>
  </joint>
  <joint name="finger_joint" type="prismatic">
    <parent link="wrist"/><child link="finger"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.8" effort="1" velocity="1"/>
  </joint>
</robot>
"""


@pytest.fixture(scope="module")
def panda() -> ArmModel:
    return ArmModel(ArmSpec.from_config("left", {"urdf": "panda", "prefix": "left_"}))


@pytest.fixture(scope="module")
def oracle(panda: ArmModel) -> UrdfTransformManager:
    tm = UrdfTransformManager()
    tm.load_urdf(Path(panda.spec.urdf).read_text())
    return tm


def random_positions(model: ArmModel, rng: np.random.Generator) -> dict[str, float]:
    return dict(zip(model.bag_joints, rng.uniform(model.lower, model.upper), strict=True))


def write(tmp_path: Path, text: str, name: str = "arm.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# tool conventions


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_conventions_read_back_theta_at_any_yaw(convention: str) -> None:
    rng = np.random.default_rng(0)
    for theta in np.linspace(-2.5, 2.5, 21):
        yaw = rng.uniform(-np.pi, np.pi)
        rot = rotation_of(theta, convention, yaw)
        np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
        assert theta_of(rot, convention) == pytest.approx(theta, abs=1e-12)


def test_approach_is_down_at_zero_and_tilts_about_the_tool_y_axis() -> None:
    rot = rotation_of(0.0, "approach", 0.7)
    np.testing.assert_allclose(rot[:, 2], [0, 0, -1], atol=1e-12)
    tilted = rotation_of(0.4, "approach", 0.7)
    np.testing.assert_allclose(tilted[:, 1], rot[:, 1], atol=1e-12)  # the finger line stays
    assert np.arccos(-tilted[2, 2]) == pytest.approx(0.4)
    # the project's convention misreads a tool pointing down: theta ~ pi
    assert abs(theta_of(rot, "goc")) == pytest.approx(np.pi)


def test_maniskill_down_grasp_reads_back_with_approach() -> None:
    orientation = pytest.importorskip("goc_maniskill.orientation")
    rng = np.random.default_rng(1)
    for theta in np.linspace(-2.5, 2.5, 11):
        yaw = rng.uniform(-np.pi, np.pi)
        rot = orientation.tilted("down", yaw, theta)
        np.testing.assert_allclose(rotation_of(theta, "approach", yaw), rot, atol=1e-12)
        assert theta_of(rot, "approach") == pytest.approx(theta, abs=1e-12)
        assert orientation.tilt_of("down", yaw, rot) == pytest.approx(theta, abs=1e-12)


def test_unknown_convention_lists_the_valid_ones() -> None:
    with pytest.raises(ConfigError, match=r"'roll'.*approach, goc"):
        theta_of(np.eye(3), "roll")
    with pytest.raises(ConfigError, match=r"arm a: convention.*'roll'.*approach, goc"):
        ArmSpec.from_config("a", {"urdf": "panda", "convention": "roll"})


# forward kinematics


def test_fk_matches_pytransform3d(panda: ArmModel, oracle: UrdfTransformManager) -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        positions = random_positions(panda, rng)
        for name, value in positions.items():
            oracle.set_joint(name.removeprefix("left_"), value)
        expected = oracle.get_transform("panda_hand_tcp", "panda_link0")[:3]
        np.testing.assert_allclose(panda.tool_in_base(positions), expected, atol=1e-9, rtol=0)
        # the chain the IK and the tf chain compose gives the same pose as yourdfpy's FK
        chain = panda.forward(panda.values(positions))[:3]
        np.testing.assert_allclose(chain, expected, atol=1e-9, rtol=0)


def test_small_urdf_with_prismatic_and_continuous_joints(tmp_path: Path) -> None:
    path = write(tmp_path, TWO_LINK)
    spec = ArmSpec.from_config("s", {"urdf": path, "tool_link": "tip"})
    model = ArmModel(spec)
    assert model.bag_joints == ("slide", "spin")
    assert model.base_link == "base" and spec.base_frame == "base"
    assert np.isinf(model.upper[1])
    tm = UrdfTransformManager()
    tm.load_urdf(TWO_LINK)
    for slide, spin in ((0.3, 2.0), (-0.4, -5.0)):
        tm.set_joint("slide", slide)
        tm.set_joint("spin", spin)
        got = model.tool_in_base({"slide": slide, "spin": spin})
        np.testing.assert_allclose(got, tm.get_transform("tip", "base")[:3], atol=1e-9)


def test_mimic_joint_and_jacobian_match_finite_differences(tmp_path: Path) -> None:
    mimic = TWO_LINK.replace(
        '<joint name="tip_joint" type="fixed">',
        '<joint name="tip_joint" type="revolute"><axis xyz="0 1 0"/>'
        '<limit lower="-9" upper="9" effort="1" velocity="1"/>'
        '<mimic joint="spin" multiplier="2" offset="0.1"/>',
    )
    model = ArmModel(
        ArmSpec.from_config("m", {"urdf": str(write(tmp_path, mimic)), "tool_link": "tip"})
    )
    assert model.bag_joints == ("slide", "spin")
    tm = UrdfTransformManager()
    tm.load_urdf(TWO_LINK)  # the same chain with tip_joint turned by hand
    tm.set_joint("slide", 0.2)
    tm.set_joint("spin", 0.7)
    c, s = np.cos(2 * 0.7 + 0.1), np.sin(2 * 0.7 + 0.1)
    turn = np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])  # R_y
    expected = tm.get_transform("tip", "base") @ turn
    np.testing.assert_allclose(model.forward(np.array([0.2, 0.7])), expected, atol=1e-9)
    rng = np.random.default_rng(6)
    x = np.array([0.2, 0.7])
    for m, values in ((model, x), (panda_model(), rng.uniform(-1.5, -0.1, 7))):
        pose, jac = m.jacobian(values)
        for i in range(len(values)):
            step = values.copy()
            step[i] += 1e-7
            moved = m.forward(step)
            np.testing.assert_allclose((moved[:3, 3] - pose[:3, 3]) / 1e-7, jac[:3, i], atol=1e-5)
            spin = (moved[:3, :3] - pose[:3, :3]) / 1e-7 @ pose[:3, :3].T
            np.testing.assert_allclose([spin[2, 1], spin[0, 2], spin[1, 0]], jac[3:, i], atol=1e-5)


def panda_model() -> ArmModel:
    return ArmModel(ArmSpec.from_config("p", {"urdf": "panda"}))


def test_home_points_down_with_theta_zero(panda: ArmModel) -> None:
    positions = dict(zip(panda.bag_joints, HOME, strict=True))
    base = np.hstack([np.eye(3), [[0.5], [-0.2], [0.1]]])
    q, rot = panda.state(base, positions)
    np.testing.assert_allclose(rot[:, 2], [0, 0, -1], atol=1e-12)
    tool = panda.tool_in_base(positions)
    np.testing.assert_allclose(q[:3], tool[:, 3] + [0.5, -0.2, 0.1], atol=1e-12)
    assert q[3] == pytest.approx(0.0, abs=1e-12)


def test_state_places_the_tool_by_the_base_pose(panda: ArmModel) -> None:
    rng = np.random.default_rng(3)
    positions = random_positions(panda, rng)
    yaw = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    base = np.hstack([yaw, [[1.0], [2.0], [0.5]]])
    q, rot = panda.state(base, positions)
    tool = panda.tool_in_base(positions)
    np.testing.assert_allclose(rot, yaw @ tool[:, :3], atol=1e-12)
    np.testing.assert_allclose(q[:3], yaw @ tool[:, 3] + [1.0, 2.0, 0.5], atol=1e-12)
    assert q[3] == pytest.approx(theta_of(rot, "approach"))


def test_chain_transforms_multiply_to_the_fk_pose(panda: ArmModel) -> None:
    rng = np.random.default_rng(4)
    first = chain_transforms(panda, random_positions(panda, rng))
    positions = random_positions(panda, rng)
    chain = chain_transforms(panda, positions)
    pose = np.eye(4)
    for _, _, local in chain:
        pose = pose @ np.vstack([local, [0, 0, 0, 1]])
    np.testing.assert_allclose(pose[:3], panda.tool_in_base(positions), atol=1e-12)
    names = [(parent, child) for parent, child, _ in chain]
    assert names[0] == ("left_panda_link0", "left_panda_link1")
    assert names[-1] == ("left_panda_hand", "left_panda_hand_tcp")
    assert all(a[1] == b[0] for a, b in itertools.pairwise(names))
    kinds = [j.kind for j in panda.chain]
    for kind, (_, _, a), (_, _, b) in zip(kinds, first, chain, strict=True):
        assert np.array_equal(a, b) == (kind == "fixed")


def test_explicit_joint_map_overrides_the_prefix() -> None:
    joints = {"panda_joint1": "{agent}_shoulder", "panda_finger_joint1": "hand_width"}
    spec = ArmSpec.from_config("r", {"joints": joints}, {"urdf": "panda", "prefix": "{agent}_"})
    model = ArmModel(spec)
    assert model.bag_joints[:2] == ("r_shoulder", "r_panda_joint2")
    assert spec.gripper_joints == ("hand_width",)
    assert spec.base_frame == "r_panda_link0" and spec.tool_frame == "r_panda_hand_tcp"
    prefixed = ArmModel(ArmSpec.from_config("r", {"urdf": "panda", "prefix": "r_"}))
    values = dict(zip(prefixed.bag_joints, HOME, strict=True))
    renamed = dict(zip(model.bag_joints, HOME, strict=True))
    np.testing.assert_array_equal(model.tool_in_base(renamed), prefixed.tool_in_base(values))


def test_template_applies_to_every_agent_and_data_overrides_it() -> None:
    template = {"urdf": "panda", "prefix": "{agent}_", "base_frame": "{agent}_base"}
    left = ArmSpec.from_config("left", None, template)
    right = ArmSpec.from_config("right", {"convention": "goc"}, template)
    assert (left.base_frame, left.convention) == ("left_base", "approach")
    assert (right.base_frame, right.convention) == ("right_base", "goc")
    assert right.gripper_joints == ("right_panda_finger_joint1",)
    assert right.closed_below == arms.PANDA_CLOSED_BELOW


def test_missing_arm_joint_names_agent_missing_and_present(panda: ArmModel) -> None:
    positions = dict(zip(panda.bag_joints, HOME, strict=True))
    del positions["left_panda_joint3"]
    positions["other_joint"] = 0.0
    with pytest.raises(GocError, match=r"arm left: .*lacks left_panda_joint3; present: .*other"):
        panda.tool_in_base(positions)


# gripper


def test_gripper_threshold(panda: ArmModel) -> None:
    assert panda.gripper_closed({"left_panda_finger_joint1": 0.04}) is False
    assert panda.gripper_closed({"left_panda_finger_joint1": 0.02}) is True
    assert panda.gripper_closed({"left_panda_joint1": 0.0}) is None
    spec = ArmSpec.from_config(
        "g", {"urdf": "panda", "gripper_joints": ["a", "b"], "closed_below": 0.5}
    )
    model = ArmModel(spec)
    assert model.gripper_closed({"a": 0.2, "b": 1.0}) is False  # the mean, 0.6
    assert model.gripper_closed({"a": 0.2, "b": 0.6}) is True
    assert model.gripper_closed({"a": 0.2}) is True  # the fingers present


def test_tf_arm_without_urdf() -> None:
    spec = ArmSpec.from_config(
        "t", {"tool_frame": "t/tool", "gripper_joints": "t/gripper", "closed_below": 0.5}
    )
    assert (spec.source, spec.urdf, spec.tool_frame) == ("tf", None, "t/tool")
    model = ArmModel(spec)
    assert model.gripper_closed({"t/gripper": 0.0}) is True
    with pytest.raises(GocError, match=r"arm t has no urdf.*t/tool"):
        model.tool_in_base({})


# inverse kinematics


def test_ik_reaches_random_reachable_poses(panda: ArmModel) -> None:
    rng = np.random.default_rng(5)
    seed = {**dict(zip(panda.bag_joints, HOME, strict=True)), "left_panda_finger_joint1": 0.04}
    for _ in range(6):
        target = panda.tool_in_base(random_positions(panda, rng))
        solution = ik(panda, target, seed)
        assert solution["left_panda_finger_joint1"] == 0.04
        x = panda.values(solution)
        assert np.all(x >= panda.lower) and np.all(x <= panda.upper)
        pose = panda.tool_in_base(solution)
        assert np.linalg.norm(pose[:, 3] - target[:, 3]) < 1e-4
        angle = np.arccos(np.clip((np.trace(pose[:, :3].T @ target[:, :3]) - 1) / 2, -1, 1))
        assert angle < 1e-3


def test_ik_refuses_an_unreachable_pose(panda: ArmModel) -> None:
    target = np.hstack([np.eye(3), [[3.0], [0.0], [0.0]]])
    with pytest.raises(GocError, match=r"arm left: ik cannot reach tool position \[3.0"):
        ik(panda, target, restarts=1)


# configuration errors


def test_unknown_key_names_agent_and_lists_the_valid_keys() -> None:
    with pytest.raises(ConfigError, match=r"arm a: unknown key.*tool_lnk.*valid: base_frame"):
        ArmSpec.from_config("a", {"urdf": "panda", "tool_lnk": "x"})


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"source": "joints"}, "arm a: source is joints, which needs a urdf"),
        ({"source": "vicon"}, "arm a: source is 'vicon'; valid: joints, tf"),
        ({"urdf": "panda", "prefix": 3}, "arm a: prefix must be a string"),
        ({"urdf": "panda", "closed_below": "x"}, "arm a: closed_below must be a number"),
        ({"urdf": "panda", "tool_link": "nope"}, "arm a: .*has no link 'nope'.*panda_hand"),
        (
            {"urdf": "panda", "joints": {"elbow": "e"}},
            r"arm a: joints names no joint \['elbow'.*joints: panda_finger",
        ),
        ({"urdf": "panda", "gripper_joints": [1]}, "arm a: gripper_joints must be a list"),
        ({}, "arm a: tool_link is required"),
    ],
)
def test_bad_values_name_agent_and_key(data: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        ArmSpec.from_config("a", data)


def test_custom_urdf_needs_tool_link_and_a_gripper_threshold(tmp_path: Path) -> None:
    path = str(write(tmp_path, TWO_LINK))
    with pytest.raises(ConfigError, match="arm a: tool_link is required"):
        ArmSpec.from_config("a", {"urdf": path})
    with pytest.raises(ConfigError, match=r"arm a: closed_below is required.*finger_joint"):
        ArmSpec.from_config(
            "a", {"urdf": path, "tool_link": "tip", "gripper_joints": "finger_joint"}
        )
    spec = ArmSpec.from_config("a", {"urdf": path, "tool_link": "tip"})
    assert spec.gripper_joints == () and ArmModel(spec).gripper_closed({"finger_joint": 0}) is None


def test_unusable_urdf_files_name_the_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cases = {
        tmp_path / "missing.urdf": "does not exist",
        tmp_path: "is not a regular file",
        write(tmp_path, "<robot><link", "broken.urdf"): "is not well-formed XML",
        write(tmp_path, "<sdf version='1.6'/>", "model.sdf"): r"is not a URDF .*<sdf>",
        write(tmp_path, "<robot><joint name='j'/></robot>", "bad.urdf"): "cannot be parsed",
    }
    for path, match in cases.items():
        with pytest.raises(ConfigError, match=f"arm a: URDF.* {path}.* {match}"):
            ArmSpec.from_config("a", {"urdf": str(path), "tool_link": "tip"})
    big = write(tmp_path, TWO_LINK, "big.urdf")
    monkeypatch.setattr(arms, "MAX_URDF_BYTES", 100)
    with pytest.raises(ConfigError, match=f"URDF {big} is larger than 100 bytes"):
        load_urdf(big)


def test_urdf_is_parsed_once_per_path(tmp_path: Path) -> None:
    path = write(tmp_path, TWO_LINK)
    assert load_urdf(path) is load_urdf(str(path))
    assert load_urdf("panda") is load_urdf(arms.panda_urdf())
