"""The public plugin API and the 0.1.0 import paths that still work through 0.2.x.

The oracle for the old paths is ``tests/data/api_0_1_0_names.json``: every public top-level
name of every module of the 0.1.0 release, read from its source (not from this code).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from importlib.metadata import PathDistribution
from pathlib import Path

import pytest

import goc_framework
from goc_framework import api, deprecated, registry
from goc_framework.errors import PluginError

ROOT = Path(__file__).resolve().parents[1]
OLD = json.loads((ROOT / "tests" / "data" / "api_0_1_0_names.json").read_text())
UNCHANGED = {"goc_framework", "goc_framework.cli", "goc_framework.errors", "goc_framework.registry"}
"""0.1.0 modules still at their path: no warning."""

PROBE = textwrap.dedent(
    """
    import importlib, json, sys, warnings
    out = {}
    for mod, names in json.loads(sys.argv[1]).items():
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            module = importlib.import_module(mod)
            missing = [n for n in names if not hasattr(module, n)]
        out[mod] = {
            "warnings": [str(w.message) for w in caught if w.category is DeprecationWarning],
            "files": [w.filename for w in caught],
            "missing": missing,
        }
    print(json.dumps(out))
    """
)


def probe(modules: dict[str, list[str]], tmp_path: Path) -> dict[str, dict]:
    script = tmp_path / "probe.py"
    script.write_text(PROBE)
    res = subprocess.run(
        [sys.executable, str(script), json.dumps(modules)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def test_every_api_name_is_importable_and_listed() -> None:
    assert len(set(api.__all__)) == len(api.__all__)
    for name in api.__all__:
        assert getattr(api, name) is not None, name
    public = {n for n in vars(api) if not n.startswith("_") and n != "annotations"}
    assert public == set(api.__all__), "a name in the API module that __all__ does not list"


def test_api_version_is_this_release() -> None:
    assert goc_framework.__version__.startswith(api.API_VERSION + ".")


def test_every_0_1_0_path_still_imports_with_one_warning(tmp_path: Path) -> None:
    modules = OLD["modules"]
    assert set(modules) - UNCHANGED == set(deprecated.MOVED) | {"goc_framework.perception"}
    moved = {m: n for m, n in modules.items() if m != "goc_framework.perception"}
    result = probe(moved, tmp_path)
    for mod, got in result.items():
        assert got["missing"] == [], f"{mod}: {got['missing']} no longer resolve"
        if mod in UNCHANGED:
            assert got["warnings"] == [], mod
            continue
        if mod in deprecated.PACKAGES and not modules[mod]:
            assert got["warnings"] == [], "a package alias warns at its first name"
            continue
        assert len(got["warnings"]) == 1, (mod, got["warnings"])
        text = got["warnings"][0]
        assert text.startswith(f"{mod} moved in goc-framework 0.2.0"), text
        assert all(new in text for new in deprecated.MOVED[mod]), text
        assert f"goes in {deprecated.REMOVED_IN}" in text
        assert got["files"] == [str(tmp_path / "probe.py")], "the warning names the importer"


def test_the_slots_alias_points_at_the_api(tmp_path: Path) -> None:
    got = probe({"goc_framework.slots": ["WaypointSolver"]}, tmp_path)["goc_framework.slots"]
    assert "goc_framework.api" in got["warnings"][0]
    from goc_framework.slots import WaypointSolver  # type: ignore[import-not-found]

    assert WaypointSolver is api.WaypointSolver


def test_perception_names_of_0_1_0_warn_once_each(tmp_path: Path) -> None:
    script = tmp_path / "perc.py"
    script.write_text(
        "import warnings\n"
        "warnings.simplefilter('always')\n"
        "from goc_framework.perception import Perception, GroundTruth, Degraded\n"
        "from goc_framework.api import Perception as P\n"
        "assert Perception is P\n"
    )
    res = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if "DeprecationWarning" in ln]
    assert len(lines) == 3, res.stderr
    assert all(ln.startswith(f"{script}:3: DeprecationWarning") for ln in lines), res.stderr
    assert set(OLD["modules"]["goc_framework.perception"]) == set(deprecated.PERCEPTION_0_1)


def test_a_name_that_did_not_survive_is_named_in_the_changelog() -> None:
    changelog = (ROOT / "CHANGELOG.md").read_text()
    for mod, names in OLD["not_kept"].items():
        for name in names:
            if name in ("log", "logger"):
                continue  # module loggers: logging.getLogger(name) still gives them
            assert f"`{mod}.{name}`" in changelog, f"{mod}.{name} gone without a word"


def test_an_unknown_name_on_an_alias_says_where_to_look() -> None:
    with pytest.warns(DeprecationWarning):
        import goc_framework.geometry as old  # type: ignore[import-not-found]
    with pytest.raises(AttributeError, match=r"goc_framework\.model\.geometry.*CHANGELOG"):
        old.no_such_name  # noqa: B018


def _dist(tmp_path: Path, requires: list[str], name: str = "goc-third") -> PathDistribution:
    info = tmp_path / f"{name.replace('-', '_')}-1.0.dist-info"
    info.mkdir()
    lines = ["Metadata-Version: 2.1", f"Name: {name}", "Version: 1.0"]
    lines += [f"Requires-Dist: {r}" for r in requires]
    (info / "METADATA").write_text("\n".join(lines) + "\n")
    return PathDistribution(info)


@pytest.mark.parametrize(
    ("requires", "verdict"),
    [
        ([], None),
        (["goc-framework"], None),
        (["goc-framework>=0.2,<0.3"], None),
        (["goc_framework>=0.2"], None),
        (["goc-framework<0.2"], "requires goc-framework<0.2; this is goc-framework 0.2.0"),
        (["goc-framework>=0.3"], "requires goc-framework>=0.3; this is goc-framework 0.2.0"),
        (["goc-framework<0.2; extra == 'old'"], None),
        (["numpy<1", "goc-framework==0.1.*"], "requires goc-framework==0.1.*"),
    ],
)
def test_incompatibility(tmp_path: Path, requires: list[str], verdict: str | None) -> None:
    got = registry.incompatibility(_dist(tmp_path, requires), version="0.2.0")
    if verdict is None:
        assert got is None
    else:
        assert got is not None and got.startswith("goc-third 1.0 ") and verdict in got


def test_an_incompatible_plugin_is_refused_before_its_import(tmp_path: Path) -> None:
    from importlib.metadata import EntryPoint

    ep = EntryPoint("x", "no_such_module_anywhere:Thing", "goc_framework.waypoint_solvers")
    ep = ep._for(_dist(tmp_path, ["goc-framework<0.1"]))  # type: ignore[attr-defined]
    with pytest.raises(PluginError, match=r"another framework release: goc-third 1\.0 requires"):
        registry.load_entry_point(ep)
