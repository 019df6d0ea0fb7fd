"""Text from a run's files is safe where the report puts it (issue 27): matplotlib draws it
literally (no mathtext, no LaTeX), output file names stay within 255 bytes, ``report.csv``
cells are not spreadsheet formulas, and commands in ``report.html`` are shell-quoted."""

from __future__ import annotations

import csv
import html
import json
import re
import shlex
from pathlib import Path
from typing import Any

import pytest

from goc_framework.cli import main
from goc_framework.experiments import graph_figure, plots
from goc_framework.experiments.plots import NAME_MAX, file_name
from goc_framework.experiments.report import FIELDS, csv_cell, report, write_csv
from goc_framework.experiments.report_html import FILE_NAME, command

MATH = r"place_$\undefinedmacro{x}^$"
"""A valid node id that matplotlib's mathtext cannot parse (``savefig`` raises on it)."""
TASK = r"stack_$\alpha^$"
"""A task name that is mathtext too."""


def graph(node: str = MATH, task: str = TASK) -> dict[str, Any]:
    return {
        "task": task,
        "agents": ["$a$gent_0", "agent_1"],
        "subtasks": ["sub_$x"],
        "nodes": [
            {"id": "grasp", "actors": [{"kind": "subtask", "name": "sub_$x"}], "gripper": True},
            {"id": node, "actors": [{"kind": "agent", "name": "agent_1"}], "gripper": False},
        ],
        "edges": [{"source": "grasp", "target": node, "hold": True}],
        "final": {"t": 1.5, "cycle": 2, "assign": [0], "remaining": [node]},
    }


