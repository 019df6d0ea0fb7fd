"""Feedback where a user waits or errs (issue 27).

- numbers that make an episode endless: a world's ``control_dt`` outside [1 us, 10 s], and
  ``max_time / env.control_dt`` above :data:`~goc_framework.experiments.run.MAX_STEPS`;
- progress where stderr is not a terminal: a plain line every 10 s of wall time (an
  injected clock here, no wall-clock assertions);
- a plugin that is not installed: one ``error:`` line naming the group, the name, the
  installed choices and, for one of this project's plugins, the distribution to install;
- a faster start: ``goc run`` imports only the plugins its config composes (lazy nodes).
"""

from __future__ import annotations

import logging
import os
import pickle
import subprocess
import sys
from importlib.metadata import PackageNotFoundError
from pathlib import Path

import pytest
from hydra.errors import MissingConfigException
from omegaconf import OmegaConf

from goc_framework import registry
from goc_framework.cli.bad_input import missing_option_message
from goc_framework.errors import ConfigError, PluginError
from goc_framework.experiments import progress
from goc_framework.experiments.run import MAX_STEPS, check_settings

GOC = [sys.executable, "-m", "goc_framework.cli"]


def goc(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    return subprocess.run(
        [*GOC, *args], cwd=cwd, capture_output=True, text=True, env=env, timeout=300
    )


# ------------------------------------------------------------------ endless or absurd numbers
@pytest.mark.parametrize("dt", [1e-308, 1e-7, 10.5, 1e6])
def test_the_kinematic_world_refuses_a_control_dt_out_of_range(dt: float) -> None:
    with pytest.raises(
        ConfigError, match=r"^env\.control_dt must be a finite number in \[1e-06, 10\]"
    ):
        registry.create("env", "kinematic", config_key="env", control_dt=dt)


@pytest.mark.parametrize("dt", [1e-6, 0.05, 10])
def test_the_kinematic_world_takes_a_control_dt_in_range(dt: float) -> None:
    assert registry.create("env", "kinematic", config_key="env", control_dt=dt).control_dt == dt


def test_zero_keeps_its_message() -> None:
    with pytest.raises(ConfigError, match=r"^env\.control_dt must be a finite number > 0, got 0$"):
        registry.create("env", "kinematic", config_key="env", control_dt=0)


def test_the_maniskill_control_period_is_checked() -> None:
    world = pytest.importorskip("goc_maniskill.world")
    assert world.control_period(20) == 0.05
    with pytest.raises(ConfigError, match=r"control_freq 1e\+308 Hz\) must be .* \[1e-06, 10\]"):
        world.control_period(1e308)
    with pytest.raises(ConfigError, match=r"must be a finite number > 0, got 0"):
        world.control_period(0)


@pytest.mark.parametrize(
    ("max_time", "dt", "shown"),
    [(60, 1e-5, "60 / 1e-05 = 6e+06"), (60.0, 1e-308, "= inf"), (1e6, 0.05, "= 2e+07")],
)
def test_check_settings_caps_the_steps_of_an_episode(max_time, dt, shown) -> None:
    cfg = OmegaConf.create({"max_time": max_time, "env": {"name": "ros2", "control_dt": dt}})
    with pytest.raises(ConfigError) as info:
        check_settings(cfg)
    message = str(info.value)
    assert message.startswith(
        f"max_time / env.control_dt (the steps an episode may take) must be <= {MAX_STEPS}"
    )
    assert shown in message


@pytest.mark.parametrize(
    "env",
    [
        {"name": "kinematic", "control_dt": 0.05},  # 1200 steps
        {"name": "kinematic", "control_dt": "abc"},  # the world's to refuse
        {"name": "kinematic", "control_dt": 0},
        {"name": "maniskill"},  # no control_dt in the config
    ],
)
def test_check_settings_leaves_other_worlds_and_values_alone(env) -> None:
    check_settings(OmegaConf.create({"max_time": 60, "env": env}))


def test_a_control_dt_of_1e_308_is_refused_by_goc_run(tmp_path: Path) -> None:
    res = goc("run", "env.control_dt=1e-308", f"hydra.run.dir={tmp_path / 'r'}", cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert (
        res.stderr.startswith("error: max_time / env.control_dt") and "Traceback" not in res.stderr
    )
    assert str(MAX_STEPS) in res.stderr


# ------------------------------------------------------------------------------- progress
class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_progress_lines_follow_the_injected_clock(caplog: pytest.LogCaptureFixture) -> None:
    clock = FakeClock()
    caplog.set_level(logging.INFO, logger="goc.progress")
    with progress.episode_bar(progress.LINES, "block_stacking seed=0", 60.0, clock=clock) as hook:
        assert hook is not None
        assert [r.getMessage() for r in caplog.records] == [
            "block_stacking seed=0: started (max_time 60 s; progress every 10 s)"
        ]
        caplog.clear()
        clock.now += 9.9
        hook(5.0, 100)
        assert caplog.records == []  # not yet a period
        clock.now += 0.1
        hook(12.3, 246)
        assert [r.getMessage() for r in caplog.records] == [
            "block_stacking seed=0: t=12.3 s of 60 s, 246 cycles"
        ]
        caplog.clear()
        clock.now += 5
        hook(14.0, 280)
        assert caplog.records == []  # the period counts from the last line
        clock.now += 5
        hook(16.0, 320)
        assert [r.getMessage() for r in caplog.records] == [
            "block_stacking seed=0: t=16.0 s of 60 s, 320 cycles"
        ]


@pytest.mark.parametrize(
    ("setting", "tty", "multirun", "mode"),
    [
        (None, True, False, True),  # a terminal: the bar
        (None, False, False, progress.LINES),  # a log or a pipe: lines
        (None, False, True, progress.LINES),  # a sweep's job in a log too
        (None, True, True, False),  # the sweep's bar shows
        (True, False, False, True),
        (False, False, False, False),
        (False, True, False, False),
    ],
)
def test_episode_mode(setting, tty, multirun, mode, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys.stderr, "isatty", lambda: tty)
    assert progress.episode_mode(setting, multirun) == mode


def test_a_disabled_episode_bar_has_no_hook() -> None:
    with progress.episode_bar(False, "x", 1.0) as hook:
        assert hook is None


# ------------------------------------------------------------------- a plugin not installed
@pytest.mark.parametrize(
    ("override", "listed", "hint"),
    [
        ("viz=nope", "installed: none, rerun", "(no such plugin or config)"),
        ("env=nope", "installed: kinematic", "(no such plugin or config)"),
        ("perception=nope", "installed: degraded, ground_truth", "(no such plugin or config)"),
        (
            "solver/waypoint=auglag",  # the example plugin, never installed here
            "installed: ipopt, slsqp, sqp",
            "provided by the goc-example-plugin distribution, which is not installed: "
            "pip install -c constraints.txt -e examples/third_party_plugin",
        ),
    ],
)
def test_goc_run_names_a_missing_plugin_in_one_line(
    override: str, listed: str, hint: str, tmp_path: Path
) -> None:
    res = goc("run", override, f"hydra.run.dir={tmp_path / 'r'}", cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and "search path" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    group, name = override.split("=")
    assert f"{group}='{name}': Could not find '{group}/{name}'" in lines[0]
    assert listed in lines[0] and hint in lines[0]
    assert not (tmp_path / "r").exists()


def _missing(path: str, options: list[str]) -> MissingConfigException:
    group = path.rpartition("/")[0]
    listing = "\n".join(f"\t{o}" for o in options)
    text = (
        f"In 'config': Could not find '{path}'\n\nAvailable options in '{group}':\n{listing}\n"
        "Config search path:\n\tprovider=hydra, path=pkg://hydra.conf"
    )
    return MissingConfigException(text, missing_cfg_file=path, options=options)


@pytest.mark.parametrize(
    ("path", "options", "dist", "folder"),
    [
        ("env/maniskill", ["kinematic"], "goc-maniskill", "plugins/goc_maniskill"),
        ("viz/rerun", ["none"], "goc-rerun", "plugins/goc_rerun"),
        ("env/replay", ["kinematic"], "goc-bag", "plugins/goc_bag"),
        ("perception/replay", ["ground_truth"], "goc-bag", "plugins/goc_bag"),
        ("env/ros2", ["kinematic"], "goc-ros2", "plugins/goc_ros2"),
    ],
)
def test_a_known_plugin_names_its_distribution(
    path, options, dist, folder, monkeypatch: pytest.MonkeyPatch
) -> None:
    def not_here(name: str):
        raise PackageNotFoundError(name)

    monkeypatch.setattr(registry, "distribution", not_here)
    message = missing_option_message(_missing(path, options))
    assert message is not None and "\n" not in message
    group, _, name = path.partition("/")
    assert message.startswith(f"{group}='{name}': Could not find '{path}' (provided by the {dist}")
    assert f"which is not installed: pip install {dist}, or from a checkout " in message
    assert f"pip install -c constraints.txt -e {folder}" in message
    assert message.endswith(f"; installed: {', '.join(options)}")


def test_an_experiment_default_names_its_config() -> None:
    exc = _missing("env/nope", ["kinematic"])
    exc = MissingConfigException(
        str(exc).replace("In 'config'", "In 'experiment/x'"), "env/nope", ["kinematic"]
    )
    message = missing_option_message(exc)
    assert message == (
        "env='nope': Could not find 'env/nope' (in the defaults of 'experiment/x') "
        "(no such plugin or config); installed: kinematic"
    )


def test_other_hydra_errors_are_left_alone() -> None:
    assert missing_option_message(ValueError("x")) is None
    assert missing_option_message(MissingConfigException("Cannot find primary", "nope")) is None


def test_the_registry_names_the_distribution_too(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(PluginError, match=r"'auglag', provided by the goc-example-plugin"):
        registry.load("waypoint", "auglag")
    with pytest.raises(PluginError, match=r"^unknown waypoint plugin 'nope'; installed: "):
        registry.load("waypoint", "nope")


# ------------------------------------------------------------------------- a faster start
def test_lazy_plugin_nodes_pickle_and_match_the_eager_ones() -> None:
    from hydra.core.config_store import ConfigNode

    from goc_framework.cli.hydra_configs import PluginNode, plugin_defaults

    node = PluginNode("env", "env", "kinematic")
    copy = pickle.loads(pickle.dumps(node))  # Hydra's launchers pickle the store
    eager = {"name": "kinematic", **plugin_defaults(registry.load("env", "kinematic"))}
    assert OmegaConf.to_container(copy.node) == eager
    assert isinstance(copy, ConfigNode) and copy.name == "kinematic.yaml"
    broken = PluginNode("viz", "viz", "nope")
    assert OmegaConf.to_container(broken.node) == {"name": "nope"}  # the registry refuses it later


def test_lazy_registration_imports_only_the_composed_plugins(tmp_path: Path) -> None:
    code = """
import sys
from hydra import compose, initialize_config_dir
from goc_framework.cli import CONF_DIR
from goc_framework.cli.hydra_configs import register_plugin_configs
assert register_plugin_configs([CONF_DIR], lazy=True) == []
with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
    cfg = compose("config", overrides=["solver/waypoint=slsqp"])
assert cfg.solver.waypoint.name == "slsqp" and "max_iter" in cfg.solver.waypoint, cfg
assert cfg.env.control_dt == 0.05, cfg.env
heavy = [m for m in ("goc_maniskill.world", "goc_rerun.recorder", "torch") if m in sys.modules]
print("imported:", heavy)
"""
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "imported: []"
