"""``goc bag-info BAG``: what a replay of a bag would read, and what it lacks.

Prints the bag's topics (type, count, rate and header-stamp range, and which ones a replay
reads), the cameras found under the profile's topic names (encodings, size, distortion,
the optical frame and its pose on tf), the tf tree, the joints on ``joint_states``, the
agents the bag seems to hold (from its scene metadata, the project's ``{agent}/x`` joints
and ``{agent}/tool`` frames, or a prefix of URDF-style joint names), how the frames pair
by header stamp, and, opened as a replay would open it, what is missing. Nothing is
planned: the planner's perception does not run.
"""

from __future__ import annotations

import argparse
import re
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from goc_bag.arms import ArmSpec
from goc_bag.reader import Bag, _open, header_stamp
from goc_bag.topics import PROFILES, Topics
from goc_framework.errors import ConfigError, GocError

ARM_JOINT = re.compile(r"^(.*?)(panda_joint1|joint_?1|shoulder_pan_joint)$")
"""A first arm joint of a prefixed URDF (``left_panda_joint1``, ``ur_shoulder_pan_joint``)."""


def parse(args: Sequence[str]) -> argparse.Namespace:
    """The command line of ``goc bag-info``.

    Raises:
        ConfigError: Bad arguments (the message is argparse's).
    """
    parser = argparse.ArgumentParser(prog="goc bag-info", description=__doc__.splitlines()[0])
    parser.add_argument("bag", help="a rosbag2 directory or an .mcap file")
    parser.add_argument("--profile", default="goc", help=f"topic layout: {', '.join(PROFILES)}")
    parser.add_argument("--agents", default="", help="agent names, comma-separated (a replay's)")
    parser.add_argument(
        "--arm",
        default="",
        help="how the arms are read, as replay.arm: '{urdf: panda, prefix: \"{agent}_\"}'",
    )
    try:
        return parser.parse_args(list(args))
    except SystemExit as exc:
        if exc.code == 0:
            raise
        raise ConfigError(
            "goc bag-info: usage: goc bag-info BAG [--profile P] [--agents a,b]"
        ) from None


def describe(
    path: Path,
    profile: str = "goc",
    agents: Sequence[str] = (),
    arm: Mapping[str, Any] | None = None,
) -> str:
    """The report of ``goc bag-info`` (see the module docstring).

    Args:
        path: The bag.
        profile: Its topic layout (:data:`goc_bag.topics.PROFILES`).
        agents: The agents a replay would read (none: guessed).
        arm: How their arms are read (``replay.arm``; none: the project's way).

    Raises:
        GocError: Not a bag, or a corrupt one (the message names it).
    """
    topics = Topics.from_config({}, profile)
    try:
        bag = Bag(path, topics, [])
    except GocError as exc:
        return "\n".join([*_listing(path), f"replay: cannot be read as one: {exc}"])
    try:
        lines = [f"bag: {path} ({'rosbag2 directory' if path.is_dir() else 'MCAP file'})"]
        lines += _topics(bag)
        lines += _cameras(bag)
        lines += _tree(bag)
        lines += _joints(bag)
        found = list(agents) or list(bag.meta.get("agents", [])) or _agents(bag)
        lines += [f"agents: {', '.join(found) if found else 'none found (give --agents)'}"]
        lines += _readiness(path, topics, found, arm)
    finally:
        bag.close()
    return "\n".join(lines)


def _stamps(bag: Bag) -> dict[str, list[int]]:
    """Per topic, its header stamps (images; log times for the rest) [ns]."""
    out: dict[str, list[int]] = defaultdict(list)
    images = set(bag.stamps)
    for conn, stamp, raw in bag._messages(list(bag.conns.values())):
        if conn.topic in images:
            out[conn.topic].append(header_stamp(raw))
        else:
            out[conn.topic].append(stamp)
    return out


def _topics(bag: Bag) -> list[str]:
    used = set(bag.used_topics())
    stamps = _stamps(bag)
    t0 = min((s[0] for s in stamps.values() if s), default=0)
    lines = ["topics (type, messages, rate, stamps from the first [s]):"]
    for topic, conn in sorted(bag.conns.items()):
        s = np.asarray(sorted(stamps.get(topic, [])), dtype=np.int64)
        rate = (
            f"{(len(s) - 1) / ((s[-1] - s[0]) * 1e-9):.1f} Hz"
            if len(s) > 1 and s[-1] > s[0]
            else "-"
        )
        span = f"{(s[0] - t0) * 1e-9:.3f}..{(s[-1] - t0) * 1e-9:.3f}" if len(s) else "-"
        mark = "read" if topic in used else "not read"
        lines.append(f"  {topic} [{conn.msgtype}] x{len(s)} {rate} {span} ({mark})")
    if t0 > 10**18:
        lines.append(f"  (stamps are wall-clock: the first is {t0 * 1e-9:.3f} s since 1970)")
    return lines


