"""``artgrid bench zenoh`` runs end to end and writes its figures (values are printed, never asserted on)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from service.bench.zenoh import _floor


def test_bench_writes_every_figure(tmp_path: Path) -> None:
    out = tmp_path / "zenoh.json"
    cmd = [sys.executable, "-m", "client.cli", "bench", "zenoh", "-n", "5", "--burst", "20", "--learn", "3"]
    done = subprocess.run([*cmd, "--json", str(out)], capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    figures = json.loads(out.read_text())
    for name in ("core", "bare_zenoh", "zenoh", "rest"):
        assert figures[name]["n"] == 5
        assert 0 < figures[name]["median_ms"] <= figures[name]["p99_ms"]
    assert figures["zenoh_obs_per_s"] > 0 and figures["rest_obs_per_s"] > 0
    assert figures["one_process_obs_per_s"] > 0 and figures["measured_floor_obs_per_s"] > 0
    assert "measured floor: the bare network in" in done.stdout
    assert isinstance(figures["aim_met"], bool)
    # The verdicts follow from the figures written beside them.
    assert figures["latency_target_met"] == (figures["zenoh"]["median_ms"] <= figures["core"]["median_ms"] + 0.5)
    best = max(v for k, v in figures.items() if k.startswith("zenoh_obs_per_s"))
    assert figures["puts_target_met"] == (best >= 1000)
    assert "target: zenoh get->reply median <= in-process hub + 0.5 ms" in done.stdout
    assert "target: >= 1000 recognize puts/s" in done.stdout
    assert "zenoh get->reply" in done.stdout


def test_a_failed_floor_process_is_reported_not_waited_for(tmp_path: Path) -> None:
    # A process that cannot load the memory exits; the others would wait for it at the round's barrier.
    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match="did not finish"):
        _floor(tmp_path / "no-such-state.pickle", [[{"type": 1, "x": 50.0, "y": 50.0, "rotation": 0.0}]], 2)
    assert time.monotonic() - t0 < 120
