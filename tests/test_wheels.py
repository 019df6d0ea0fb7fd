"""Wheels of the framework and its plugins, installed into a clean venv, run from anywhere.

Builds a wheel (``pip wheel --no-deps``, not editable) of the core, of every
``plugins/<name>`` and of ``examples/third_party_plugin`` from a copy of the sources, checks
that every YAML file and the Hydra search-path plugin are inside, installs the wheels into
a fresh venv outside the repository (no system site-packages; dependencies from the package
index with ``-c constraints.txt``) and runs ``goc`` from an empty directory.

goc-maniskill's wheel is built and checked but not installed: mani-skill, SAPIEN and torch
take minutes to install and its worlds need a Vulkan driver; ``plugins/goc_maniskill/tests``
covers it in the development venv.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
CONSTRAINTS = ROOT / "constraints.txt"
PLUGINS = sorted(p.name for p in (ROOT / "plugins").iterdir() if (p / "pyproject.toml").is_file())
NOT_INSTALLED = {"goc_maniskill"}
"""Plugins whose wheel is built and checked but not installed (see the module docstring)."""
EXAMPLE = "examples/third_party_plugin"
IGNORE = shutil.ignore_patterns(
    ".venv",
    ".git",
    "outputs",
    "multirun",
    "build",
    "dist",
    "*.egg-info",
    "__pycache__",
    ".pytest_cache",
    ".ruff_cache",
    "*.mp4",
)
"""Left out of the source copy: a stale ``build/`` or egg-info must not leak into a wheel."""
TAIL = 4000
SHIPPED = ("conf", "tasks")
"""Top-level folders of the repository that the core's wheel carries inside its package."""


def _tail(text: str) -> str:
    return text if len(text) <= TAIL else "..." + text[-TAIL:]


def run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float) -> str:
    """Run ``cmd``; on failure, fail the test with its exit status and output tails."""
    try:
        res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"timed out after {timeout} s: {' '.join(cmd)}\n{_tail(str(exc.stderr))}")
    if res.returncode != 0:
        pytest.fail(
            f"exit {res.returncode}: {' '.join(cmd)}\n(cwd {cwd})\n"
            f"--- stdout tail ---\n{_tail(res.stdout)}\n--- stderr tail ---\n{_tail(res.stderr)}"
        )
    return res.stdout


def clean_env(venv: Path | None = None) -> dict[str, str]:
    """The environment without the development venv (and with ``venv`` first on PATH)."""
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in {"VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP"}
    }
    dev_bin = str(Path(sys.executable).parent)
    path = [p for p in env.get("PATH", "").split(os.pathsep) if p and p != dev_bin]
    if venv is not None:
        path.insert(0, str(venv / "bin"))
        env["VIRTUAL_ENV"] = str(venv)
    env["PATH"] = os.pathsep.join(path)
    env["PYTHONNOUSERSITE"] = "1"
    env["HYDRA_FULL_ERROR"] = "0"
    return env


@dataclass
class Installed:
    """The fresh venv holding the wheels."""

    venv: Path
    wheels: dict[str, Path]
    """Distribution name (``goc_bag``) -> its wheel."""
    env: dict[str, str]

    def goc(self, *args: str, cwd: Path, check: bool = True) -> subprocess.CompletedProcess:
        """Run the venv's ``goc`` script in ``cwd`` (failing the test on exit != 0 if check)."""
        cmd = [str(self.venv / "bin" / "goc"), *args]
        res = subprocess.run(
            cmd, cwd=cwd, env=self.env, capture_output=True, text=True, timeout=600
        )
        if check and res.returncode != 0:
            pytest.fail(
                f"exit {res.returncode}: goc {' '.join(args)}\n(cwd {cwd})\n"
                f"--- stdout tail ---\n{_tail(res.stdout)}\n"
                f"--- stderr tail ---\n{_tail(res.stderr)}"
            )
        return res

    def pip(self, *args: str, cwd: Path) -> str:
        """Run the venv's pip."""
        return run([str(self.venv / "bin" / "python"), "-m", "pip", *args], cwd, self.env, 900)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    base = tmp_path_factory.mktemp("wheels")
    src, dist, venv = base / "src", base / "dist", base / "venv"
    shutil.copytree(ROOT, src, ignore=IGNORE)
    projects = [".", *(f"plugins/{name}" for name in PLUGINS), EXAMPLE]
    env = clean_env()
    run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), *projects],
        src,
        env,
        900,
    )
    wheels = {w.name.split("-")[0]: w for w in dist.glob("*.whl")}
    expected = {"goc_framework", "goc_example_plugin", *PLUGINS}
    assert set(wheels) == expected, f"wheels built: {sorted(wheels)}, expected {sorted(expected)}"
    run([sys.executable, "-m", "venv", str(venv)], base, env, 300)
    inst = Installed(venv, wheels, clean_env(venv))
    chosen = [str(w) for name, w in sorted(wheels.items()) if name not in NOT_INSTALLED]
    inst.pip("install", "-q", "-c", str(CONSTRAINTS), *chosen, cwd=base)
    return inst


