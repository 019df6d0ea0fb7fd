"""goc_ros2.dds: ROS 2's types, wire format and QoS over Cyclone DDS, on loopback only.

Every bus here is ``loopback=True`` on a random domain in 100..232, so parallel runs (and
other developers' runs) on this machine do not meet; every wait has a timeout.
"""

from __future__ import annotations

import dataclasses
import random
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from goc_bag import messages as msg
from goc_ros2 import dds
from goc_ros2.topics import dds_name

from goc_framework.errors import ConfigError, GocError

T = msg.T
CHILD = Path(__file__).with_name("dds_image_publisher.py")
MATCH_TIMEOUT_S = 10.0
SAMPLE_TIMEOUT_S = 10.0


@pytest.fixture
def domain_id() -> int:
    """A random domain id in 100..232 (apart from other runs on this machine)."""
    return random.randrange(100, 233)


# ----------------------------------------------------------------------------- messages


def _time(sec: int, nanosec: int) -> Any:
    return T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def _vector(x: float, y: float, z: float) -> Any:
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def _pose(x: float, y: float, z: float) -> Any:
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.6, z=0.0, w=0.8),
    )


def _color(r: float, g: float, b: float) -> Any:
    return T["std_msgs/msg/ColorRGBA"](r=r, g=g, b=b, a=1.0)


def _image(rows: int = 4, cols: int = 5) -> Any:
    pixels = np.arange(rows * cols * 3, dtype=np.uint8).reshape(rows, cols, 3)
    return msg.image(pixels, "rgb8", 1_700_000_000_123_456_789, "camera_color_optical_frame")


def _tf() -> Any:
    quarter_turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    pose = np.hstack([quarter_turn, [[1], [2], [3]]])
    return msg.tf_message(
        [
            msg.transform("world", "panda_0_link0", pose, 5_000_000_001),
            msg.transform("world", "camera_link", np.hstack([np.eye(3), [[0.5], [0], [1]]]), 7),
        ]
    )


def _marker(ident: int) -> Any:
    texture = T["sensor_msgs/msg/CompressedImage"](
        header=msg.header(3, "world"), format="png", data=np.array([137, 80, 78, 71], np.uint8)
    )
    return T["visualization_msgs/msg/Marker"](
        header=msg.header(1_000_000_000 * ident + 17, "world"),
        ns="goc/plan",
        id=ident,
        type=4,
        action=0,
        pose=_pose(0.1 * ident, 0.2, 0.3),
        scale=_vector(0.01, 0.0, 0.0),
        color=_color(1.0, 0.5, 0.0),
        lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=500_000_000),
        frame_locked=True,
        points=[T["geometry_msgs/msg/Point"](x=0.1 * i, y=-0.2 * i, z=1.0) for i in range(4)],
        colors=[_color(0.125 * i, 0.25, 0.375) for i in range(4)],  # float32
        texture_resource="",
        texture=texture,
        uv_coordinates=[T["visualization_msgs/msg/UVCoordinate"](u=0.25, v=0.75)],
        text=f"agent {ident}",
        mesh_resource="package://goc/mesh.stl",
        mesh_file=T["visualization_msgs/msg/MeshFile"](filename="m.stl", data=np.ones(3, np.uint8)),
        mesh_use_embedded_materials=False,
    )


def _markers() -> Any:
    return T["visualization_msgs/msg/MarkerArray"](markers=[_marker(0), _marker(1)])


