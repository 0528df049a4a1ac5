"""Markdown tables of an experiment, ours beside the paper's figures."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from service.simulation.paper import PAPER_COUNTS, PAPER_SCORES, STATS

__all__ = ["clustering_table", "count_table", "iteration_table", "markdown_report", "robustness_table",
           "score_table"]

_TABLE_NO = {"ga1": 2, "ga2": 3, "total": 4}
_LEVEL_NAME = {"ga1": "Ga1 category number (CG1)", "ga2": "Ga2 category number (CG2)", "total": "total (Ga1+Ga2) (CGT)"}


def _num(v: float | None, digits: int = 2) -> str:
    if v is None:
        return "-"
    text = f"{v:.{digits}f}".rstrip("0").rstrip(".")
    return text or "0"


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100.0 * v:.1f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def count_table(entries: Sequence[Mapping[str, Any]], level: str) -> str:
    """Table 2, 3 or 4: count statistics per set size and CCS setting, ours then the paper's."""
    header = ["Inputs", "CCS", "runs"] + [f"{s} {who}" for s in STATS for who in ("ours", "paper")]
    rows = []
    for e in entries:
        if e["model"] != "artgrid":
            continue
        ours = e["categories"][level]
        paper = PAPER_COUNTS[level].get(e["inputs"], {}).get(int(e["ccs"]))
        cells = [str(e["inputs"]), str(int(e["ccs"])), str(e["runs"])]
        for s in STATS:
            cells += [_num(ours[s]), _num(paper[s]) if paper else "-"]
        rows.append(cells)
    title = f"Table {_TABLE_NO[level]}: {_LEVEL_NAME[level]}, first iteration"
    return f"### {title}\n\n" + _table(header, rows)


def score_table(entries: Sequence[Mapping[str, Any]]) -> str:
    """Category choice score after the first iteration (Figs. 6 and 7), mean over runs, in %."""
    header = ["Inputs", "CCS", "runs", "Ga1 %", "Ga2 %", "both %", "both % (paper, mean of all sets)"]
    rows = []
    for e in entries:
        if e["model"] != "artgrid":
            continue
        sc = e["score"]
        rows.append(
            [str(e["inputs"]), str(int(e["ccs"])), str(e["runs"]), _pct(sc["ga1"]), _pct(sc["ga2"]),
             _pct(sc["both"]), _pct(PAPER_SCORES[1]) if not e["ccs"] else "~" + _pct(PAPER_SCORES[1] + 0.018)]
        )
    return "### Category choice score after one iteration (Figs. 6, 7)\n\n" + _table(header, rows)


def iteration_table(iterations: Mapping[int, Mapping[str, Sequence[float]]]) -> str:
    """Fig. 9: mean score (both levels) after each iteration, with the paper's quoted values."""
    n = max((len(v["both"]) for v in iterations.values()), default=0)
    header = ["Inputs"] + [f"it. {k}" for k in range(1, n + 1)]
    rows = [[str(inputs)] + [_pct(x) for x in v["both"]] for inputs, v in sorted(iterations.items())]
    paper = ["paper"] + [
        (">" if k == 6 else "") + _pct(PAPER_SCORES[k]) if k in PAPER_SCORES else "-" for k in range(1, n + 1)
    ]
    rows.append(paper)
    counts = [
        [f"{inputs} (Ga1/Ga2 count)"]
        + [f"{_num(a, 1)}/{_num(b, 1)}" for a, b in zip(v["ga1_count"], v["ga2_count"], strict=True)]
        for inputs, v in sorted(iterations.items())
        if "ga1_count" in v
    ]
    return (
        "### Category choice score (both levels, %) after each iteration (Fig. 9, CCS not applied)\n\n"
        + _table(header, rows + counts)
    )


def clustering_table(entries: Sequence[Mapping[str, Any]]) -> str:
    """Beyond the paper: agreement with the generating families (no CCS), ARTgrid vs flat vs Fuzzy ART."""
    header = ["Inputs", "families", "model", "runs", "score %", "categories (mean)", "ARI Ga1", "ARI Ga2",
              "purity Ga1", "purity Ga2"]
    rows = []
    for e in sorted((e for e in entries if not e["ccs"]), key=lambda e: (e["inputs"], e["model"])):
        cats = e["categories"]["ga2"]["mean"] if e["model"] != "artgrid" else None
        count = (
            f"{_num(e['categories']['ga1']['mean'], 1)} + {_num(e['categories']['ga2']['mean'], 1)}"
            if cats is None else _num(cats, 1)
        )
        rows.append(
            [str(e["inputs"]), str(e["families"]), e["model"], str(e["runs"]), _pct(e["score"]["both"]), count,
             _num(e["ari"].get("ga1"), 3), _num(e["ari"].get("ga2"), 3),
             _num(e["purity"].get("ga1"), 3), _num(e["purity"].get("ga2"), 3)]
        )
    return (
        "### Beyond the paper: agreement with the generating families (first iteration, no CCS)\n\n"
        + _table(header, rows)
    )


def robustness_table(entries: Sequence[Mapping[str, Any]]) -> str:
    """Beyond the paper: clean and perturbed sets (blocks dropped or added), centroid against align registration."""
    header = ["Inputs", "families", "set", "registration", "runs", "Ga1 (mean)", "Ga2 (mean)", "Ga2 / clean",
              "ARI Ga1", "score both %", "steps within 2 units %", "step distance median / p95"]
    rows = []
    for e in entries:
        ratio = e.get("ga2_vs_clean")
        where = "-" if e["step_median"] is None else f"{_num(e['step_median'], 2)} / {_num(e['step_p95'], 2)}"
        rows.append(
            [str(e["inputs"]), str(e["families"]), e["set"], e["registration"], str(e["runs"]), _num(e["ga1"], 1),
             _num(e["ga2"], 1), "-" if ratio is None else f"{ratio:.2f}x", _num(e["ari_ga1"], 3),
             _pct(e["score"]["both"]), _pct(e["steps_within_2"]) if e["steps"] else "-", where]
        )
    gen: Mapping[str, Any] = next((e["generator"] for e in entries if e["set"] == "perturbed"), {})
    extra = ", ".join(f"{k}={v}" for k, v in gen.items()) or "none"
    return (
        "### Beyond the paper: robustness: perturbed sets (first iteration, no CCS)\n\n"
        f"Perturbed sets: generator {extra} (a leaf block left out, or a random block added, in that share of the "
        "members). Steps: the stored sequence (another member's) of each recognized member (in perturbed sets, of each "
        "whose block count differs from its family's), back in the observation's frame, against the blocks it "
        "matches (same type, within d_max); on clean sets this is what the members' own jitter leaves.\n\n"
        + _table(header, rows)
    )


def markdown_report(doc: Mapping[str, Any]) -> str:
    """The whole report of an experiment document (the JSON written by ``artgrid experiment paper``)."""
    entries = doc["results"] + doc.get("baselines", [])
    iterations = {int(k): v for k, v in doc.get("iterations_detail", {}).items()}
    parts = [f"## ARTgrid Section 5 reproduction\n\n{doc.get('description', '')}".rstrip()]
    parts.append(score_table(doc["results"]))
    if iterations:
        parts.append(iteration_table(iterations))
    for level in ("ga1", "ga2", "total"):
        parts.append(count_table(doc["results"], level))
    if doc.get("baselines"):
        parts.append(clustering_table(entries))
    if doc.get("robustness"):
        parts.append(robustness_table(doc["robustness"]))
    return "\n\n".join(parts) + "\n"
