"""The core benchmark command runs and writes the documented JSON rows (no timing asserted)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from service.bench.core import main


def test_core_bench_writes_rows(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "core.json"
    assert main(["--sizes", "3", "--repeats", "2", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [r["mode"] for r in rows] == ["two-level", "centroid", "exhaustive", "flat", "flat-bounded",
                                             "python-loop", "fuzzy-art"]
    keys = {"mode", "categories", "learn_median_ms", "learn_p95_ms", "recognize_median_ms", "recognize_p95_ms"}
    assert all(set(r) == keys for r in rows)
    assert all(r["categories"] >= 3 for r in rows)
    assert all(r["learn_p95_ms"] >= r["learn_median_ms"] > 0 for r in rows)
    printed = capsys.readouterr().out
    assert "fuzzy-art / two-level" in printed and "two-level (align) / centroid recognize" in printed
    assert "python-loop / two-level recognize" in printed


def test_core_bench_rejects_bad_sizes() -> None:
    with pytest.raises(SystemExit):
        main(["--sizes", "ten"])
