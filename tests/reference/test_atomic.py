"""reference/atomic.py, the project's one atomic writer: a reader sees the old file or the new
one, an interrupted write leaves nothing behind, and an exclusive create is also a lock."""

from __future__ import annotations

import json

import pytest

from reference import atomic


def test_a_write_replaces_the_file_whole(tmp_path):
    target = tmp_path / "sub" / "results.json"   # the folder is made
    atomic.write_json_atomic(target, {"b": 1, "a": "é"}, sort_keys=True)
    assert target.read_text(encoding="utf-8") == '{\n  "a": "é",\n  "b": 1\n}\n'
    atomic.write_bytes_atomic(target, b"new", mode=0o600)
    assert target.read_bytes() == b"new" and target.stat().st_mode & 0o777 == 0o600
    assert [p.name for p in target.parent.iterdir()] == ["results.json"]


def test_an_interrupted_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "metrics.json"
    target.write_text("old")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(atomic.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic.write_text_atomic(target, json.dumps({"x": 1}))
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]


def test_create_is_exclusive_and_whole(tmp_path):
    target = tmp_path / "journal.json"
    atomic.create_atomic(target, b"first")
    with pytest.raises(FileExistsError):
        atomic.create_atomic(target, b"second")
    assert target.read_bytes() == b"first"
    assert [p.name for p in tmp_path.iterdir()] == ["journal.json"]