def test_wheels_hold_every_yaml_file(installed: Installed) -> None:
    sources = {
        "goc_framework": ROOT / "goc_framework",
        "goc_example_plugin": ROOT / EXAMPLE / "src" / "goc_example_plugin",
        **{name: ROOT / "plugins" / name / "src" / name for name in PLUGINS},
    }
    for name, pkg in sources.items():
        members = set(zipfile.ZipFile(installed.wheels[name]).namelist())
        yaml_files = {f"{name}/{p.relative_to(pkg).as_posix()}" for p in pkg.rglob("*.yaml")}
        missing = sorted(yaml_files - members)
        assert not missing, f"{installed.wheels[name].name} lacks {missing}"
    core = set(zipfile.ZipFile(installed.wheels["goc_framework"]).namelist())
    assert "hydra_plugins/goc_framework/searchpath.py" in core
    for folder in SHIPPED:  # top-level conf/ and tasks/, inside the package in the wheel
        shipped = {
            f"goc_framework/{folder}/{p.relative_to(ROOT / folder).as_posix()}"
            for p in (ROOT / folder).rglob("*.yaml")
        }
        assert shipped and not shipped - core, f"the wheel lacks {sorted(shipped - core)}"


def test_every_wheel_is_typed(installed: Installed) -> None:
    for name, wheel in installed.wheels.items():
        assert f"{name}/py.typed" in zipfile.ZipFile(wheel).namelist(), (
            f"{wheel.name} lacks py.typed"
        )


def test_installed_from_the_wheels_not_the_checkout(installed: Installed, tmp_path: Path) -> None:
    out = run(
        [
            str(installed.venv / "bin" / "python"),
            "-c",
            "import goc_framework, goc_bag; print(goc_framework.__file__, goc_bag.__file__)",
        ],
        tmp_path,
        installed.env,
        120,
    )
    for path in out.split():
        assert Path(path).is_relative_to(installed.venv), f"imported from {path}, not the venv"


def test_goc_plugins_lists_the_installed_plugins(installed: Installed, tmp_path: Path) -> None:
    table = json.loads(installed.goc("plugins", "--json", cwd=tmp_path).stdout)

    def names(group: str) -> dict[str, str]:
        return {r["name"]: r["distribution"] for r in table[group] if r["loads"]}

    broken = [
        (g, r["name"], r["error"]) for g, rows in table.items() for r in rows if not r["loads"]
    ]
    assert not broken, f"plugins that fail to load in a clean venv: {broken}"
    envs = names("goc_framework.envs")
    assert envs.items() >= {("kinematic", "goc-kinematic"), ("replay", "goc-bag")}, envs
    assert "maniskill" not in envs, "goc-maniskill is not installed in this venv"
    planners = names("goc_framework.planners")
    assert planners.items() >= {("goc_mpc", "goc-framework"), ("rekep", "goc-rekep")}, planners
    waypoint = names("goc_framework.waypoint_solvers")
    assert {"sqp", "slsqp"} <= set(waypoint) and waypoint["auglag"] == "goc-example-plugin"
    assert names("goc_framework.timing_solvers")["varpro"] == "goc-solvers"
    assert names("goc_framework.horizon_solvers")["piqp"] == "goc-solvers"
    assert {"builtin", "example"} <= set(names("goc_framework.tasks"))
    assert names("goc_framework.commands")["record"] == "goc-bag"
    help_text = installed.goc("--help", cwd=tmp_path).stdout
    assert "record" in help_text.split("plugin commands")[-1], help_text


def empty_dir(tmp_path: Path) -> Path:
    cwd = tmp_path / "empty"
    cwd.mkdir()
    return cwd


def metrics_of(run_dir: Path) -> dict:
    path = run_dir / "metrics.json"
    assert path.is_file(), (
        f"no {path}; the run dir holds {sorted(p.name for p in run_dir.iterdir())}"
    )
    return json.loads(path.read_text())


def test_builtin_task_from_an_empty_directory(installed: Installed, tmp_path: Path) -> None:
    cwd = empty_dir(tmp_path)
    installed.goc("run", "task=block_stacking", "env=kinematic", "seed=0", cwd=cwd)
    found = sorted(cwd.glob("outputs/runs/*/*/metrics.json"))
    assert len(found) == 1, f"outputs under the cwd: {sorted(p for p in cwd.rglob('*'))}"
    metrics = metrics_of(found[0].parent)
    assert metrics["task"] == "block_stacking" and metrics["success"] is True, metrics["reason"]


