"""Bad inputs to the tools: one ``error:`` message naming the culprit, exit 2, no traceback.

`goc report` lists each unreadable ``metrics.json`` (in ``report.md`` and on stderr, with
the reason) and goes on with the readable runs; `goc graph` refuses a malformed
``graph.json``, an ``--out`` it cannot write and a cycle out of range; `goc bench` refuses
``--seeds`` < 1, unknown scenarios and an ``--out`` directory before running anything; a
corrupt bag is a clean error of the replay world, and ``goc_bag.metadata.recorded`` falls
back instead of raising.
"""

from __future__ import annotations

import csv
import errno
import io
import json
import os
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from goc_framework.cli import main

DATA = Path(__file__).parent / "data"
GOC = [sys.executable, "-m", "goc_framework.cli"]


def goc(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``goc ARGS`` in a subprocess (the real exit status)."""
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    return subprocess.run(
        [*GOC, *args], cwd=cwd, capture_output=True, text=True, env=env, timeout=300
    )


def clean_error(err: str, *names: str) -> None:
    """One ``error:`` message naming every one of ``names``, without a traceback."""
    assert "Traceback" not in err, err
    assert err.count("error: ") == 1, err
    message = err.split("error: ", 1)[1]
    for name in names:
        assert name in message, (name, err)


@pytest.fixture(scope="module")
def real_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real 2 s block-stacking run (``metrics.json``, ``cycles.csv``, ``graph.json``)."""
    base = tmp_path_factory.mktemp("real")
    out = base / "run"
    res = goc(
        "run",
        "env=kinematic",
        "task=block_stacking",
        "seed=0",
        "max_time=2",
        f"hydra.run.dir={out}",
        cwd=base,
    )
    assert res.returncode == 0, res.stderr
    return out


def copy_run(run: Path, dst: Path) -> Path:
    """A copy of ``run``'s outputs (without Hydra's files) at ``dst``."""
    dst.mkdir(parents=True)
    for name in ("metrics.json", "cycles.csv", "events.json", "graph.json"):
        shutil.copy(run / name, dst / name)
    return dst


# --- goc report ----------------------------------------------------------------------------


def bad_metrics(good: dict) -> dict[str, tuple[bytes, str]]:
    """Name -> (file content, the reason the report must give)."""
    no_max = {k: v for k, v in good.items() if k != "max_cycle_s"}
    nan = dict(good, avg_cycle_s=float("nan"))
    text = json.dumps(dict(good, reason="é"), ensure_ascii=False)
    return {
        "not_utf8": (text.encode("latin-1"), "not UTF-8"),
        "not_json": (b"{not json", "not JSON"),
        "a_list": (b"[1, 2]", "not a JSON object (a list)"),
        "empty": (b"{}", "task missing; max_cycle_s missing"),
        "no_max_cycle": (json.dumps(no_max).encode(), "max_cycle_s missing"),
        "config_string": (
            json.dumps(dict(good, config="goc_mpc")).encode(),
            "config is a string, not a mapping",
        ),
        "nan": (json.dumps(nan).encode(), "avg_cycle_s is NaN, not a finite number >= 0"),
        "task_list": (
            json.dumps(dict(good, task=["block_stacking"])).encode(),
            "task is a list, not a string",
        ),
    }


@pytest.fixture(scope="module")
def sweeps(real_run: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Two sweeps of the same two good runs: one alone, one with every bad metrics.json."""
    base = tmp_path_factory.mktemp("sweeps")
    good, mixed = base / "good", base / "mixed"
    for sweep in (good, mixed):
        for name in ("goc_mpc-0", "goc_mpc-1"):
            copy_run(real_run, sweep / name)
    metrics = json.loads((real_run / "metrics.json").read_text())
    for name, (content, _) in bad_metrics(metrics).items():
        (mixed / "bad" / name).mkdir(parents=True)
        (mixed / "bad" / name / "metrics.json").write_bytes(content)
    return good, mixed


def test_report_lists_unreadable_runs_and_goes_on(
    sweeps: tuple[Path, Path], real_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good, mixed = sweeps
    assert main(["report", str(good)]) == 0
    alone = capsys.readouterr()
    assert "Unreadable" not in alone.out
    # no warning: stderr only says what the report wrote
    assert alone.err.startswith("goc report: wrote report.md") and len(alone.err.splitlines()) == 1
    assert main(["report", str(mixed)]) == 0
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    md = (mixed / "report.md").read_text()
    assert md == cap.out
    assert "| block_stacking | none | goc_mpc | 0/2 |" in md
    rows = list(csv.DictReader((mixed / "report.csv").open()))
    assert [(r["task"], r["planner"], r["runs"]) for r in rows] == [
        ("block_stacking", "goc_mpc", "2")
    ]
    metrics = json.loads((real_run / "metrics.json").read_text())
    for name, (_, reason) in bad_metrics(metrics).items():
        rel = f"bad/{name}/metrics.json"
        assert f"- `{rel}`: {reason}" in md, (name, md)
        line = next(x for x in cap.err.splitlines() if str(mixed / rel) in x)
        assert line.startswith("warning: ") and reason in line, line
    # the readable runs are reported exactly as without the unreadable files
    assert (mixed / "report.csv").read_bytes() == (good / "report.csv").read_bytes()
    section = md.index("\n## Unreadable runs")
    figures = md.index("\n## Figures")
    assert md[:section] + md[figures:] == (good / "report.md").read_text()


def test_report_of_a_missing_empty_or_all_bad_dir_is_a_clean_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["report", str(tmp_path / "nope")]) == 2
    clean_error(capsys.readouterr().err, str(tmp_path / "nope"), "no such directory")
    assert main(["report", str(tmp_path)]) == 2
    clean_error(capsys.readouterr().err, str(tmp_path), "no metrics.json")
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "metrics.json").write_text("{}")
    assert main(["report", str(tmp_path)]) == 2
    clean_error(capsys.readouterr().err, "no readable metrics.json", "task missing")
    assert not (tmp_path / "report.md").exists()


def test_report_exit_status_in_a_subprocess(sweeps: tuple[Path, Path], tmp_path: Path) -> None:
    _, mixed = sweeps
    res = goc("report", str(mixed), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr and "| block_stacking | none | goc_mpc |" in res.stdout
    assert res.stderr.count("warning: ") == len(list((mixed / "bad").iterdir()))
    res = goc("report", str(tmp_path / "nope"), cwd=tmp_path)
    assert res.returncode == 2
    clean_error(res.stderr, "no such directory")


# --- goc graph -----------------------------------------------------------------------------

BAD_GRAPHS = {
    "a_list": (b"[1, 2]", "expected an object, got a list"),
    "not_json": (b'{"task": ', "cannot read the run's graph"),
    "not_utf8": (b'{"task": "\xff"}', "cannot read the run's graph"),
    "nodes_number": (
        b'{"task": "t", "agents": [], "subtasks": [], "nodes": 3, "edges": []}',
        "nodes: expected a list, got a number",
    ),
}


@pytest.mark.parametrize("case", [*BAD_GRAPHS, "unknown_target"])
def test_graph_refuses_a_malformed_graph_json(
    case: str, real_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = copy_run(real_run, tmp_path / "run")
    if case == "unknown_target":
        graph = json.loads((run / "graph.json").read_text())
        graph["edges"][0]["target"] = "nowhere"
        content, why = json.dumps(graph).encode(), "edges[0].target: 'nowhere' is not a node"
    else:
        content, why = BAD_GRAPHS[case]
    (run / "graph.json").write_bytes(content)
    assert main(["graph", str(run), "--out", str(tmp_path / "g.png")]) == 2
    clean_error(capsys.readouterr().err, str(run / "graph.json"), why)
    assert not (tmp_path / "g.png").exists()


def test_graph_out_must_be_an_image_file(
    real_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "figs"
    folder.mkdir()
    assert main(["graph", str(real_run), "--out", str(folder)]) == 2
    clean_error(capsys.readouterr().err, f"--out {folder}", "is a directory")
    assert not Path(f"{folder}.png").exists()
    for name in ("g.txt", "g"):
        assert main(["graph", str(real_run), "--out", str(tmp_path / name)]) == 2
        clean_error(capsys.readouterr().err, str(tmp_path / name), ".png", "matplotlib", ".svg")
    for name in ("g.png", "g.svg"):
        out = tmp_path / "sub" / name
        assert main(["graph", str(real_run), "--out", str(out)]) == 0
        assert capsys.readouterr().out == f"{out}\n" and out.is_file()


def test_graph_cycle_out_of_range_lists_the_valid_range(
    real_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with (real_run / "cycles.csv").open() as f:
        n = sum(1 for _ in csv.DictReader(f))
    out = tmp_path / "c.png"
    for k in (n, -n - 1):
        assert main(["graph", str(real_run), "--cycle", str(k), "--out", str(out)]) == 2
        clean_error(capsys.readouterr().err, f"no cycle {k}", f"valid: --cycle 0 to {n - 1}")
    assert main(["graph", str(real_run), "--cycle", str(n - 1), "--out", str(out)]) == 0
    assert main(["graph", str(tmp_path / "nope")]) == 2
    clean_error(capsys.readouterr().err, str(tmp_path / "nope"), "no such run directory")


# --- goc bench -----------------------------------------------------------------------------


@pytest.fixture
def no_episodes(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if `goc bench` runs a scenario."""
    from goc_framework.experiments import bench

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a scenario ran despite bad input")

    monkeypatch.setattr(bench, "run_scenario", refuse)


@pytest.mark.parametrize("seeds", ["0", "-1", "two"])
def test_bench_seeds_must_be_at_least_one(
    seeds: str, no_episodes: None, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "--scenarios", "block_stacking_3x2", "--seeds", seeds])
    assert exit_.value.code == 2
    clean_error(capsys.readouterr().err, "--seeds", f"must be an integer >= 1, got {seeds!r}")


def test_bench_unknown_scenario_and_out_directory(
    tmp_path: Path, no_episodes: None, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["bench", "--scenarios", "block_stacking_3x2,nope", "--seeds", "1"]) == 2
    cap = capsys.readouterr()
    clean_error(cap.err, "unknown scenario 'nope'", "valid: all, block_stacking_3x2")
    assert cap.out == ""
    assert main(["bench", "--scenarios", "block_stacking_3x2", "--out", str(tmp_path)]) == 2
    cap = capsys.readouterr()
    clean_error(cap.err, f"--out {tmp_path}", "is a directory")
    assert cap.out == ""  # nothing ran, not even the machine line was printed
    missing = tmp_path / "no" / "b.json"
    assert main(["bench", "--out", str(missing)]) == 2
    clean_error(capsys.readouterr().err, str(missing), "does not exist")


# --- corrupt bags --------------------------------------------------------------------------

SAMPLE = DATA.parent.parent / "plugins/goc_bag/src/goc_bag/samples/block_stacking.mcap"


def flipped(data: bytes, at: int, n: int = 64) -> bytes:
    """``data`` with ``n`` bytes inverted from offset ``at``."""
    out = bytearray(data)
    for i in range(at, min(at + n, len(out))):
        out[i] ^= 0xFF
    return bytes(out)


def wrong_type_bag(path: Path) -> Path:
    """A bag whose ``/joint_states`` holds ``std_msgs/String`` messages."""
    from goc_bag import messages as msg
    from rosbags.rosbag2 import StoragePlugin, Writer

    tmp = path.with_suffix(".d")
    with Writer(tmp, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/joint_states", msg.STRING, typestore=msg.TYPESTORE)
        w.write(conn, 0, msg.serialize(msg.string("not joints")))
    (tmp / f"{tmp.name}.mcap").replace(path)
    return path


CORRUPT = {
    "head_zstd": ("Data corruption detected", lambda d: flipped(d, 1000)),
    "head_message": ("does not decode: corrupt bag", lambda d: flipped(d, 200)),
    "head_index": ("corrupt bag: /goc/scene lists 1 message(s)", lambda d: flipped(d, 400)),
    "magic": ("not a readable ROS 2 bag", lambda d: flipped(d, 8)),
    "middle": ("corrupt or truncated bag", lambda d: flipped(d, len(d) // 2)),
    "truncated": ("not a readable ROS 2 bag", lambda d: d[: len(d) // 2]),
    "not_mcap": ("not a readable ROS 2 bag", lambda d: b"\x89MCAP0\r\n" + b"junk" * 40),
    "wrong_type": ("holds std_msgs/msg/String messages, not sensor_msgs/msg/JointState", None),
}


def corrupt_bag(case: str, tmp_path: Path) -> tuple[Path, str]:
    """The bag of ``case`` in ``tmp_path`` and a phrase its error must hold."""
    pytest.importorskip("goc_bag")
    phrase, make = CORRUPT[case]
    path = tmp_path / f"{case}.mcap"
    if make is None:
        return wrong_type_bag(path), phrase
    path.write_bytes(make(SAMPLE.read_bytes()))
    return path, phrase


@pytest.mark.parametrize("case", list(CORRUPT))
def test_corrupt_bag_is_a_clean_error(
    case: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("goc_bag")
    from goc_bag.metadata import recorded, scene
    from goc_bag.reader import Bag
    from goc_bag.topics import Topics

    from goc_framework.errors import GocError

    bag, phrase = corrupt_bag(case, tmp_path)
    # never raises: the head of a bag in the middle of which a chunk is corrupt still reads
    fallback = {"fallback", "block_stacking"} if case == "middle" else {"fallback"}
    assert recorded("task", str(bag), "/goc/scene", None, "fallback") in fallback
    if case.startswith(("head", "magic", "truncated", "not_mcap")):
        with pytest.raises(GocError, match=bag.name):
            scene(bag)
    with pytest.raises(GocError) as err:
        opened = Bag(bag, Topics(), ["left", "right"])
        for _ in opened.steps():
            pass
    assert str(bag) in str(err.value) and phrase in str(err.value), str(err.value)
    monkeypatch.chdir(tmp_path)
    status = main(["run", "perception=replay", f"replay.path={bag}", "hydra.run.dir=out"])
    clean_error(capsys.readouterr().err, str(bag), phrase)
    assert status == 2


def test_corrupt_bag_exit_status_in_a_subprocess(tmp_path: Path) -> None:
    bag, phrase = corrupt_bag("head_zstd", tmp_path)
    res = goc("run", "perception=replay", f"replay.path={bag}", "hydra.run.dir=out", cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    clean_error(res.stderr, str(bag), phrase)


# --- files that would block, exhaust memory or recurse without bound (issue 27) -------------

HUGE_INT = "1" * 5000
"""A JSON integer of 5,000 digits: more than Python converts (its int-digit limit)."""


def make_fifo(path: Path) -> Path:
    """A FIFO at ``path`` (nothing ever writes to it: opening it to read would block)."""
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this platform")
    os.mkfifo(path)
    return path


def deep_chain(base: Path, levels: int) -> tuple[list[Path], bool]:
    """Directories ``base/d/d/...`` up to ``levels`` deep (fewer where paths get too long).

    Returns:
        Every directory made, shallowest first, and whether all ``levels`` were made.
    """
    base.mkdir(exist_ok=True)
    made, path = [], base
    for _ in range(levels):
        path = path / "d"
        try:
            os.mkdir(path)
        except OSError as exc:  # ENAMETOOLONG: as deep as the filesystem allows
            if exc.errno != errno.ENAMETOOLONG:
                raise
            return made, False
        made.append(path)
    return made, True


def remove_chain(made: Sequence[Path]) -> None:
    """Remove :func:`deep_chain`'s directories deepest first (``shutil.rmtree`` recurses)."""
    for path in reversed(made):
        for entry in os.scandir(path):
            os.unlink(entry.path)
        os.rmdir(path)


def unreadable_lines(md: str) -> dict[str, str]:
    """The ``Unreadable runs`` section of ``report.md``: relative path -> reason."""
    section = md.split("\n## Unreadable runs (left out)\n", 1)[1].split("\n## ", 1)[0]
    lines = [x[2:] for x in section.splitlines() if x.startswith("- `")]
    return dict(x.split("`: ", 1) for x in (x.removeprefix("`") for x in lines))


@pytest.fixture
def hostile_sweep(real_run: Path, tmp_path: Path) -> Iterator[tuple[Path, dict[str, str]]]:
    """A sweep of two good runs and every hostile run; relative path -> expected reason."""
    from goc_framework.experiments.report import MAX_DIR_DEPTH

    sweep = tmp_path / "sweep"
    for name in ("goc_mpc-0", "goc_mpc-1"):
        copy_run(real_run, sweep / name)
    good = (real_run / "metrics.json").read_text()
    expected = {}
    (sweep / "fifo_metrics").mkdir()
    make_fifo(sweep / "fifo_metrics" / "metrics.json")
    expected["fifo_metrics/metrics.json"] = "not a regular file (a FIFO (named pipe))"
    (sweep / "zero").mkdir()
    (sweep / "zero" / "metrics.json").symlink_to("/dev/zero")
    expected["zero/metrics.json"] = "a symlink to a character device (/dev/zero)"
    (sweep / "loop").mkdir()
    (sweep / "loop" / "metrics.json").symlink_to("metrics.json")
    expected["loop/metrics.json"] = "a symlink loop"
    (sweep / "digits").mkdir()
    text = json.dumps(dict(json.loads(good), max_cycle_s="HUGE"))
    text = text.replace('"HUGE"', HUGE_INT)
    (sweep / "digits" / "metrics.json").write_text(text)
    expected["digits/metrics.json"] = "not JSON (an integer of 5000 digits (the limit is 4300))"
    (sweep / "fifo_cycles").mkdir()
    (sweep / "fifo_cycles" / "metrics.json").write_text(good)
    make_fifo(sweep / "fifo_cycles" / "cycles.csv")
    expected["fifo_cycles/cycles.csv"] = "not a regular file (a FIFO (named pipe))"
    made, _ = deep_chain(sweep / "deep", 1500)
    assert len(made) > MAX_DIR_DEPTH + 1
    (made[-1] / "metrics.json").write_text(good)  # too deep to be found, where it was made
    capped = made[MAX_DIR_DEPTH - 2].relative_to(sweep).as_posix()  # sweep/deep: level 1
    expected[capped] = f"{MAX_DIR_DEPTH} directory levels below {sweep}, the limit of goc report"
    locked = sweep / "locked" / "run"
    copy_run(real_run, locked)
    locked.parent.chmod(0)
    try:
        if not os.access(locked.parent, os.R_OK):  # as root, the directory stays readable
            expected["locked"] = "directory cannot be read (Permission denied); not searched"
        yield sweep, expected
    finally:
        locked.parent.chmod(0o755)
        remove_chain(made)


def test_report_lists_hostile_runs_and_returns(hostile_sweep: tuple[Path, dict[str, str]]) -> None:
    sweep, expected = hostile_sweep
    res = goc("report", str(sweep), cwd=sweep.parent)  # a subprocess: a FIFO cannot hang us
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr and "RecursionError" not in res.stderr
    runs = 2 if "locked" in expected else 3  # root reads the locked run
    assert f"| block_stacking | none | goc_mpc | 0/{runs} |" in res.stdout
    listed = unreadable_lines((sweep / "report.md").read_text())
    for rel, reason in expected.items():
        assert rel in listed and reason in listed[rel], (rel, listed)
        line = next(x for x in res.stderr.splitlines() if f"{sweep / rel}:" in x)
        assert line.startswith("warning: ") and reason in line, line
    assert "locked" in listed or os.access(sweep / "locked", os.R_OK)


def test_report_lists_a_directory_it_cannot_list(
    real_run: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Without permission (simulated: root can read every directory)."""
    for name in ("ok", "locked/run"):
        copy_run(real_run, tmp_path / name)
    scandir = os.scandir

    def refuse(path: Any) -> Any:
        if Path(path) == tmp_path / "locked":
            raise PermissionError(13, "Permission denied", str(path))
        return scandir(path)

    from goc_framework.experiments import report

    monkeypatch.setattr(report.os, "scandir", refuse)
    assert main(["report", str(tmp_path)]) == 0
    cap = capsys.readouterr()
    reason = "directory cannot be read (Permission denied); not searched"
    assert unreadable_lines(cap.out) == {"locked": reason}
    assert f"warning: {tmp_path / 'locked'}: unreadable" in cap.err and reason in cap.err


def test_report_of_only_a_too_deep_run_names_the_cap(
    tmp_path: Path, real_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from goc_framework.experiments.report import MAX_DIR_DEPTH

    made, _ = deep_chain(tmp_path, 1500)
    try:
        shutil.copy(real_run / "metrics.json", made[-1] / "metrics.json")
        assert main(["report", str(tmp_path)]) == 2
        clean_error(
            capsys.readouterr().err,
            "no readable metrics.json",
            f"{MAX_DIR_DEPTH} directory levels below {tmp_path}",
            "MAX_DIR_DEPTH",
        )
    finally:
        remove_chain(made)


@pytest.mark.parametrize("case", ["fifo", "fifo_cycles", "dev_zero", "loop", "digits", "deep"])
def test_graph_refuses_a_hostile_graph_json(case: str, real_run: Path, tmp_path: Path) -> None:
    run = copy_run(real_run, tmp_path / "run")
    graph = run / "graph.json"
    culprit, args = graph, ["--out", str(tmp_path / "g.png")]
    graph.unlink()
    if case == "fifo":
        make_fifo(graph)
        why = "not a regular file (a FIFO (named pipe))"
    elif case == "fifo_cycles":
        shutil.copy(real_run / "graph.json", graph)
        (run / "cycles.csv").unlink()
        culprit, args = make_fifo(run / "cycles.csv"), [*args, "--cycle", "0"]
        why = "cannot read the run's cycles (not a regular file (a FIFO (named pipe)))"
    elif case == "dev_zero":
        graph.symlink_to("/dev/zero")
        why = "a symlink to a character device (/dev/zero), not a regular file"
    elif case == "loop":
        graph.symlink_to("graph.json")
        why = "a symlink loop"
    elif case == "digits":
        graph.write_text('{"task": "t", "agents": [' + HUGE_INT + "]}")
        why = "an integer of 5000 digits (the limit is 4300)"
    else:
        graph.write_text("[" * 5000 + "]" * 5000)
        why = "nested 5000 levels deep, deeper than the limit of"
    res = goc("graph", str(run), *args, cwd=tmp_path)  # a subprocess: a FIFO cannot hang us
    assert res.returncode == 2, res.stderr
    clean_error(res.stderr, str(culprit), why)
    assert not (tmp_path / "g.png").exists()


def lying_npz(path: Path) -> Path:
    """An ``.npz`` whose ``float64`` member's header claims 2**40 floats, with 8 bytes of data."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (2**40,)}
    )
    manifest = io.BytesIO()
    np.save(manifest, np.frombuffer(b"{}", dtype=np.uint8))
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("manifest.npy", manifest.getvalue())
        z.writestr("float64.npy", b"\x93NUMPY\x01\x00" + header.getvalue()[8:] + bytes(8))
    return path


def zip_bomb(path: Path, size: int) -> Path:
    """An ``.npz`` whose one member is ``size`` zero bytes, deflated (small on disk)."""
    chunk = bytes(1 << 20)
    with (
        zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z,
        z.open("float64.npy", "w", force_zip64=True) as f,
    ):
        for _ in range(size // len(chunk)):
            f.write(chunk)
        f.write(bytes(size % len(chunk)))
    return path


def test_compare_refuses_an_npz_whose_header_lies(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = lying_npz(tmp_path / "lying.npz")
    assert main(["compare", "--problems", str(bad), "solver/horizon=piqp"]) == 2
    clean_error(
        capsys.readouterr().err,
        str(bad),
        "member 'float64' refused",
        "its header claims 8.0 TiB (8796093022208 bytes) of data",
        "the member holds 8 bytes",
    )


def test_compare_refuses_a_zip_bomb_before_inflating_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from goc_framework.experiments.recording import MAX_INFLATED_BYTES

    bomb = zip_bomb(tmp_path / "bomb.npz", MAX_INFLATED_BYTES + 1)
    assert bomb.stat().st_size < MAX_INFLATED_BYTES // 100
    assert main(["compare", "--problems", str(bomb), "solver/horizon=piqp"]) == 2
    clean_error(
        capsys.readouterr().err,
        str(bomb),
        "'float64.npy': 1.0 GiB (1073741825 bytes)",
        "more than 1.0 GiB (1073741824 bytes) (MAX_INFLATED_BYTES",
    )


def test_compare_refuses_a_fifo_and_dev_zero(tmp_path: Path) -> None:
    fifo = make_fifo(tmp_path / "fifo.npz")
    res = goc("compare", "--problems", str(fifo), "solver/horizon=piqp", cwd=tmp_path)
    assert res.returncode == 2
    clean_error(res.stderr, str(fifo), "not a problems file (not a regular file (a FIFO")
    zero = tmp_path / "zero.npz"
    zero.symlink_to("/dev/zero")
    res = goc("compare", "--problems", str(zero), "solver/horizon=piqp", cwd=tmp_path)
    assert res.returncode == 2
    clean_error(res.stderr, str(zero), "a symlink to a character device (/dev/zero)")