def _cameras(bag: Bag) -> list[str]:
    if not bag.cameras:
        return ["cameras: none under the profile's topic names"]
    lines = ["cameras:"]
    for name in bag.cameras:
        model = bag.infos[name][0][1] if bag.infos.get(name) else None
        color, depth = bag.camera_topic("color", name), bag.camera_topic("depth", name)
        pairing = bag.report.get("cameras", {}).get(name, {})
        lens = (
            "none"
            if model is None
            else (f"{model.model} {np.round(model.d, 4).tolist()}" if model.distorted else "none")
        )
        size = "-" if model is None else f"{model.width}x{model.height}"
        frame = "-" if model is None else model.frame_id
        lines.append(f"  {name}: colour {color}, depth {depth}, {size}, distortion {lens}")
        lines.append(f"    optical frame {frame!r}: {_pose(bag, name)}")
        if pairing:
            lines.append(
                "    frames: {color_frames} colour, {depth_frames} depth, {pairs} pairs by "
                "header stamp; {color_without_depth} colour and {depth_without_color} depth "
                "without a partner".format(**pairing)
            )
    return lines


def _pose(bag: Bag, camera: str) -> str:
    plans = bag.plans
    if not plans:
        return "not checked (no frames pair)"
    try:
        bag._extrinsic(camera, plans[0].stamp)
    except GocError as exc:
        return f"MISSING ({exc})"
    if bag.meta.get("cameras", {}).get(camera, {}).get("extrinsic") is not None:
        return "from the scene metadata"
    frame = bag.model(camera, plans[0].stamp).frame_id
    return "on tf: " + " <- ".join(reversed(bag.tf.chain(frame)))


def _tree(bag: Bag) -> list[str]:
    if not bag.tf.parents:
        return ["tf: no transforms"]
    leaves = sorted(set(bag.tf.parents) - set(bag.tf.parents.values()))
    lines = ["tf (root -> leaf; * static):"]
    for leaf in leaves:
        chain = list(reversed(bag.tf.chain(leaf)))
        lines.append("  " + " -> ".join(f"{f}*" if f in bag.tf.static else f for f in chain))
    return lines


def _joints(bag: Bag) -> list[str]:
    names = bag.joints.names()
    if not names:
        return [f"{bag.topics.joint_states}: none"]
    return [f"{bag.topics.joint_states}: {len(names)} joints: {', '.join(names)}"]


def _agents(bag: Bag) -> list[str]:
    """Agents the bag's joints and frames suggest (see the module docstring)."""
    own = {n.split("/")[0] for n in bag.joints.names() if n.endswith("/x")}
    own |= {f.split("/")[0] for f in bag.tf.parents if f.endswith("/tool")}
    if own:
        return sorted(own)
    names = [n for n in bag.joints.names() if "finger" not in n and "gripper" not in n]
    prefixes = {m.group(1).rstrip("_/") for n in names if (m := ARM_JOINT.match(n))}
    return sorted(p for p in prefixes if p)


def _listing(path: Path) -> list[str]:
    """The bag's topics from its index alone (a bag a replay cannot open)."""
    reader = _open(path)
    try:
        conns = sorted(reader.connections, key=lambda c: c.topic)
        return [f"bag: {path}", "topics:"] + [
            f"  {c.topic} [{c.msgtype}] x{int(c.msgcount or 0)}" for c in conns
        ]
    finally:
        reader.close()


def _readiness(
    path: Path, topics: Topics, agents: Sequence[str], arm: Mapping[str, Any] | None
) -> list[str]:
    """What opening the bag as a replay of ``agents`` says."""
    if not agents:
        return ["replay: agents unknown (give --agents)"]
    how = "replay.arm " + str(dict(arm)) if arm else "the project's joints or tool frames"
    try:
        specs = {a: ArmSpec.from_config(a, None, arm) for a in agents} if arm else None
        bag = Bag(path, topics, list(agents), arms=specs)
    except GocError as exc:
        hint = ""
        if not arm and "neither joints" in str(exc):
            hint = (
                "\n  (URDF joint names: read them through the URDF, e.g. "
                "--arm '{urdf: panda, prefix: \"{agent}_\"}', as replay.arm)"
            )
        return [f"replay (arms read from {how}): MISSING: {exc}{hint}"]
    bag.close()
    steps, dropped = bag.report.get("steps", 0), bag.report.get("dropped_steps", 0)
    return [f"replay (arms read from {how}): ready, {steps} steps ({dropped} dropped)"]


def bag_info(args: Sequence[str]) -> int:
    """Run ``goc bag-info`` (see the module docstring); the report goes to stdout."""
    import sys

    import yaml

    opts = parse(args)
    agents = [a for a in opts.agents.split(",") if a]
    try:
        arm = yaml.safe_load(opts.arm) if opts.arm else None
    except yaml.YAMLError as exc:
        raise ConfigError(
            f"goc bag-info --arm={opts.arm!r} is not a YAML mapping ({exc})"
        ) from None
    if arm is not None and not isinstance(arm, dict):
        raise ConfigError(f"goc bag-info --arm={opts.arm!r} is not a mapping")
    text = describe(Path(opts.bag), opts.profile, agents, arm)

    sys.stdout.write(text + "\n")
    return 0
