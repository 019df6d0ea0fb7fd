"""The documentation's examples, taken from the pages and run as a new user runs them.

- docs/task-files.md: the example task file, saved as the page says and run with the page's
  ``goc run`` command in the kinematic world, from an empty directory;
- docs/running.md: ``goc run -m +experiment=table5`` from an empty directory replays the
  three sample bags, each under its own task, and ``goc report`` gives each task its row
  (in ``report.md``, ``report.csv`` and ``report.html``);
- docs/running.md: a mix item's key on the command line (``disturbance.items.1.delay``)
  parses and gives the documented error; the bracket form is refused as documented;
- docs/plugins.md: ``goc plugins`` lists the ``goc_framework.configs`` group;
- report.html has report.md's "paper Length" column and "Cycle times" table.
"""

from __future__ import annotations

import csv
import json
import re
import shlex
from pathlib import Path

import pytest
from test_cli import goc

from goc_framework.cli.plugins_report import CONFIGS_GROUP, plugin_table, render
from goc_framework.experiments.report import aggregate, cycle_markdown
from goc_framework.experiments.report_html import cycle_table, write_html

DOCS = Path(__file__).resolve().parents[1] / "docs"
SAMPLE_TASKS = {"block_stacking", "pick_and_pour", "cloth_folding"}
"""The tasks of table5's default bags (goc-bag's samples/<task>.mcap)."""


def task_file_example() -> tuple[str, str, list[str]]:
    """docs/task-files.md's example: the file's name, its text and the ``goc run`` arguments."""
    page = (DOCS / "task-files.md").read_text()
    section = page[page.index("## Example") : page.index("## Top-level keys")]
    text = re.search(r"```yaml\n(.*?)```", section, re.S).group(1)
    command = re.search(r"`(?:\.venv/bin/)?goc (run task=(\S+) [^`]*)`", section)
    return command.group(2), text, shlex.split(command.group(1))


