"""goc bag-samples: copies the shipped samples, keeps what is there, refuses a bad DIR by name."""

from __future__ import annotations

from pathlib import Path

import pytest
from goc_bag.samples import SAMPLES, bag_samples_command, sample, samples_dir

from goc_framework.errors import ConfigError


def test_copies_every_sample_and_keeps_what_is_there(tmp_path: Path) -> None:
    out = tmp_path / "s"
    assert bag_samples_command([str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(SAMPLES)
    first = out / "block_stacking.mcap"
    assert first.read_bytes() == (samples_dir() / "block_stacking.mcap").read_bytes()
    first.write_bytes(b"mine")
    assert bag_samples_command([str(out)]) == 0
    assert first.read_bytes() == b"mine", "an existing file is never overwritten"


@pytest.mark.parametrize(
    ("target", "message"),
    [
        ("/dev/null", r"/dev/null exists and is not a directory"),
        ("/dev/null/x", r"cannot write into /dev/null/x: Not a directory"),
    ],
)
def test_a_bad_dir_is_named(target: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        bag_samples_command([target])


@pytest.mark.parametrize("name", ["nope.mcap", "../conf", "real_robot/../../x", ""])
def test_an_unknown_sample_lists_the_choices(name: str) -> None:
    with pytest.raises(ConfigError, match=r"ships no sample .*; valid: "):
        sample(name)
