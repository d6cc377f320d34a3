"""`asbuilt segment --gateway URL` as a user runs it: a real process uploading, following and downloading."""

from __future__ import annotations

import json
import subprocess
import sys

from gateway_testkit import write_cloud, write_splat


def test_segment_command_downloads_every_result(stack, tmp_path) -> None:
    splat, cloud = write_splat(tmp_path / "s.ply", seed=5), write_cloud(tmp_path / "c.ply", seed=6)
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "asbuilt.cli.main", "segment", "--splat", str(splat), "--cloud", str(cloud),
         "--vocabulary", "door,valve", "--gateway", stack.url, "--out", str(out)],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert "100.0%" in r.stderr
    names = {p.name for p in out.iterdir()}
    assert {"labelled.ply", "segments.json", "trace.json", "model.ifc", "review.bcf", "report.html"} <= names
    assert json.loads((out / "segments.json").read_text())["labels"] == ["door", "valve"]
    assert not [n for n in names if n.startswith(".")]


def test_segment_command_reports_a_broken_file(stack, tmp_path) -> None:
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty float x\nend_header\n")
    r = subprocess.run(
        [sys.executable, "-m", "asbuilt.cli.main", "segment", "--splat", str(write_splat(tmp_path / "s.ply")),
         "--cloud", str(bad), "--gateway", stack.url, "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 1
    assert "cloud" in r.stderr and "422" in r.stderr
