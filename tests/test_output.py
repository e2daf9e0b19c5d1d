"""Outputs are written atomically and nothing is loaded with pickle."""

import re
from pathlib import Path

import pytest

import rocket_jax
from rocket_jax.core._atomic import atomic_write

PACKAGE = Path(rocket_jax.__file__).parent


def test_atomic_write_replaces_the_file_in_one_step(tmp_path):
    path = tmp_path / "out" / "result.txt"
    atomic_write(path, lambda tmp: tmp.write_text("first"))
    atomic_write(path, lambda tmp: tmp.write_text("second"))
    assert path.read_text() == "second"
    assert sorted(p.name for p in path.parent.iterdir()) == ["result.txt"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "result.txt"
    atomic_write(path, lambda tmp: tmp.write_text("good"))

    def crash(tmp):
        tmp.write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(path, crash)
    assert path.read_text() == "good"
    assert [p.name for p in tmp_path.iterdir()] == ["result.txt"]


def test_no_pickle_anywhere_in_the_package():
    for source in PACKAGE.glob("*.py"):
        text = source.read_text()
        assert not re.search(r"^\s*(import|from)\s+pickle", text, re.M), source.name
        for line in text.splitlines():
            if "np.load(" in line:
                assert "allow_pickle=False" in line, (source.name, line)
