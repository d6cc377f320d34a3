"""`asbuilt bench agent` argument checks that need no stack."""

from __future__ import annotations

import subprocess
import sys


def test_bench_agent_refuses_an_unknown_mode_before_starting_anything(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "asbuilt.cli.main", "bench", "agent", "--modes", "active,fast",
                           "--seeds", "1", "--out", str(tmp_path / "b")], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "--modes" in proc.stderr and "'active,fast'" in proc.stderr
    assert not (tmp_path / "b").exists(), "no site is generated and no stack started"