def test_task_file_by_path(installed: Installed, tmp_path: Path) -> None:
    cwd = empty_dir(tmp_path)
    task = tmp_path / "mine.yaml"
    builtin = ROOT / "tasks" / "block_stacking.yaml"
    task.write_text(builtin.read_text().replace("name: block_stacking", "name: mine"))
    out = tmp_path / "run"
    installed.goc("run", f"task={task}", "env=kinematic", f"hydra.run.dir={out}", cwd=cwd)
    metrics = metrics_of(out)
    assert metrics["task"] == "mine" and metrics["success"] is True, metrics["reason"]


def test_example_plugin_solver_and_task(installed: Installed, tmp_path: Path) -> None:
    cwd = empty_dir(tmp_path)
    out = tmp_path / "run"
    installed.goc(
        "run", "solver/waypoint=auglag", "task=two_blocks", f"hydra.run.dir={out}", cwd=cwd
    )
    metrics = metrics_of(out)
    assert metrics["task"] == "two_blocks" and metrics["success"] is True, metrics["reason"]
    cfg = (out / ".hydra" / "config.yaml").read_text()
    assert "name: auglag" in cfg and "rho: 50.0" in cfg, "the plugin's own YAML config is used"


def test_record_then_replay(installed: Installed, tmp_path: Path) -> None:
    cwd = empty_dir(tmp_path)
    bag, live, replay = tmp_path / "kin.mcap", tmp_path / "live", tmp_path / "replay"
    installed.goc(
        "record",
        "env=kinematic",
        "task=pick_and_pour",
        "seed=1",
        f"record.path={bag}",
        f"hydra.run.dir={live}",
        cwd=cwd,
    )
    stats = json.loads((live / "record.json").read_text())
    assert stats["path"] == str(bag) and stats["bytes"] == bag.stat().st_size
    installed.goc(
        "run", "perception=replay", f"replay.path={bag}", f"hydra.run.dir={replay}", cwd=cwd
    )
    recorded, replayed = metrics_of(live), metrics_of(replay)
    assert replayed["task"] == "pick_and_pour" and replayed["seed"] == 1  # from the bag
    assert replayed["config"]["env"] == "replay"
    assert recorded["success"] is True and replayed["success"] is True
    assert replayed["cycles"] == recorded["cycles"]


def test_record_without_goc_bag_names_the_distribution(
    installed: Installed, tmp_path: Path
) -> None:
    cwd = empty_dir(tmp_path)
    installed.pip("uninstall", "-q", "-y", "goc-bag", cwd=tmp_path)
    try:
        res = installed.goc("record", "env=kinematic", cwd=cwd, check=False)
        assert res.returncode == 2, (res.stdout, res.stderr)
        assert "provided by the goc-bag distribution" in res.stderr, res.stderr
        assert "Traceback" not in res.stderr
        help_text = installed.goc("--help", cwd=cwd).stdout
        assert "not installed: provided by the goc-bag distribution" in help_text
        res = installed.goc("fly", cwd=cwd, check=False)
        assert res.returncode == 2 and "valid: run," in res.stderr, res.stderr
        installed.goc("run", "env=kinematic", f"hydra.run.dir={tmp_path / 'run'}", cwd=cwd)
    finally:
        installed.pip("install", "-q", "--no-deps", str(installed.wheels["goc_bag"]), cwd=tmp_path)


def test_sample_bags_from_the_wheel(installed: Installed, tmp_path: Path) -> None:
    """goc-bag's wheel carries its sample bags: `goc bag-samples` and table5's defaults."""
    cwd = empty_dir(tmp_path)
    installed.goc("bag-samples", "samples", cwd=cwd)
    copied = {p.relative_to(cwd / "samples").as_posix() for p in (cwd / "samples").rglob("*")}
    assert {"block_stacking.mcap", "real_robot/block_stacking/metadata.yaml"} <= copied
    info = installed.goc("bag-info", "samples/pick_and_pour.mcap", cwd=cwd)
    assert "ready, 139 steps (0 dropped)" in info.stdout
    only = "replay.path=${goc_bag.sample:cloth_folding.mcap}"  # the resolver table5's defaults use
    installed.goc("run", "-m", "+experiment=table5", only, cwd=cwd)
    (found,) = sorted(cwd.glob("outputs/experiments/table5/*/metrics.json"))
    metrics = json.loads(found.read_text())
    assert metrics["task"] == "cloth_folding" and metrics["success"] is True, metrics["reason"]