def write_run(run_dir: Path, task: str = TASK, node: str = MATH, **extra: Any) -> None:
    """A run that ran to its end: ``metrics.json``, ``graph.json`` and three cycles."""
    run_dir.mkdir(parents=True)
    metrics = {
        "task": task,
        "success": True,
        "max_cycle_s": 0.01,
        "avg_cycle_s": 0.004,
        "total_path_length_m": 2.0,
        "makespan_s": 1.5,
        "config": {"planner": "goc_$mpc$", "disturbance": "$push$", "env": "kinematic"},
        **extra,
    }
    (run_dir / "metrics.json").write_text(json.dumps(metrics))
    (run_dir / "graph.json").write_text(json.dumps(graph(node, task)))
    with (run_dir / "cycles.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["t", "cycle", "assignment", "remaining", "total_s"])
        for i, remaining in enumerate([f"grasp {node}", node, node]):
            writer.writerow([0.5 * i, i, "0", remaining, 0.002 + 0.001 * i])


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """Every figure the report and ``goc graph`` save, kept (with its texts) for the test."""
    saved: list[Any] = []
    for module in (plots, graph_figure):
        original = module._save

        def keep(fig: Any, out: Path, _original: Any = original) -> Any:
            saved.append(fig)
            return _original(fig, out)

        monkeypatch.setattr(module, "_save", keep)
    return saved


def texts(fig: Any) -> list[Any]:
    from matplotlib.text import Text

    return [t for t in fig.findobj(Text) if t.get_text()]


def test_graph_figure_draws_mathtext_ids_literally(tmp_path: Path, figures: list[Any]) -> None:
    out = graph_figure.draw_graph(graph(), graph()["final"], tmp_path / "g.png")
    assert out.stat().st_size > 0
    (fig,) = figures
    drawn = texts(fig)
    assert MATH in [t.get_text() for t in drawn]  # the node's label, as given
    assert "$a$gent_0" in [t.get_text() for t in drawn]  # the legend
    assert any(t.get_text().startswith(TASK + ":") for t in drawn)  # the title
    assert all(not t.get_parse_math() and not t.get_usetex() for t in drawn)


def test_goc_graph_draws_a_run_with_a_mathtext_node(tmp_path: Path, figures: list[Any]) -> None:
    write_run(tmp_path / "run")
    assert main(["graph", str(tmp_path / "run")]) == 0
    assert (tmp_path / "run" / "graph.png").stat().st_size > 0
    assert MATH in [t.get_text() for t in texts(figures[0])]


def test_report_plots_draw_names_literally(tmp_path: Path, figures: list[Any]) -> None:
    write_run(tmp_path / "other")
    write_run(tmp_path / "run_$0$", task="multi_stacking_2x2")  # the first condition's run
    text = report(tmp_path)
    names = {"cycle_times.png", "path_lengths.png", "scalability.png", "graph_run_$0$.png"}
    assert names <= {p.name for p in tmp_path.iterdir()}
    assert all((tmp_path / n).stat().st_size > 0 for n in names)
    assert "graph_run_$0$" in text
    assert len(figures) == 4
    drawn = [t for fig in figures for t in texts(fig)]
    contents = [t.get_text() for t in drawn]
    assert MATH in contents  # the representative run's graph
    assert any(c.startswith(TASK + "\ngoc_$mpc$\n$push$") for c in contents)  # tick labels
    assert "Success rate (goc_$mpc$, $push$)" in contents  # the scalability grid's titles
    assert all(not t.get_parse_math() and not t.get_usetex() for t in drawn)


def test_long_run_names_give_bounded_file_names(tmp_path: Path) -> None:
    run_dir = tmp_path / ("a" * 200) / ("b" * 99)  # 300 characters joined by "_"
    write_run(run_dir)
    report(tmp_path)
    written = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert all(len(part.encode()) <= NAME_MAX for p in written for part in p.parts)
    (png,) = tmp_path.glob("graph_*.png")
    assert len(png.name.encode()) <= NAME_MAX and png.name.startswith("graph_aaaa")
    assert png.stat().st_size > 0


def test_file_name_shortens_deterministically() -> None:
    assert file_name("graph_run", ".png") == "graph_run.png"
    long = "graph_" + "é" * 200  # 406 bytes
    name = file_name(long, ".png")
    assert len(name.encode()) <= NAME_MAX and name == file_name(long, ".png")
    assert name.startswith("graph_éé") and name.endswith(".png")
    assert re.fullmatch(r"graph_é+-[0-9a-f]{16}\.png", name)
    assert file_name(long + "x", ".png") != name  # another stem, another name


def test_csv_cells_are_not_formulas(tmp_path: Path) -> None:
    write_run(tmp_path / "run", task='=HYPERLINK("x")')
    report(tmp_path)
    with (tmp_path / "report.csv").open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert [r["task"] for r in rows] == ['\'=HYPERLINK("x")']
    assert rows[0]["planner"] == "goc_$mpc$" and rows[0]["max_time_mean"] == "0.01"

    out = tmp_path / "rows.csv"
    cells = ["-0.5", "+1e-3", "@SUM(A1)", "-1+2", "+cmd", "\tx", "\rx", "-inf", "- 1", "a=b"]
    write_csv(out, [{"task": c, "max_time_mean": -0.5, "runs": 3} for c in cells])
    with out.open(newline="", encoding="utf-8") as f:
        back = list(csv.DictReader(f))
    assert list(back[0]) == list(FIELDS)
    assert [r["task"] for r in back] == [
        "-0.5",
        "+1e-3",
        "'@SUM(A1)",
        "'-1+2",
        "'+cmd",
        "'\tx",
        "'\rx",
        "'-inf",
        "'- 1",
        "a=b",
    ]
    assert {r["max_time_mean"] for r in back} == {"-0.5"} and {r["runs"] for r in back} == {"3"}
    assert csv_cell(-0.5) == -0.5 and csv_cell("=1") == "'=1"


def test_html_commands_are_shell_quoted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    write_run(Path("sweep") / "x; touch pwned")
    (Path("sweep") / "x; touch pwned" / "run.rrd").write_bytes(b"")
    report(Path("sweep"))
    page = (Path("sweep") / FILE_NAME).read_text(encoding="utf-8")
    (shown,) = re.findall(r"<code>(goc view [^<]*)</code>", page)
    assert shown == html.escape("goc view 'sweep/x; touch pwned'", quote=True)
    assert shlex.split(html.unescape(shown)) == ["goc", "view", "sweep/x; touch pwned"]
    assert not (tmp_path / "pwned").exists()


def test_command_quotes_each_argument() -> None:
    assert command("goc", "view", "x; touch pwned") == "goc view 'x; touch pwned'"
    assert command("goc", "view", Path("plain/dir")) == "goc view plain/dir"
    odd = 'it\'s $(rm -rf ~) `x` "y"'
    assert shlex.split(command("goc", "view", odd)) == ["goc", "view", odd]
