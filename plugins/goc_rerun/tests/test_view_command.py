"""``goc view``: the recording of a run directory, the command without a display, errors."""

from __future__ import annotations

from pathlib import Path

import pytest
from goc_rerun.command import has_display, recording, view_command, web_command

from goc_framework.errors import GocError


def test_errors_name_the_directory_and_how_to_record(tmp_path: Path) -> None:
    with pytest.raises(GocError, match="no such run directory"):
        recording(tmp_path / "nope")
    with pytest.raises(GocError, match=r"has no run\.rrd \(record one: goc run viz=rerun"):
        recording(tmp_path)


def test_without_a_display_it_prints_the_command(tmp_path: Path, monkeypatch, capsys) -> None:
    (tmp_path / "run.rrd").write_bytes(b"")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert not has_display() and has_display({"DISPLAY": ":0"})
    assert view_command([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert f"rerun {tmp_path / 'run.rrd'}" in out and "--web" in out


def test_web_serves_on_loopback_only() -> None:
    cmd = web_command(Path("/r/run.rrd"), "rerun", 9100, 9900)
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1" and "--serve-web" in cmd
    assert cmd[cmd.index("--web-viewer-port") + 1] == "9100" and cmd[-1] == "/r/run.rrd"
