"""The worked example of docs/perception.md ("Replaying a real robot's bag") runs as written.

The commands are taken from the page itself, run in order from an empty directory (the first
copies goc-bag's sample bags into it), and their outputs checked for what the page says they
show.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest
from test_cli import goc

ROOT = Path(__file__).resolve().parents[3]
PAGE = ROOT / "docs" / "perception.md"
SECTION = "### Replaying a real robot's bag"


def commands() -> list[list[str]]:
    text = PAGE.read_text()
    start = text.index(SECTION)
    end = text.index("\n### ", start + len(SECTION))
    blocks = re.findall(r"```\n(.*?)\n```", text[start:end], re.S)
    lines = [ln for b in blocks for ln in b.replace("\\\n", " ").splitlines() if ln.strip()]
    return [shlex.split(ln) for ln in lines]


@pytest.mark.slow
def test_the_worked_example_runs_as_written(tmp_path: Path) -> None:
    copy, info, ready, run = commands()
    assert copy[:2] == ["goc", "bag-samples"] and info[0] == ready[0] == run[0] == "goc"
    res = goc(*copy[1:], cwd=tmp_path)
    assert res.returncode == 0 and "4 sample(s) written to samples" in res.stderr, res.stderr
    res = goc(*info[1:], cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    for shown in ("(not read)", "stamps are wall-clock", "105 pairs by header stamp"):
        assert shown in res.stdout
    assert "agents: left, right" in res.stdout and "neither joints left/x.." in res.stdout
    res = goc(*ready[1:], cwd=tmp_path)
    assert res.returncode == 0 and "ready, 105 steps (0 dropped)" in res.stdout, res.stdout
    res = goc(*run[1:], cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    (path,) = (tmp_path / "outputs").rglob("metrics.json")
    metrics = json.loads(path.read_text())
    assert metrics["success"] and metrics["world"]["judged_on"] == "graph"
    assert metrics["backtracks"] == 0 and metrics["planner_status"] == "done"
    skipped = {s["topic"] for s in metrics["world"]["bag_report"]["skipped_topics"]}
    assert skipped == {"/camera/camera/color/metadata", "/camera/camera/extrinsics/depth_to_color"}
