"""``goc report`` writes ``report.html``: rendered in headless Chromium, every run's row is on
the page, failed runs first with their reason, figures embedded, links to recordings."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from goc_framework.cli import CONF_DIR
from goc_framework.cli.hydra_configs import register_plugin_configs
from goc_framework.experiments.report import build_report
from goc_framework.experiments.run import run_from_config

CHROMIUM = next((p for p in map(shutil.which, ("chromium", "chromium-browser")) if p), None)
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
"""Headless Chromium on a machine with no network (no background connections)."""


def run(out: Path, *overrides: str) -> None:
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=["task=block_stacking", "env=kinematic", *overrides])
    run_from_config(cfg, out)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    """Two live runs (one with a recording), one run out of time, one job that raised."""
    root = tmp_path_factory.mktemp("sweep")
    register_plugin_configs([CONF_DIR])
    run(root / "0", "seed=0")
    run(root / "1", "seed=1", "viz=rerun")
    run(root / "2", "seed=2", "max_time=0.5")
    (root / "3").mkdir()
    (root / "3" / "metrics.json").write_text(
        json.dumps(
            {
                "task": "block_stacking",
                "seed": 3,
                "success": False,
                "status": "error",
                "reason": "SolverError: <boom> & co",
                "error": "<boom> & co",
                "config": {"planner": "goc_mpc", "env": "kinematic", "disturbance": "none"},
            }
        )
    )
    build_report(root)
    return root


class _Page(HTMLParser):
    """The page's visible text, table rows (cell texts) and image sources."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[list[str]] = []
        self.images: list[str] = []
        self.links: list[str] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "tr":
            self.rows.append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "img":
            self.images.append(dict(attrs).get("src") or "")
        elif tag == "a":
            self.links.append(dict(attrs).get("href") or "")

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None:
            self.rows[-1].append(" ".join("".join(self._cell).split()))
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def test_report_html_is_self_contained_and_lists_every_run(sweep: Path) -> None:
    page = _Page()
    page.feed((sweep / "report.html").read_text())
    runs = [r for r in page.rows if r and r[0] in {"0", "1", "2", "3"}]
    assert [r[0] for r in runs] == ["2", "3", "0", "1"]  # failed first, then by path
    assert runs[0][6] == "failed" and "time limit of 0.5 s reached" in runs[0][7]
    assert runs[1][6] == "error" and runs[1][7] == "SolverError: <boom> & co"  # escaped
    assert [r[6] for r in runs[2:]] == ["success", "success"]
    assert "1/run.rrd" in page.links and "0/run.rrd" not in page.links
    assert "goc view" in runs[3][-1]
    assert page.images and all(src.startswith("data:image/png;base64,") for src in page.images)
    assert any(
        r[:3] == ["block_stacking", "none", "goc_mpc"] and r[3] == "2/4 (1 failed to run)"
        for r in page.rows
    )


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (tools/install-chromium.sh)")
def test_report_html_renders_in_headless_chromium(sweep: Path, tmp_path: Path) -> None:
    url = (sweep / "report.html").as_uri()
    profile = tmp_path / "profile"
    base = [CHROMIUM, *FLAGS, f"--user-data-dir={profile}"]
    dom = subprocess.run(
        [*base, "--dump-dom", url], capture_output=True, text=True, timeout=120, check=True
    ).stdout
    text = " ".join(re.sub(r"<[^>]+>", " ", dom).split())
    for name, status in (("0", "success"), ("1", "success"), ("2", "failed"), ("3", "error")):
        assert re.search(rf"\b{name} block_stacking \d goc_mpc kinematic none {status}\b", text), (
            name
        )
    assert text.index(" 2 block_stacking") < text.index(" 0 block_stacking")
    shot = tmp_path / "report.png"
    subprocess.run(
        [*base, f"--screenshot={shot}", "--window-size=1400,1800", url],
        capture_output=True,
        timeout=120,
        check=True,
    )
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000  # a page, not a blank
