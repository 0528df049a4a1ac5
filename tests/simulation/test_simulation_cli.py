"""``artgrid experiment``: the quick paper run end to end, its JSON document and its figures."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from service.simulation.cli import main, parse_value
from service.simulation.experiment import Task, run_task

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
STATS = {"mean", "max", "min", "median", "std"}


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], int]:
    out = tmp_path_factory.mktemp("experiment")
    status = main(["paper", "--quick", "--out", str(out), "--json", str(out / "doc.json")])
    return out, json.loads((out / "doc.json").read_text()), status


def test_quick_run_succeeds_and_writes_everything(quick: tuple[Path, dict[str, Any], int]) -> None:
    out, _, status = quick
    assert status == 0
    for name in ("fig6-choice-score-no-ccs.png", "fig7-choice-score-ccs.png", "fig9-iterations.png",
                 "gallery-45-run1.png", "report.md"):
        assert (out / name).is_file(), name
    assert (out / "fig9-iterations.png").read_bytes()[:8] == PNG_MAGIC
    report = (out / "report.md").read_text()
    assert "Table 2" in report and "Table 3" in report and "Table 4" in report
    assert "| 45 | 0 | 2 |" in report


def test_json_results_have_every_field(quick: tuple[Path, dict[str, Any], int]) -> None:
    _, doc, _ = quick
    results = doc["results"]
    assert {(e["inputs"], e["ccs"]) for e in results} == {(22, True), (22, False), (45, True), (45, False)}
    for e in results:
        assert e["runs"] == 2
        assert set(e["score"]) == {"ga1", "ga2", "both"}
        for v in e["score"].values():
            assert 0.0 <= v <= 1.0
        # Both levels matching is stricter than either one.
        assert e["score"]["both"] <= min(e["score"]["ga1"], e["score"]["ga2"]) + 1e-12
        assert set(e["categories"]) == {"ga1", "ga2", "total"}
        for level in ("ga1", "ga2", "total"):
            st = e["categories"][level]
            assert set(st) == STATS
            assert st["min"] <= st["median"] <= st["max"] and st["min"] <= st["mean"] <= st["max"]
        c = e["categories"]
        assert c["total"]["mean"] == pytest.approx(c["ga1"]["mean"] + c["ga2"]["mean"])
        # Every Ga1 category has at least one Ga2 child.
        assert c["ga2"]["min"] >= c["ga1"]["min"] >= 1


def test_json_iterations_and_baselines(quick: tuple[Path, dict[str, Any], int]) -> None:
    _, doc, _ = quick
    assert set(doc["iterations"]) == {"22", "45"}
    for scores in doc["iterations"].values():
        assert len(scores) == 6
        assert all(0.0 <= s <= 1.0 for s in scores)
    # Iteration 1 of the multi-iteration runs is the single-iteration score without CCS.
    no_ccs = {e["inputs"]: e["score"]["both"] for e in doc["results"] if not e["ccs"]}
    assert doc["iterations"]["45"][0] == pytest.approx(no_ccs[45])
    models = {(e["model"], e["inputs"]) for e in doc["baselines"]}
    assert models == {("flat", 22), ("flat", 45), ("fuzzy", 22), ("fuzzy", 45)}
    for e in doc["results"] + doc["baselines"]:
        assert -1.0 <= e["ari"]["ga2"] <= 1.0 and 0.0 < e["purity"]["ga2"] <= 1.0
    assert doc["config"]["ga1"]["vigilance"] == 0.58 and doc["config"]["ga2"]["beta"] == 0.08


def test_overrides_reach_the_network() -> None:
    strict = run_task(Task("artgrid", 22, 5, 0, False, 0, overrides=(("rho1", 0.99), ("rho2", 0.99))))
    loose = run_task(Task("artgrid", 22, 5, 0, False, 0, overrides=(("rho1", 0.05), ("rho2", 0.05))))
    # Near-1 vigilance gives every input its own category; near-0 vigilance lumps them together.
    assert strict.counts[0][0] >= 20
    assert loose.counts[0][0] <= 2


def test_ccs_changes_only_the_order_start() -> None:
    with_ccs = run_task(Task("artgrid", 22, 5, 0, True, 0))
    assert with_ccs.counts[0][0] >= 1 and len(with_ccs.scores) == 1


def test_parse_value_and_bad_set(tmp_path: Path) -> None:
    assert parse_value("0.7") == 0.7
    assert parse_value("0.4,0.2,0.2,0.2") == [0.4, 0.2, 0.2, 0.2]
    assert parse_value("score") == "score"
    with pytest.raises(SystemExit):
        main(["paper", "--quick", "--set", "rho9=1", "--out", str(tmp_path)])
    with pytest.raises(SystemExit):
        main(["paper", "--quick", "--set", "rho1=2.0", "--out", str(tmp_path)])


def test_robustness_table_compares_both_registrations_on_clean_and_perturbed_sets(
    quick: tuple[Path, dict[str, Any], int],
) -> None:
    out, doc, _ = quick
    entries = {(e["inputs"], e["set"], e["registration"]): e for e in doc["robustness"]}
    assert set(entries) == {(n, s, r) for n in (22, 45) for s in ("clean", "perturbed") for r in ("centroid", "align")}
    for (_, kind, _), e in entries.items():
        assert e["runs"] == 2 and e["families"] == 5
        assert e["generator"] == ({"p_drop": 0.2, "p_add": 0.2} if kind == "perturbed" else {})
        assert ("ga2_vs_clean" in e) == (kind == "perturbed")
        assert e["steps_within_2"] is None or 0.0 <= e["steps_within_2"] <= 1.0
    # A dropped or added block splits families under centroid registration; alignment keeps them together.
    centroid, align = entries[(45, "perturbed", "centroid")], entries[(45, "perturbed", "align")]
    assert centroid["ga1"] > 6 and align["ga1"] <= 6 and align["ari_ga1"] > centroid["ari_ga1"]
    assert "robustness: perturbed sets" in (out / "report.md").read_text()
