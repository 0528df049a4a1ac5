"""``artgrid experiment``: the paper's Section 5 simulations on our ARTgrid, and the parameter sweep.

Subcommands:

- ``paper``: for each set size, ``--runs`` runs with a random input order with and without CCS, a
  single learning iteration and a test pass; the CCS-free runs go on for ``--iterations``
  iterations (Section 5.3). Flat mode and a Fuzzy ART baseline run on the same sets, and the
  robustness table runs centroid and align registration side by side on the clean sets and on
  perturbed ones (``p_drop = p_add = 0.2``). Writes the Markdown report (also printed), the JSON
  document, Figs. 6, 7, 9 and two category galleries.
- ``sweep``: a grid over parameters the paper leaves open; prints one row per combination.

``--quick`` runs sizes 22 and 45 with 2 runs each (6 iterations still), for tests and smoke checks.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from schemas.cli import add_subcommand, doc
from schemas.cli import parser as make_parser
from service.simulation.experiment import (
    RunOutcome,
    Task,
    aggregate,
    iteration_scores,
    make_config,
    robustness,
    run_tasks,
)
from service.simulation.generator import PAPER_FAMILIES, PAPER_SIZES, GeneratorConfig
from service.simulation.paper import PAPER_COUNTS, PAPER_SCORES
from service.simulation.report import markdown_report

__all__ = ["main", "parse_value"]

QUICK_SIZES = (22, 45)
QUICK_RUNS = 2
#: The perturbation of the robustness table: one leaf block dropped, or one block added, in a fifth of the members.
ROBUSTNESS_GEN: tuple[tuple[str, Any], ...] = (("p_drop", 0.2), ("p_add", 0.2))
REGISTRATIONS = ("centroid", "align")

DEFINITIONS = {
    "score": (
        "category choice score after iteration k: share of inputs whose test-pass (recognize, beta = 0) "
        "category equals the category assigned to that input while it was learned in iteration k; "
        "a category counts only if it passed vigilance. ga1, ga2: that level; both: both levels at once."
    ),
    "iterations": (
        "iteration 1 presents the set once (random order, no CCS); each further iteration presents the "
        "whole set again in a fresh random order with learning on; scores are means over runs."
    ),
    "categories": "category counts after the first iteration; std is the sample standard deviation (n - 1).",
    "ari_purity": (
        "adjusted Rand index and purity of the test-pass categories after iteration 1 against the "
        "generating families; an input with no passing category is a cluster of its own."
    ),
}


def parse_value(text: str) -> Any:
    """Parse a ``--set`` value: JSON if it parses (numbers, true/false, lists), comma lists as lists.

    Examples
    --------
    >>> parse_value("0.85"), parse_value("true"), parse_value("0.4,0.2,0.2,0.2"), parse_value("fuzzy")
    (0.85, True, [0.4, 0.2, 0.2, 0.2], 'fuzzy')
    """
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    if "," in text:
        return [parse_value(t.strip()) for t in text.split(",")]
    return text


def _overrides(pairs: Sequence[str]) -> tuple[tuple[str, Any], ...]:
    out = []
    for p in pairs:
        key, sep, value = p.partition("=")
        if not sep or not key.strip():
            raise SystemExit(f"artgrid experiment: --set needs KEY=VALUE, got {p!r}")
        out.append((key.strip(), parse_value(value.strip())))
    items = tuple(out)
    try:
        make_config(items)
    except ValueError as exc:
        raise SystemExit(f"artgrid experiment: bad --set: {exc}") from None
    return items


def _generator(pairs: Sequence[str]) -> tuple[tuple[str, Any], ...]:
    names = {f.name for f in dataclasses.fields(GeneratorConfig)}
    out = []
    for p in pairs:
        key, sep, value = p.partition("=")
        if not sep or key.strip() not in names:
            raise SystemExit(f"artgrid experiment: --gen needs KEY=VALUE with KEY one of {sorted(names)}, got {p!r}")
        out.append((key.strip(), parse_value(value.strip())))
    items = tuple(out)
    GeneratorConfig(**dict(items))
    return items


def _sizes(text: str | None, quick: bool) -> tuple[int, ...]:
    if text is None:
        return QUICK_SIZES if quick else PAPER_SIZES
    try:
        sizes = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise SystemExit(f"artgrid experiment: --sizes takes integers like 22,45, got {text!r}") from None
    if not sizes or min(sizes) < 2:
        raise SystemExit("artgrid experiment: --sizes needs set sizes of at least 2")
    return sizes


def _families(size: int, forced: int | None) -> int:
    if forced is not None:
        return min(forced, size)
    return PAPER_FAMILIES.get(size, max(1, round(size / 14)))


def _run(tasks: list[Task], workers: int, label: str) -> list[RunOutcome]:
    console = Console(stderr=True)
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        bar = progress.add_task(label, total=len(tasks))
        return run_tasks(tasks, workers=workers, on_done=lambda _: progress.advance(bar))


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sizes", help=doc("comma-separated set sizes", default="22,45,73,111"))
    p.add_argument("--runs", type=int,
                   help=doc("runs per set size and CCS setting", default="paper 10, sweep 3; with --quick 2"))
    p.add_argument("--families", type=int,
                   help=doc("families per set", default="5/5/6/7 for 22/45/73/111, else about size/14"))
    p.add_argument("--seed", type=int, default=0, help=doc("seed of the structure sets and input orders"))
    p.add_argument("--workers", type=int, default=2, help=doc("worker processes (1 = in this process)"))
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help=doc("network parameter override, e.g. rho2=0.85, ga1.shadow_alpha=0.7 (repeatable)",
                            default="none"))
    p.add_argument("--gen", dest="generator", action="append", default=[], metavar="KEY=VALUE",
                   help=doc("structure generator parameter, e.g. angle_jitter=6 or p_add=0.05 (repeatable)",
                            default="none"))
    p.add_argument("--quick", action="store_true", help=doc(f"sizes {QUICK_SIZES}, {QUICK_RUNS} runs"))


def _paper(args: argparse.Namespace, argv: Sequence[str]) -> int:
    sizes = _sizes(args.sizes, args.quick)
    runs = args.runs or (QUICK_RUNS if args.quick else 10)
    overrides = _overrides(args.overrides)
    gen = _generator(args.generator)
    gallery_size = 45 if 45 in sizes else sizes[0]
    tasks: list[Task] = []
    for size in sizes:
        fam = _families(size, args.families)
        for ccs in (True, False):
            for run in range(runs):
                tasks.append(Task("artgrid", size, fam, args.seed, ccs, run, args.seed,
                                  1 if ccs else args.iterations, overrides,
                                  gallery=size == gallery_size and not ccs and run < 2, generator=gen))
        if not args.no_baselines:
            for run in range(runs):
                tasks.append(Task("flat", size, fam, args.seed, False, run, args.seed, 1, overrides,
                                  generator=gen))
                tasks.append(Task("fuzzy", size, fam, args.seed, False, run, args.seed, 1, overrides,
                                  fuzzy_rho=args.fuzzy_rho, generator=gen))
    if not args.no_robustness:
        # Both registrations side by side, on the clean sets and on perturbed ones (the --gen settings plus
        # ROBUSTNESS_GEN), random order, one iteration.
        perturbed = tuple(dict(gen + ROBUSTNESS_GEN).items())
        for size in sizes:
            for generator in (gen, perturbed):
                for registration in REGISTRATIONS:
                    for run in range(runs):
                        tasks.append(Task("artgrid", size, _families(size, args.families), args.seed, False, run,
                                          args.seed, 1, (*overrides, ("registration", registration)),
                                          generator=generator, study="robustness", positions=True))
    start = time.perf_counter()
    everything = _run(tasks, args.workers, "runs")
    elapsed = time.perf_counter() - start
    outcomes = [o for o in everything if not o.task.study]
    entries = aggregate(outcomes)
    results = [e for e in entries if e["model"] == "artgrid"]
    baselines = [e for e in entries if e["model"] != "artgrid"]
    detail = iteration_scores(outcomes)
    config = make_config(overrides)
    doc: dict[str, Any] = {
        "description": (
            f"Sets of {', '.join(map(str, sizes))} structures, {runs} runs each with and without CCS, "
            f"{args.iterations} iterations for the runs without CCS; seed {args.seed}. "
            f"Network: {dict(overrides) or 'defaults'} (rho1 {config.ga1.vigilance}, rho2 {config.ga2.vigilance}, "
            f"beta1 {config.ga1.beta}, beta2 {config.ga2.beta}). Fuzzy ART baseline rho {args.fuzzy_rho}."
        ),
        "command": ["artgrid", "experiment", "paper", *argv],
        "config": config.to_dict(),
        "overrides": {k: v for k, v in overrides},
        "generator": dataclasses.asdict(GeneratorConfig(**dict(gen))),
        "families": {str(s): _families(s, args.families) for s in sizes},
        "seed": args.seed,
        "runs": runs,
        "definitions": DEFINITIONS,
        "results": results,
        "iterations": {str(k): v["both"] for k, v in detail.items()},
        "iterations_detail": {str(k): v for k, v in detail.items()},
        "baselines": baselines,
        "robustness": robustness(everything),
        "paper": {
            "counts": {lv: {str(n): {str(c): r for c, r in d.items()} for n, d in t.items()}
                       for lv, t in PAPER_COUNTS.items()},
            "scores": {str(k): v for k, v in PAPER_SCORES.items()},
        },
        "elapsed_seconds": round(elapsed, 1),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    json_path = Path(args.json) if args.json else out / "experiment.json"
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(doc, indent=2) + "\n")
    report = markdown_report(doc)
    (out / "report.md").write_text(report)
    if not args.no_plots:
        from service.simulation import plots  # matplotlib only when figures are wanted

        plots.plot_choice_scores(results, ccs=False, path=out / "fig6-choice-score-no-ccs.png")
        plots.plot_choice_scores(results, ccs=True, path=out / "fig7-choice-score-ccs.png")
        if detail:
            plots.plot_iterations(detail, out / "fig9-iterations.png")
        shown = [o for o in outcomes if o.gallery]
        for o in sorted(shown, key=lambda o: o.task.run):
            plots.plot_gallery(
                o.gallery, out / f"gallery-{o.task.inputs}-run{o.task.run + 1}.png",
                title=f"{o.task.inputs} structures, run {o.task.run + 1}: "
                "Ga1 prototypes (left) and their Ga2 categories",
            )
    print(report)
    print(f"wrote {json_path} and the figures to {out}/ in {elapsed:.0f} s", file=sys.stderr)
    return 0


def _grid(specs: Sequence[str]) -> list[tuple[str, list[Any]]]:
    out = []
    for spec in specs:
        key, sep, values = spec.partition("=")
        if not sep:
            raise SystemExit(f"artgrid experiment sweep: --grid needs KEY=V1/V2/..., got {spec!r}")
        out.append((key.strip(), [parse_value(v) for v in values.split("/")]))
    return out


#: The default sweep: the Ga2 shadow and RAS weights, which set how finely Ga2 splits a family.
#: A Ga1 grid is ``--grid ga1.shadow_alpha=0.6/0.8/1.0 --grid ga1.shadow_lmax=6/10/14 ...``.
DEFAULT_GRID = (
    "ga2.shadow_alpha=0.3/0.5/0.7",
    "ga2.shadow_lmax=3/6/10",
    "ga2.ras_weights=0.3,0.4,0.15,0.15/0.25,0.25,0.25,0.25",
)


def _objective(row: dict[str, Any]) -> float:
    # Relative distance of the counts from the paper's (Tables 2 and 3, no CCS), plus a heavy
    # penalty for falling short of the quoted scores: counts matter only once the scores hold.
    cost = 0.0
    for size, (g1, g2) in row["counts"].items():
        p1 = PAPER_COUNTS["ga1"].get(size, {}).get(0, {}).get("mean")
        p2 = PAPER_COUNTS["ga2"].get(size, {}).get(0, {}).get("mean")
        if p1 and p2:
            cost += abs(g1 - p1) / p1 + abs(g2 - p2) / p2
    cost += 20.0 * max(0.0, 0.85 - row["score1"]) + 20.0 * max(0.0, 0.95 - row["score2"])
    return float(cost)


def _sweep(args: argparse.Namespace) -> int:
    sizes = _sizes(args.sizes, args.quick)
    runs = args.runs or (2 if args.quick else 3)
    base = _overrides(args.overrides)
    gen = _generator(args.generator)
    grid = _grid(args.grid or DEFAULT_GRID)
    combos = [tuple(zip([k for k, _ in grid], values, strict=True)) for values in
              itertools.product(*[v for _, v in grid])]
    tasks = []
    for combo in combos:
        over = base + combo
        _overrides([f"{k}={json.dumps(v)}" for k, v in over])  # fail before running anything
        for size in sizes:
            for run in range(runs):
                tasks.append(Task("artgrid", size, _families(size, args.families), args.seed, False, run,
                                  args.seed, 2, over, generator=gen))
    outcomes = _run(tasks, args.workers, f"{len(combos)} combinations")
    rows: list[dict[str, Any]] = []
    for combo in combos:
        mine = [o for o in outcomes if o.task.overrides == base + combo]
        counts: dict[int, tuple[float, float]] = {}
        for size in sizes:
            of = [o for o in mine if o.task.inputs == size]
            counts[size] = (sum(o.counts[0][0] for o in of) / len(of), sum(o.counts[0][1] for o in of) / len(of))
        row: dict[str, Any] = {
            "combo": combo,
            "counts": counts,
            "score1": sum(o.scores[0]["both"] for o in mine) / len(mine),
            "score2": sum(o.scores[1]["both"] for o in mine) / len(mine),
            "ari1": sum(o.ari["ga1"] for o in mine) / len(mine),
        }
        row["cost"] = _objective(row)
        rows.append(row)
    rows.sort(key=lambda r: r["cost"])
    keys = [k for k, _ in grid]
    header = keys + [f"Ga1/Ga2 @{s}" for s in sizes] + ["score it.1 %", "score it.2 %", "ARI Ga1", "cost"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for r in rows:
        vals = [json.dumps(v).replace(" ", "") for _, v in r["combo"]]
        vals += [f"{a:.1f}/{b:.1f}" for a, b in r["counts"].values()]
        vals += [f"{100 * r['score1']:.1f}", f"{100 * r['score2']:.1f}", f"{r['ari1']:.3f}", f"{r['cost']:.2f}"]
        lines.append("| " + " | ".join(vals) + " |")
    print(f"## Sweep: {runs} runs per set size, sizes {', '.join(map(str, sizes))}, no CCS, 2 iterations;"
          f" base overrides {dict(base) or 'none'}; sorted by cost (distance of counts from Tables 2-3"
          f" plus penalties below 85 % / 95 % score)\n")
    print("\n".join(lines))
    if args.json:
        Path(args.json).write_text(json.dumps([{**r, "combo": dict(r["combo"]),
                                                 "counts": {str(k): v for k, v in r["counts"].items()}}
                                                for r in rows], indent=2) + "\n")
    return 0


def main(argv: list[str]) -> int:
    """Entry point of ``artgrid experiment``; returns the exit status."""
    parser = make_parser(
        "artgrid experiment",
        "The paper's Section 5 simulations on our ARTgrid, and a sweep over the parameters it leaves open.\n\n"
        "  paper  for each set size, runs with a random input order with and without CCS, a single learning\n"
        "         iteration and a test pass; the CCS-free runs go on for --iterations iterations (Section 5.3).\n"
        "         Flat mode and a Fuzzy ART baseline run on the same sets, and a robustness table runs centroid\n"
        "         and align registration side by side on clean and perturbed sets (p_drop = p_add = 0.2).\n"
        "         Writes the Markdown report (also printed), the JSON document, Figs. 6, 7, 9 and two category\n"
        "         galleries.\n"
        "  sweep  a grid over parameters the paper leaves open; prints one row per combination.\n\n"
        f"--quick runs sizes {QUICK_SIZES[0]} and {QUICK_SIZES[1]} with {QUICK_RUNS} runs each, for tests and smoke "
        "checks.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    paper = add_subcommand(sub, "paper", "reproduce Section 5 (Tables 2-4, Figs. 5-9) beside the paper's figures")
    _common(paper)
    paper.add_argument("--iterations", type=int, default=6, help=doc("learning iterations of the 5.3 scenario"))
    paper.add_argument("--out", default="experiment-output", help=doc("directory for the report, JSON and PNGs"))
    paper.add_argument("--json", help=doc("path of the JSON document", default="OUT/experiment.json"))
    paper.add_argument("--fuzzy-rho", type=float, default=0.97, help=doc("vigilance of the Fuzzy ART baseline"))
    paper.add_argument("--no-baselines", action="store_true", help=doc("skip flat mode and Fuzzy ART"))
    paper.add_argument("--no-plots", action="store_true", help=doc("write no PNG files"))
    paper.add_argument("--no-robustness", action="store_true",
                       help=doc("skip the robustness table (centroid and align registration on clean and perturbed "
                                "sets)"))
    sweep = add_subcommand(sub, "sweep", "grid over the parameters the paper leaves open")
    _common(sweep)
    sweep.add_argument("--grid", action="append", metavar="KEY=V1/V2/...",
                       help=doc("a swept parameter (repeatable)", default="Ga1 shadow alpha and l_max, RAS weights"))
    sweep.add_argument("--json", help=doc("also write the rows as JSON", default="none"))
    args = parser.parse_args(argv)
    if args.runs is not None and args.runs < 1:
        parser.error("--runs must be >= 1")
    if args.command == "paper":
        if args.iterations < 1:
            parser.error("--iterations must be >= 1")
        return _paper(args, argv)
    return _sweep(args)
