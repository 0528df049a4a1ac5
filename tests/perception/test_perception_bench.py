import json
from pathlib import Path

import pytest

from service.bench.perception import main


def test_bench_writes_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "perception.json"
    assert main(["--repeats", "1", "--shots", "4", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["detect"]["n"] == 10 and data["render_grid"]["n"] == 10
    assert data["render_grid_reference"]["n"] == 10 and data["render_grid_reference"]["median_ms"] > 0
    assert 0 < data["detect"]["median_ms"] <= data["detect"]["p95_ms"]
    assert data["detect_reference"]["n"] == 10 and data["reference_scenes_with_all_types_right"] == 1.0
    assert data["scenes_with_all_types_right"] == 1.0
    assert data["tables"]["true_calibration"]["scenes"] == 4
    assert "median" in capsys.readouterr().out


def test_bench_rejects_bad_repeats() -> None:
    with pytest.raises(SystemExit):
        main(["--repeats", "0"])