def _messages() -> dict[str, Any]:
    """One message with real content per type the planner and the cell exchange."""
    k = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
    header = msg.header(1_234_567_890_123, "panda_0_hand")
    twist = T["geometry_msgs/msg/Twist"](linear=_vector(0.1, -0.2, 0.3), angular=_vector(0, 0, 1.5))
    depth = msg.depth_image(np.full((3, 4), 0.75), "16UC1", 99, "camera_depth_optical_frame")
    shape = T["shape_msgs/msg/SolidPrimitive"](
        type=1,
        dimensions=np.array([0.1, 0.2, 0.3]),
        polygon=T["geometry_msgs/msg/Polygon"](
            points=[T["geometry_msgs/msg/Point32"](x=1.0, y=2.0, z=3.0)]
        ),
    )
    return {
        "std_msgs/msg/String": msg.string('{"graph": "stack", "ü": 1}'),
        "std_msgs/msg/Bool": T["std_msgs/msg/Bool"](data=True),
        "std_msgs/msg/Header": header,
        "builtin_interfaces/msg/Time": _time(1_700_000_000, 999_999_999),
        "sensor_msgs/msg/Image": _image(),
        "sensor_msgs/msg/Image 16UC1": depth,
        "sensor_msgs/msg/CompressedImage": T["sensor_msgs/msg/CompressedImage"](
            header=header, format="jpeg", data=np.array([255, 216, 255, 224, 0, 16], np.uint8)
        ),
        "sensor_msgs/msg/CameraInfo": msg.camera_info(k, (480, 640), 42, "camera_optical"),
        "sensor_msgs/msg/JointState": msg.joint_state(
            ["j1", "j2", "finger"], np.array([0.1, -1.2, 0.04]), np.array([0.0, 0.5, -0.01]), 8
        ),
        "tf2_msgs/msg/TFMessage": _tf(),
        "geometry_msgs/msg/TwistStamped": T["geometry_msgs/msg/TwistStamped"](
            header=header, twist=twist
        ),
        "geometry_msgs/msg/PoseStamped": T["geometry_msgs/msg/PoseStamped"](
            header=header, pose=_pose(0.4, -0.1, 0.25)
        ),
        "rosgraph_msgs/msg/Clock": T["rosgraph_msgs/msg/Clock"](clock=_time(12, 500_000_000)),
        "visualization_msgs/msg/MarkerArray": _markers(),
        "shape_msgs/msg/SolidPrimitive": shape,
        "rmw_dds_common/msg/NodeEntitiesInfo": T["rmw_dds_common/msg/NodeEntitiesInfo"](
            node_namespace="/",
            node_name="goc_planner",
            reader_gid_seq=[T["rmw_dds_common/msg/Gid"](data=np.arange(24, dtype=np.uint8))],
            writer_gid_seq=[],
        ),
    }


MESSAGES = _messages()


