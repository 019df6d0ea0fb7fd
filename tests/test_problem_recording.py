"""Recorded subproblems (`problems.npz`): round trip, `goc compare`, and refusing bad files.

The round-trip oracle: problems recorded from a real episode, encoded and decoded, give
every installed backend exactly the solutions the original problems give. A file can never
run code: an old pickle file and an npz with an object array are refused without
unpickling (a payload that would create a marker file leaves none).
"""

from __future__ import annotations

import copy
import csv
import gzip
import json
import os
import pathlib
import pickle
import subprocess
import sys
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from goc_framework import registry
from goc_framework.cli import CONF_DIR, main
from goc_framework.cli.hydra_configs import register_plugin_configs
from goc_framework.errors import GocError
from goc_framework.experiments.problem_codec import ProblemCodecError, decode, encode
from goc_framework.experiments.recording import (
    MANIFEST,
    POOLS,
    SLOTS,
    ProblemRecorder,
    load_problems,
)
from goc_framework.experiments.run import run_from_config

GOC = [sys.executable, "-m", "goc_framework.cli"]
BACKENDS = [(slot, name) for slot in SLOTS for name in sorted(registry.available(slot))]
TIMING_COLUMNS = ("median_ms", "p95_ms", "max_ms")


class Recorded(NamedTuple):
    path: Path
    instances: dict[str, list[tuple[Any, Any]]]  # the problems the run solved, in memory


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Recorded:
    """A real block-stacking episode (kinematic, seed 0) run with ``record_problems=true``."""
    out = tmp_path_factory.mktemp("recorded") / "run"
    register_plugin_configs([CONF_DIR])
    GlobalHydra.instance().clear()
    overrides = ["task=block_stacking", "env=kinematic", "seed=0", "record_problems=true"]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=overrides)
    GlobalHydra.instance().clear()
    recorders: list[ProblemRecorder] = []
    save = ProblemRecorder.save

    def keep(self: ProblemRecorder, path: Path, meta: dict[str, Any] | None = None) -> None:
        recorders.append(self)
        save(self, path, meta)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ProblemRecorder, "save", keep)
        run_from_config(cfg, out_dir=out)
    assert len(recorders) == 1
    assert all(recorders[0].instances[s] for s in SLOTS)
    return Recorded(out / "problems.npz", recorders[0].instances)


def goc(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*GOC, *args], cwd=cwd, capture_output=True, text=True, timeout=600, env=dict(os.environ)
    )