@pytest.mark.slow
def test_task_file_example_runs_as_written(tmp_path: Path) -> None:
    name, text, args = task_file_example()
    assert "[...]" not in text and "env=kinematic" in args
    (tmp_path / name).write_text(text)
    res = goc(*args, "progress=false", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    (metrics_path,) = tmp_path.glob("outputs/runs/*/*/metrics.json")
    metrics = json.loads(metrics_path.read_text())
    assert metrics["task"] == "one_block" and metrics["success"] is True, metrics["reason"]


@pytest.mark.slow
def test_table5_from_an_empty_directory(tmp_path: Path) -> None:
    res = goc("run", "-m", "+experiment=table5", "progress=false", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    sweep = tmp_path / "outputs" / "experiments" / "table5"
    jobs = {p.parent.name: json.loads(p.read_text()) for p in sweep.glob("*/metrics.json")}
    assert set(jobs) == {"0-block_stacking-0", "1-pick_and_pour-0", "2-cloth_folding-0"}
    for job, metrics in jobs.items():
        assert metrics["status"] != "error", (job, metrics.get("reason"))
        assert metrics["config"]["env"] == "replay"
        assert job.split("-")[1] == metrics["task"]
        assert metrics["success"] is True, (job, metrics["reason"])

    res = goc("report", str(sweep), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader((sweep / "report.csv").open()))
    assert {r["task"] for r in rows} == SAMPLE_TASKS
    assert all(r["runs"] == "1" and r["success"] == "1/1" for r in rows)
    text = (sweep / "report.md").read_text()
    table = text[text.index("## Replayed recordings") : text.index("## Cycle times")]
    for task in SAMPLE_TASKS:
        assert re.search(rf"^\| {task} \| 1 \|", table, re.M), table
    page = (sweep / "report.html").read_text()
    assert "<h2>Cycle times</h2>" in page and "<th>paper Length</th>" in page


def running_md_mix_example() -> tuple[list[str], str]:
    """docs/running.md's mix-key example: the ``goc run`` arguments and the error it shows."""
    page = (DOCS / "running.md").read_text()
    found = re.search(r"^\$ goc (run .*disturbance\.items\.1\.\S+.*)\n(error: .*)$", page, re.M)
    assert found, "running.md shows no mix item's key on the command line"
    return shlex.split(found.group(1)), found.group(2)


def test_mix_item_key_as_running_md_gives_it(tmp_path: Path) -> None:
    args, error = running_md_mix_example()
    res = goc(*args, "max_time=1", "progress=false", cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert error in res.stderr
    assert "LexerNoViableAltException" not in res.stderr


def test_mix_item_key_with_brackets_is_refused_as_documented(tmp_path: Path) -> None:
    page = (DOCS / "running.md").read_text()
    assert "`disturbance.items[1].delay=...` stops with a\n`LexerNoViableAltException`" in page
    res = goc("run", "disturbance=mix", "disturbance.items[1].delay=-1", cwd=tmp_path)
    assert res.returncode == 2
    assert "LexerNoViableAltException" in res.stderr


def test_goc_plugins_lists_the_configs_group() -> None:
    table = plugin_table()
    assert CONFIGS_GROUP == "goc_framework.configs" and CONFIGS_GROUP in table
    rows = {r["name"]: r for r in table[CONFIGS_GROUP]}
    assert rows["goc_bag"]["distribution"] == "goc-bag" and rows["goc_bag"]["loads"]
    assert re.search(r"^goc_framework\.configs:\n  goc_bag\s", render(table), re.M)
    page = (DOCS / "plugins.md").read_text()
    assert "| `goc_framework.configs` |" in page and "`goc plugins` lists them all" in page


def _run(task: str, replay: bool, cpu: bool = True) -> dict:
    figures = {
        "max_cycle_s": 0.02,
        "avg_cycle_s": 0.01,
        "total_path_length_m": 3.0,
        "p50_cycle_s": 0.009,
        "p95_cycle_s": 0.015,
        "p99_cycle_s": 0.018,
    }
    if cpu:
        figures |= {f"{k[:-2]}_cpu_s": v / 2 for k, v in figures.items() if "cycle" in k}
    env = "replay" if replay else "kinematic"
    return {"task": task, "success": True, "config": {"env": env}, **figures}


def test_report_html_has_paper_length_and_cycle_times(tmp_path: Path) -> None:
    live = [_run("block_stacking", False), _run("block_stacking", False, cpu=False)]
    replays = [_run("cloth_folding", True)]
    rows, replay_rows = aggregate(live), aggregate(replays, replay=True)
    assert rows[0]["paper_length"]  # block stacking is in the paper's Table I
    runs = [(tmp_path / f"r{i}", m) for i, m in enumerate(live + replays)]
    for run_dir, _ in runs:
        run_dir.mkdir()
    page = write_html(tmp_path, runs, rows, replay_rows, []).read_text()
    assert "<th>paper Length</th>" in page
    assert f"<td>{rows[0]['paper_length']}</td>" in page

    html_table = cycle_table(rows, replay_rows)
    assert html_table in page
    md = cycle_markdown(rows, replay_rows)
    md_rows = [line for line in md.splitlines() if line.startswith("| ")][1:]
    html_rows = re.findall(r"<tr>(.*?)</tr>", html_table)[1:]
    heads = re.findall(r"<th>(.*?)</th>", html_table)
    assert heads == [c.strip() for c in md.splitlines()[5].strip("|").split("|")]
    assert len(md_rows) == len(html_rows) == 2
    for md_row, html_row in zip(md_rows, html_rows, strict=True):
        md_cells = [c.strip() for c in md_row.strip("|").split("|")]
        html_cells = [
            c.replace(" &plusmn; ", " +- ") for c in re.findall(r"<td>(.*?)</td>", html_row)
        ]
        assert html_cells == md_cells
    assert cycle_table([], []) == ""