def assert_same(a: Any, b: Any, path: str = "msg") -> None:
    """``a`` and ``b`` equal field by field (numpy arrays by value and element type)."""
    if dataclasses.is_dataclass(a):
        assert a.__msgtype__ == b.__msgtype__, path
        for field in dataclasses.fields(a):
            assert_same(getattr(a, field.name), getattr(b, field.name), f"{path}.{field.name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), path
        assert a.dtype == b.dtype, path
        assert np.array_equal(a, b), path
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    else:
        kinds = [(isinstance(x, str), isinstance(x, bool)) for x in (a, b)]
        assert kinds[0] == kinds[1] and a == b, f"{path}: {a!r} != {b!r}"


# --------------------------------------------------------------------------- wire format


@pytest.mark.parametrize("name", list(MESSAGES))
def test_cyclonedds_and_rosbags_agree_on_the_wire(name: str) -> None:
    message = MESSAGES[name]
    msgtype = message.__msgtype__
    rosbags_raw = bytes(msg.TYPESTORE.serialize_cdr(message, msgtype))
    cyclone_raw = dds.to_idl(message).serialize()
    assert cyclone_raw[:4] == dds.CDR_HEADER
    assert cyclone_raw == rosbags_raw
    assert_same(msg.TYPESTORE.deserialize_cdr(cyclone_raw, msgtype), message)
    sample = dds.idl_type(msgtype).deserialize(rosbags_raw)
    assert_same(dds.from_idl(sample, msgtype), message)
    assert_same(dds.decode(dds.encode(message), msgtype), message)


def test_dds_type_and_topic_names_are_ros2s() -> None:
    assert dds.idl_type(msg.IMAGE).__idl_typename__ == "sensor_msgs::msg::dds_::Image_"
    assert dds.dds_typename("tf2_msgs/msg/TFMessage") == "tf2_msgs::msg::dds_::TFMessage_"
    assert dds.dds_typename("rosgraph_msgs/msg/Clock") == "rosgraph_msgs::msg::dds_::Clock_"
    assert dds_name("/camera/color/image_raw") == "rt/camera/color/image_raw"
    assert dds_name("tf") == "rt/tf"
    assert dds.idl_type(msg.IMAGE) is dds.idl_type(msg.IMAGE)


def test_every_typestore_type_has_an_idl_type() -> None:
    for msgtype in msg.TYPESTORE.fielddefs:
        cls = dds.idl_type(msgtype)
        assert cls.__idl_typename__ == dds.dds_typename(msgtype)
    fields = [f.name for f in dataclasses.fields(dds.idl_type("visualization_msgs/msg/Marker"))]
    assert "ARROW" not in fields and fields[:3] == ["header", "ns", "id"]


# ---------------------------------------------------------------------------------- bus


def wait_matched(bus: dds.Bus, topic: str, count: int = 1) -> None:
    """Wait (at most MATCH_TIMEOUT_S) until ``bus``'s endpoints of ``topic`` matched ``count``."""
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while bus.matched(topic) < count:
        assert time.monotonic() < deadline, f"{topic} not matched"
        time.sleep(0.01)


def receive(sub: dds.Subscription, count: int) -> list[tuple[Any, int]]:
    """``count`` samples of ``sub`` (or fewer after SAMPLE_TIMEOUT_S without one)."""
    got: list[tuple[Any, int]] = []
    while len(got) < count and dds.wait([sub], SAMPLE_TIMEOUT_S):
        got += sub.take()
    return got


def test_two_buses_exchange_image_tf_and_markers(domain_id: int) -> None:
    calls: list[tuple[Any, int]] = []
    camera = "/camera/color/image_raw"
    with dds.Bus(domain_id, loopback=True) as cell, dds.Bus(domain_id, loopback=True) as planner:
        images = planner.subscribe(camera, msg.IMAGE, "sensor", lambda m, ns: calls.append((m, ns)))
        tf = planner.subscribe("/tf", msg.TF, "reliable")
        plan = cell.subscribe("/goc/plan", "visualization_msgs/msg/MarkerArray", "reliable")
        pubs = {
            camera: cell.publisher(camera, msg.IMAGE, "sensor"),
            "/tf": cell.publisher("/tf", msg.TF),
            "/goc/plan": planner.publisher("/goc/plan", "visualization_msgs/msg/MarkerArray"),
        }
        for topic in pubs:
            wait_matched(cell, topic)
            wait_matched(planner, topic)
        sent_ns = time.monotonic_ns()
        image = _image(48, 64)
        pubs[camera].publish(image)
        pubs["/tf"].publish(_tf())
        pubs["/goc/plan"].publish(_markers())
        for sub, sent in ((images, image), (tf, _tf()), (plan, _markers())):
            got = receive(sub, 1)
            assert len(got) == 1, sub.topic
            assert_same(got[0][0], sent)
            assert sent_ns <= got[0][1] <= time.monotonic_ns()
            assert sub.received == 1 and sub.lost == 0
        assert len(calls) == 1
        assert_same(calls[0][0], image)
        assert np.array_equal(msg.rgb(calls[0][0]), msg.rgb(image))
        assert cell.publisher("/tf", msg.TF) is pubs["/tf"]


def test_latched_message_reaches_a_late_subscriber(domain_id: int) -> None:
    with dds.Bus(domain_id, loopback=True) as cell, dds.Bus(domain_id, loopback=True) as planner:
        static = cell.publisher("/tf_static", msg.TF, "latched")
        static.publish(msg.tf_message([]))
        static.publish(_tf())
        late = planner.subscribe("/tf_static", msg.TF, "latched")
        got = receive(late, 1)
        assert len(got) == 1
        assert_same(got[0][0], _tf())
        assert not dds.wait([late], 0.2)


def test_wait_times_out_then_wakes_on_a_sample(domain_id: int) -> None:
    with dds.Bus(domain_id, loopback=True) as a, dds.Bus(domain_id, loopback=True) as b:
        sub = b.subscribe("/goc/graph", msg.STRING, "reliable")
        other = b.subscribe("/unused", msg.STRING, "reliable")
        pub = a.publisher("/goc/graph", msg.STRING)
        wait_matched(a, "/goc/graph")
        assert b.wait([sub, other], 0.05) is False
        assert sub.take() == []
        pub.publish(msg.string("hello"))
        assert b.wait([other, sub], SAMPLE_TIMEOUT_S) is True
        (message, _), *rest = sub.take()
        assert message.data == "hello" and rest == []
        assert not sub.pending and other.take() == []


def test_images_across_processes(domain_id: int) -> None:
    count, topic = 30, "/camera/color/image_raw"
    with dds.Bus(domain_id, loopback=True) as bus:
        sub = bus.subscribe(topic, msg.IMAGE, "sensor")
        child = subprocess.Popen(
            [sys.executable, str(CHILD), str(domain_id), topic, str(count), "sensor"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            got = _receive_from(child, sub, count)
        finally:
            child.kill()
            child.communicate(timeout=10)
    stamps = [msg.stamp_ns(m) for m, _ in got]
    assert len(got) >= count - 2, f"received {len(got)} of {count}, lost {sub.lost}"
    assert stamps == sorted(set(stamps))
    assert all(m.height == 256 and m.width == 256 and len(m.data) == 256 * 256 * 3 for m, _ in got)
    received = [ns for _, ns in got]
    assert received == sorted(received)


def _receive_from(child: subprocess.Popen[str], sub: dds.Subscription, count: int) -> list:
    """Samples of ``sub`` until ``count``, the child exits, or 30 s pass."""
    deadline = time.monotonic() + 30.0
    got: list[tuple[Any, int]] = []
    while len(got) < count and time.monotonic() < deadline:
        if dds.wait([sub], 1.0):
            got += sub.take()
        elif child.poll() is not None:
            break
    return got


def test_a_full_queue_drops_the_oldest(domain_id: int) -> None:
    seen: list[str] = []
    with dds.Bus(domain_id, loopback=True) as a, dds.Bus(domain_id, loopback=True) as b:
        sub = b.subscribe(
            "/goc/graph", msg.STRING, "reliable", lambda m, _: seen.append(m.data), queue_size=3
        )
        pub = a.publisher("/goc/graph", msg.STRING)
        wait_matched(a, "/goc/graph")
        for i in range(5):
            pub.publish(msg.string(str(i)))
        deadline = time.monotonic() + SAMPLE_TIMEOUT_S
        while sub.received < 5 and time.monotonic() < deadline:
            dds.wait([sub], 0.1)
        assert [m.data for m, _ in sub.take()] == ["2", "3", "4"]
        assert seen == ["0", "1", "2", "3", "4"]
        assert sub.received == 5 and sub.dropped == 2 and sub.lost == 0


def test_qos_matching_follows_dds_rules(domain_id: int) -> None:
    with dds.Bus(domain_id, loopback=True) as a, dds.Bus(domain_id, loopback=True) as b:
        a.publisher("/best_effort", msg.STRING, "sensor")
        a.publisher("/volatile", msg.STRING, "reliable")
        strict = b.subscribe("/best_effort", msg.STRING, "reliable")
        history = b.subscribe("/volatile", msg.STRING, "latched")
        lenient = b.subscribe("/best_effort", msg.STRING, "sensor")
        plain = b.subscribe("/volatile", msg.STRING, "sensor")
        wait_matched(a, "/best_effort")
        wait_matched(a, "/volatile")
        assert lenient.matched == 1 and plain.matched == 1
        assert strict.matched == 0 and history.matched == 0


# ------------------------------------------------------------------------------- errors


def test_wrong_message_type_names_both(domain_id: int) -> None:
    with dds.Bus(domain_id, loopback=True) as bus:
        pub = bus.publisher("/panda_0/goc/gripper_cmd", msg.STRING)
        with pytest.raises(GocError, match=r"std_msgs/msg/String.*std_msgs/msg/Bool"):
            pub.publish(T["std_msgs/msg/Bool"](data=True))
        with pytest.raises(GocError, match=r"std_msgs/msg/String.*std_msgs/msg/Bool"):
            bus.publisher("/panda_0/goc/gripper_cmd", "std_msgs/msg/Bool")
        with pytest.raises(GocError, match="std_msgs/msg/String"):
            bus.subscribe("/panda_0/goc/gripper_cmd", "std_msgs/msg/Bool")
        with pytest.raises(GocError, match="nope_msgs/msg/Nothing"):
            bus.subscribe("/x", "nope_msgs/msg/Nothing")


def test_bad_qos_lists_the_valid_ones(domain_id: int) -> None:
    with dds.Bus(domain_id, loopback=True) as bus:
        with pytest.raises(ConfigError, match=r"'fast'.*latched, reliable, sensor"):
            bus.publisher("/x", msg.STRING, "fast")
        with pytest.raises(ConfigError, match=r"'best_effort'.*latched, reliable, sensor"):
            bus.subscribe("/x", msg.STRING, "best_effort")
    assert dds.QOS == ("sensor", "reliable", "latched")


@pytest.mark.parametrize("bad", [-1, 233, 1000, "0", 1.5, True])
def test_bad_domain_id_is_named(bad: Any) -> None:
    with pytest.raises(ConfigError, match=f"domain id {bad!r}.*0..232"):
        dds.Bus(bad, loopback=True)


def test_close_is_idempotent_and_final(domain_id: int) -> None:
    bus = dds.Bus(domain_id, loopback=True)
    pub = bus.publisher("/goc/graph", msg.STRING)
    sub = bus.subscribe("/goc/graph", msg.STRING, "reliable")
    bus.close()
    bus.close()
    assert bus.closed
    with pytest.raises(GocError, match="closed"):
        bus.publisher("/y", msg.STRING)
    with pytest.raises(GocError, match="/goc/graph"):
        pub.publish(msg.string("late"))
    assert sub.take() == [] and sub.matched == 0