def run_main(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def solution_arrays(slot: str, sol: Any) -> list[np.ndarray]:
    if slot == "waypoint":
        return [sol.w]
    if slot == "timing":
        return [*sol.taus, *sol.velocities]
    return [sol.positions, sol.velocities]


def solve(slot: str, solver: Any, problem: Any, start: Any) -> Any:
    return solver.solve(problem, start) if slot == "waypoint" else solver.solve(problem)


def same_encoding(a: Any, b: Any) -> bool:
    (ma, aa), (mb, ab) = encode(a), encode(b)
    return (
        ma == mb
        and aa.keys() == ab.keys()
        and all(
            aa[k].dtype == ab[k].dtype and np.array_equal(aa[k], ab[k], equal_nan=True) for k in aa
        )
    )


# ----------------------------------------------------------------------------- round trip


@pytest.mark.slow
@pytest.mark.parametrize(("slot", "name"), BACKENDS, ids=[f"{s}-{n}" for s, n in BACKENDS])
def test_round_trip_gives_identical_solutions(recorded: Recorded, slot: str, name: str) -> None:
    originals = recorded.instances[slot]
    decoded = [decode(*encode(p), tag=slot) for p, _ in originals]
    on_original, on_decoded = registry.create(slot, name), registry.create(slot, name)
    for i, ((p, start), q) in enumerate(zip(originals, decoded, strict=True)):
        a = solve(slot, on_original, p, start)
        b = solve(slot, on_decoded, q, None if start is None else start.copy())
        xa, xb = solution_arrays(slot, a), solution_arrays(slot, b)
        assert a.success == b.success, (slot, name, i)
        assert len(xa) == len(xb) and all(
            np.array_equal(u, v) for u, v in zip(xa, xb, strict=True)
        ), (slot, name, i)


@pytest.mark.slow
def test_the_file_holds_exactly_the_recorded_problems(recorded: Recorded) -> None:
    loaded = load_problems(recorded.path)
    assert loaded.meta == {"task": "block_stacking"}
    for slot in SLOTS:
        assert len(loaded.instances[slot]) == len(recorded.instances[slot])
        for (p, start), (q, start2) in zip(
            recorded.instances[slot], loaded.instances[slot], strict=True
        ):
            assert type(q) is type(p) and same_encoding(p, q)
            assert (start is None and start2 is None) or np.array_equal(start, start2)
    with np.load(recorded.path, allow_pickle=False) as npz:
        assert sorted(npz.files) == sorted([MANIFEST, *POOLS])


@pytest.mark.slow
def test_decoded_waypoint_problem_keeps_its_observed_maps(recorded: Recorded) -> None:
    p, _ = recorded.instances["waypoint"][0]
    q = decode(*encode(p))
    in_terms = {id(m) for t in q.terms for m in t.maps}
    assert [id(m) in in_terms for m, _ in q.observed] == [
        id(m) in {id(x) for t in p.terms for x in t.maps} for m, _ in p.observed
    ]
    keypoints = {k: np.full(3, 0.25) for _, k in p.observed}
    p2 = copy.deepcopy(p)
    p2.refresh(p.q0 + 0.01, keypoints)
    q.refresh(p.q0 + 0.01, keypoints)
    w = p.w_guess
    assert np.array_equal(p2.constraints(w), q.constraints(w))


@pytest.mark.slow
def test_compare_gives_the_table_of_the_original_problems(recorded: Recorded, tmp_path) -> None:
    names = {slot: [n for s, n in BACKENDS if s == slot] for slot in SLOTS}
    csv_out = tmp_path / "cmp.csv"
    selection = [f"solver/{slot}={','.join(names[slot])}" for slot in SLOTS]
    res = goc(
        "compare", "--problems", str(recorded.path), *selection, "--out", str(csv_out), cwd=tmp_path
    )
    assert res.returncode == 0, res.stderr
    with csv_out.open() as f:
        from_file = [
            {k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(f)
        ]
    expected = [row for slot in SLOTS for row in expected_rows(slot, names[slot], recorded)]
    assert [(r["slot"], r["backend"]) for r in from_file] == [
        (r["slot"], r["backend"]) for r in expected
    ]
    for got, want in zip(from_file, expected, strict=True):
        assert int(got["instances"]) == want["instances"], got
        assert int(got["failures"]) == want["failures"], got
        for key in ("max_violation", "median_gap", "max_gap"):
            assert float(got[key]) == pytest.approx(want[key], rel=1e-9, abs=1e-12, nan_ok=True), (
                got,
                key,
            )


def expected_rows(slot: str, names: list[str], recorded: Recorded) -> list[dict[str, Any]]:
    """The table's non-timing cells, computed here from the in-memory problems.

    Each backend solves every problem (one instance per backend, in order, as a run would);
    a failure is ``success`` false; the gap of a solved problem is
    ``(J - J_best) / max(1, |J_best|)`` with ``J_best`` the least objective of the backends
    that solved it; objectives and violations are each problem's ``solution_quality``.
    """
    from importlib import import_module

    quality = import_module(f"goc_framework.planning.problems.{slot}").solution_quality
    solved: dict[str, list[tuple[bool, float, float]]] = {}
    for name in names:
        solver = registry.create(slot, name)
        solved[name] = []
        for problem, start in recorded.instances[slot]:
            sol = solve(slot, solver, problem, None if start is None else start.copy())
            obj, viol = quality(problem, sol)
            solved[name].append((bool(sol.success), float(obj), float(viol)))
    n = len(recorded.instances[slot])
    best = [min((r[i][1] for r in solved.values() if r[i][0]), default=np.inf) for i in range(n)]
    rows = []
    for name, results in solved.items():
        gaps = [
            (obj - best[i]) / max(1.0, abs(best[i]))
            for i, (ok, obj, _) in enumerate(results)
            if ok and np.isfinite(best[i])
        ]
        rows.append(
            {
                "slot": slot,
                "backend": name,
                "instances": n,
                "failures": sum(not ok for ok, _, _ in results),
                "max_violation": max(v for _, _, v in results),
                "median_gap": float(np.median(gaps)) if gaps else float("nan"),
                "max_gap": max(gaps) if gaps else float("nan"),
            }
        )
    return rows


# ----------------------------------------------------------------------------- no code runs


class _Payload:
    """Unpickling this creates ``marker``: the proof that a loader ran code."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return (pathlib.Path.touch, (pathlib.Path(self.marker),))


def test_the_payload_is_live(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    pickle.loads(pickle.dumps(_Payload(marker)))
    assert marker.exists()  # so its absence below means nothing was unpickled


@pytest.mark.parametrize("name", ["problems.pkl.gz", "problems.npz"])
def test_old_pickle_file_is_refused_without_running_code(tmp_path: Path, name: str) -> None:
    marker = tmp_path / "pwned"
    evil = tmp_path / name
    data = {"format": "goc-problems/1", "meta": {}, "instances": _Payload(marker)}
    with gzip.open(evil, "wb") as f:
        pickle.dump(data, f)
    res = goc("compare", "--problems", str(evil), "solver/horizon=piqp", cwd=tmp_path)
    assert res.returncode == 2
    assert res.stderr.startswith(f"error: {evil}: ") and "pickle" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert res.stdout == ""
    assert not marker.exists()


def test_npz_with_an_object_array_is_refused_without_unpickling(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    evil = tmp_path / "problems.npz"
    manifest = {"format": "goc-problems", "version": 2, "meta": {}, "instances": {}}
    with evil.open("wb") as f:
        np.savez(
            f,
            manifest=np.frombuffer(json.dumps(manifest).encode(), dtype=np.uint8),
            float64=np.array([_Payload(marker)], dtype=object),
        )
    with pytest.raises(GocError, match=r"member 'float64' refused .*[Oo]bject arrays") as err:
        load_problems(evil)
    assert str(evil) in str(err.value)
    assert not marker.exists()


def test_npz_member_that_is_a_raw_pickle_is_refused(tmp_path: Path) -> None:
    import zipfile

    marker = tmp_path / "pwned"
    evil = tmp_path / "problems.npz"
    with zipfile.ZipFile(evil, "w") as z:
        z.writestr("manifest.npy", pickle.dumps(_Payload(marker)))
    with pytest.raises(GocError, match="is not a plain numeric array"):
        load_problems(evil)
    assert not marker.exists()


# ----------------------------------------------------------------------------- bad files


def read_file(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    with np.load(path, allow_pickle=False) as npz:
        pools = {k: npz[k] for k in POOLS}
        manifest = json.loads(npz[MANIFEST].tobytes())
    return manifest, pools


def write_file(path: Path, manifest: Any, pools: dict[str, np.ndarray], text: str = "") -> Path:
    raw = (text or json.dumps(manifest)).encode()
    with path.open("wb") as f:
        np.savez_compressed(f, manifest=np.frombuffer(raw, dtype=np.uint8), **pools)
    return path


@pytest.fixture
def small_file(recorded: Recorded, tmp_path: Path) -> Path:
    """A valid file with the first two instances of each slot."""
    recorder = ProblemRecorder()
    for slot in SLOTS:
        recorder.instances[slot] = recorded.instances[slot][:2]
    path = tmp_path / "small.npz"
    recorder.save(path, meta={"task": "block_stacking"})
    assert all(len(v) == 2 for v in load_problems(path).instances.values())
    return path


def test_missing_file(tmp_path: Path, capsys) -> None:
    code, out, err = run_main(
        capsys, "compare", "--problems", str(tmp_path / "no.npz"), "solver/horizon=piqp"
    )
    assert code == 2 and out == "" and f"{tmp_path / 'no.npz'}: no such problems file" in err


def test_empty_file(tmp_path: Path, capsys) -> None:
    empty = tmp_path / "problems.npz"
    empty.write_bytes(b"")
    code, out, err = run_main(capsys, "compare", "--problems", str(empty), "solver/horizon=piqp")
    assert code == 2 and out == ""
    assert err == f"error: {empty}: not a readable problems file (the file is empty)\n"


def test_directory_given_as_the_problems_file(tmp_path: Path, capsys) -> None:
    code, _, err = run_main(capsys, "compare", "--problems", str(tmp_path), "solver/horizon=piqp")
    assert code == 2 and "not a problems file" in err


@pytest.mark.slow
def test_truncated_file(small_file: Path, tmp_path: Path, capsys) -> None:
    cut = tmp_path / "cut.npz"
    data = small_file.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    code, out, err = run_main(capsys, "compare", "--problems", str(cut), "solver/horizon=piqp")
    assert code == 2 and out == ""
    assert err.startswith(f"error: {cut}: not a readable problems file (")
    assert len(err.splitlines()) == 1


@pytest.mark.slow
def test_wrong_manifest_version(small_file: Path, tmp_path: Path, capsys) -> None:
    manifest, pools = read_file(small_file)
    manifest["version"] = 99
    bad = write_file(tmp_path / "v99.npz", manifest, pools)
    code, out, err = run_main(capsys, "compare", "--problems", str(bad), "solver/horizon=piqp")
    assert code == 2 and out == ""
    assert err == f"error: {bad}: manifest: unsupported version 99 (this goc reads 2)\n"


@pytest.mark.slow
def test_unknown_constraint_type(small_file: Path, tmp_path: Path, capsys) -> None:
    manifest, pools = read_file(small_file)
    manifest["instances"]["waypoint"][1]["problem"]["constraints"][0]["type"] = "os.system"
    bad = write_file(tmp_path / "bogus.npz", manifest, pools)
    code, out, err = run_main(capsys, "compare", "--problems", str(bad), "solver/waypoint=sqp")
    assert code == 2 and out == ""
    assert err.startswith(
        f"error: {bad}: waypoint[1]: constraints[0].type: unknown constraint type 'os.system'; "
        "known: "
    )
    assert "grasp" in err and "reach" in err


@pytest.mark.slow
def test_empty_instances_for_a_slot(recorded: Recorded, tmp_path: Path, capsys) -> None:
    recorder = ProblemRecorder()
    recorder.instances["waypoint"] = recorded.instances["waypoint"][:1]
    path = tmp_path / "problems.npz"
    recorder.save(path)
    code, out, err = run_main(capsys, "compare", "--problems", str(path), "solver/horizon=piqp")
    assert code == 2 and out == ""
    assert err == (
        f"error: {path}: no horizon instances recorded (the run solved no horizon problem)\n"
    )


@pytest.mark.slow
def test_out_pointing_at_a_directory(small_file: Path, tmp_path: Path) -> None:
    res = goc(
        "compare", "--problems", str(small_file), "solver/horizon=piqp", "--out", str(tmp_path),
        cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr == f"error: --out {tmp_path}: is a directory; give the CSV file's name\n"


def test_out_in_a_missing_directory(tmp_path: Path, capsys) -> None:
    out = tmp_path / "nope" / "cmp.csv"
    code, stdout, err = run_main(
        capsys,
        "compare",
        "--problems",
        str(tmp_path / "x.npz"),
        "solver/horizon=piqp",
        "--out",
        str(out),
    )
    assert code == 2 and stdout == "" and "does not exist" in err


def test_bad_selection(tmp_path: Path, capsys) -> None:
    code, _, err = run_main(
        capsys, "compare", "--problems", str(tmp_path / "x.npz"), "solver/horizon=,"
    )
    assert code == 2 and "expected solver/SLOT=NAME" in err


FILE_MUTATIONS = {
    "nan in the manifest": (
        lambda m, p: None,
        lambda text: text.replace('"delta":0.001', '"delta":NaN', 1),
        "manifest: not valid JSON (NaN is not allowed",
    ),
    "an unexpected member": (
        lambda m, p: p.update(extra=np.zeros(2)),
        None,
        "members bool, extra, float64, int64 where float64, int64, bool belong",
    ),
    "a pool of the wrong dtype": (
        lambda m, p: p.update(int64=p["int64"].astype(np.int32)),
        None,
        "member 'int64': <i4",
    ),
    "a span past the end": (
        lambda m, p: m["instances"]["timing"][0]["arrays"]["le"].update(at=10**9),
        None,
        "timing[0]: arrays.le: the array is missing",
    ),
    "overlapping spans": (
        lambda m, p: m["instances"]["timing"][1]["arrays"]["stops.0"].update(
            at=m["instances"]["timing"][0]["arrays"]["stops.0"]["at"]
        ),
        None,
        "overlaps another array",
    ),
    "unreferenced data": (
        lambda m, p: p.update(float64=np.concatenate([p["float64"], [1.0]])),
        None,
        "member 'float64' holds data no array references",
    ),
    "a waypoint without its start": (
        lambda m, p: m["instances"]["waypoint"][0].update(start=None),
        None,
        "waypoint[0]: start: the initial point is missing",
    ),
    "a problem of another slot": (
        lambda m, p: m["instances"]["timing"].__setitem__(0, m["instances"]["horizon"][0]),
        None,
        "timing[0]: type: a horizon problem where a timing problem belongs",
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(FILE_MUTATIONS))
def test_bad_file_contents(small_file: Path, tmp_path: Path, case: str) -> None:
    mutate, edit_text, message = FILE_MUTATIONS[case]
    manifest, pools = read_file(small_file)
    mutate(manifest, pools)
    text = json.dumps(manifest, separators=(",", ":"))
    bad = write_file(tmp_path / "bad.npz", manifest, pools, edit_text(text) if edit_text else text)
    with pytest.raises(GocError) as err:
        load_problems(bad)
    assert str(err.value).startswith(f"{bad}: ") and message in str(err.value)


# ----------------------------------------------------------------------------- codec


def _set(path: tuple[Any, ...], value: Any) -> Any:
    def mutate(m: dict[str, Any], a: dict[str, np.ndarray]) -> None:
        node = m
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return mutate


def _array(key: str, fn: Any) -> Any:
    def mutate(m: dict[str, Any], a: dict[str, np.ndarray]) -> None:
        a[key] = fn(a[key])

    return mutate


def _drop(key: str) -> Any:
    return lambda m, a: a.pop(key)


WAYPOINT_CASES = {
    "unknown type tag": (_set(("type",), "pickle"), "type: unknown problem type 'pickle'"),
    "wrong version": (_set(("version",), 7), "version: unsupported version 7"),
    "unknown field": (_set(("evil",), 1), "unknown field(s) evil"),
    "missing field": (lambda m, a: m.pop("delta"), "missing field(s) delta"),
    "unknown constraint type": (
        _set(("constraints", 0, "type"), "bogus"),
        "constraints[0].type: unknown constraint type 'bogus'",
    ),
    "wrong constraint field": (
        _set(("constraints", 0, "fields", "evil"), 1),
        "constraints[0].fields: unknown field(s) evil",
    ),
    "wrong constraint field type": (
        _set(("constraints", 0, "fields", "keypoint_name"), 5),
        "constraints[0].fields.keypoint_name: expected a string, got 5",
    ),
    "missing array": (_drop("q0"), "q0: array 'q0' is missing"),
    "unreferenced array": (lambda m, a: a.update(junk=np.zeros(1)), "unexpected arrays junk"),
    "wrong dtype": (_array("q0", lambda x: x.astype(np.float32)), "q0: dtype <f4"),
    "object dtype": (
        _array("q0", lambda x: np.array([None] * x.size, dtype=object).reshape(x.shape)),
        "q0: object arrays are refused",
    ),
    "wrong shape": (_array("q0", lambda x: x[:, :3].copy()), "q0: shape (2, 3) where (2, 4)"),
    "non-finite": (
        _array("q0", lambda x: np.where(np.eye(*x.shape, dtype=bool), np.nan, x)),
        "q0: holds non-finite numbers",
    ),
    "nan bound": (_array("lower", lambda x: np.full_like(x, np.nan)), "lower: holds NaN"),
    "index outside w": (
        _set(("terms", 0, "maps", 0, "start"), 10**6),
        "terms[0].maps[0].start: 1000000 outside",
    ),
    "term of no constraint": (_set(("terms", 0, "constraint"), 99), "terms[0].constraint: 99"),
    "non-finite scalar": (_set(("delta",), float("inf")), "delta: inf is not finite"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(WAYPOINT_CASES))
def test_waypoint_decoding_rejects(recorded: Recorded, case: str) -> None:
    mutate, message = WAYPOINT_CASES[case]
    manifest, arrays = encode(recorded.instances["waypoint"][0][0])
    assert manifest["constraints"][0]["type"] == "grasp"
    mutate(manifest, arrays)
    with pytest.raises(ProblemCodecError) as err:
        decode(manifest, arrays)
    assert message in str(err.value)


OTHER_CASES = {
    "timing tau_min": ("timing", _set(("tau_min",), -1.0), "need 0 < tau_min <= tau_max"),
    "timing stops dtype": (
        "timing",
        _array("stops.0", lambda x: x.astype(float)),
        "stops[0]: dtype",
    ),
    "timing le row": ("timing", _array("le", lambda x: x + 50), "le[0] names waypoint"),
    "timing agents": ("timing", _set(("v0",), []), "v0: 0 entries where 2 belong"),
    "horizon shape": ("horizon", _array("ref_vel", lambda x: x[:-1].copy()), "ref_vel: shape"),
    "horizon nan limit": ("horizon", _array("v_max", lambda x: x * np.nan), "v_max: holds NaN"),
    "horizon dt": ("horizon", _set(("dt",), float("nan")), "dt: nan is not finite"),
    "horizon huge dt": ("horizon", _set(("dt",), 1e308), "dt: 1e+308 outside (0, 10]"),
    "horizon zero dt": ("horizon", _set(("dt",), 0.0), "dt: 0.0 outside (0, 10]"),
    "horizon weight": ("horizon", _set(("w_acc",), -1.0), "w_acc: -1.0 outside [0, 1e+12]"),
    "horizon as timing": ("horizon", _set(("type",), "timing"), "missing field(s)"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(OTHER_CASES))
def test_timing_and_horizon_decoding_rejects(recorded: Recorded, case: str) -> None:
    slot, mutate, message = OTHER_CASES[case]
    manifest, arrays = encode(recorded.instances[slot][0][0])
    mutate(manifest, arrays)
    with pytest.raises(ProblemCodecError) as err:
        decode(manifest, arrays)
    assert message in str(err.value)


def test_encode_refuses_what_it_cannot_record() -> None:
    with pytest.raises(ProblemCodecError, match="cannot encode a dict"):
        encode({"q0": np.zeros(3)})
