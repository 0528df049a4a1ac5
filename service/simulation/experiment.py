"""The Section 5 experiment harness: runs, their scores and counts, and the aggregate over runs.

One *run* presents a generated set to a fresh network in a random order (CCS: the cluster centres
first, then the rest at random) and learns in a single iteration; a test pass (recognize, beta = 0)
follows. With ``iterations > 1`` the run goes on as in Section 5.3: each further iteration presents
the whole set again in a fresh random order with learning on, followed by its own test pass.

Definitions (where the paper leaves room):

- *Category choice score after iteration k*: the share of inputs whose test-pass category after
  iteration k equals the category that input was assigned while it was learned in iteration k
  (Ga1, Ga2, and both levels at once). For k = 1 this is the paper's 5.1 score. A test-pass
  category exists only if it passed vigilance; an input that would make a new category counts as
  forgotten.
- *Category counts* are those after the first iteration (Tables 2-4).
- *Adjusted Rand index and purity* compare the test-pass categories after the first iteration with
  the generating families; an input with no passing category is a cluster of its own.
- *Step positions* (runs with ``positions=True``): each input is learned with its blocks in list order as
  its assembly sequence. In the first test pass, for every recognized input whose Ga2 category stores
  another input's sequence (not one it founded itself) and, in a set with dropped or added blocks, whose
  block count differs from its family's template, the reply's stored steps are taken back to the
  observation's frame (pose minus ``offset``) and paired with the input's blocks of the same type by an
  optimal assignment; the distance of every pair closer than the Ga2 ``d_max`` (a matched block) is kept.

Runs are independent, so they go to a process pool; every run draws its order from
``default_rng((order_seed, inputs, run, ccs))``, so results do not depend on the number of workers.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from service.artgrid import ARTgrid, ARTgridConfig, ARTgridResult, FuzzyART, ObjectTuple, cluster_centres
from service.artgrid.inputs import as_objects
from service.artgrid.mto import MTO, assign
from service.artgrid.registration import register
from service.simulation.generator import GeneratorConfig, StructureSet, generate_set
from service.simulation.scores import adjusted_rand_index, choice_scores, purity, summary

__all__ = [
    "GalleryRow",
    "RunOutcome",
    "Task",
    "aggregate",
    "baseline_rows",
    "iteration_scores",
    "make_config",
    "robustness",
    "run_task",
    "run_tasks",
]

Model = Literal["artgrid", "flat", "fuzzy"]
Pair = tuple[int | None, int | None]


@dataclass(frozen=True)
class Task:
    """One run: which model, which set, which order, how many iterations."""

    model: Model
    inputs: int
    families: int
    set_seed: int
    ccs: bool
    run: int
    order_seed: int = 0
    iterations: int = 1
    overrides: tuple[tuple[str, Any], ...] = ()
    fuzzy_rho: float = 0.97
    gallery: bool = False
    generator: tuple[tuple[str, Any], ...] = ()  # GeneratorConfig overrides
    study: str = ""  # which table the run belongs to ("" the paper's; e.g. "robustness")
    positions: bool = False  # measure where the stored steps of perturbed members land


@dataclass(frozen=True)
class GalleryRow:
    """One Ga1 category with the prototypes of its Ga2 children (Figs. 5 and 8)."""

    ga1: int
    prototype: npt.NDArray[np.float32] = field(repr=False)
    children: tuple[tuple[int, int, npt.NDArray[np.float32]], ...] = field(repr=False)  # (id, count, prototype)
    count: int = 0


@dataclass(frozen=True)
class RunOutcome:
    """What one run measured; ``scores`` and ``counts`` have one entry per iteration."""

    task: Task
    scores: tuple[dict[str, float], ...]
    counts: tuple[tuple[int, int], ...]  # (Ga1, Ga2) after each iteration; flat/fuzzy: (0, n)
    ari: dict[str, float]
    purity: dict[str, float]
    gallery: tuple[GalleryRow, ...] = ()
    positions: tuple[float, ...] = ()  # distances (units) of matched stored steps from their blocks


def make_config(overrides: Iterable[tuple[str, Any]] | Mapping[str, Any] = ()) -> ARTgridConfig:
    """The paper's network parameters with dotted-key overrides (``rho2``, ``ga1.shadow_alpha``, ...)."""
    items = dict(overrides.items() if isinstance(overrides, Mapping) else overrides)
    return ARTgridConfig().with_overrides(items)


Overrides = tuple[tuple[str, Any], ...]


@lru_cache(maxsize=16)
def _structure_set(inputs: int, families: int, seed: int, generator: Overrides = ()) -> StructureSet:
    # Cached per process: each worker draws a set once, whatever number of its runs it serves.
    return generate_set(inputs, families, seed, config=GeneratorConfig(**dict(generator)))


@lru_cache(maxsize=16)
def _centres(inputs: int, families: int, seed: int, overrides: Overrides, generator: Overrides) -> tuple[int, ...]:
    s = _structure_set(inputs, families, seed, generator)
    objects = [st.mto for st in s.structures]
    return tuple(cluster_centres(s.grids, fraction=0.125, config=make_config(overrides), objects=objects))


def _orders(task: Task, n: int) -> list[list[int]]:
    rng = np.random.default_rng((task.order_seed, task.inputs, task.run, int(task.ccs)))
    first = rng.permutation(n).tolist()
    if task.ccs:
        centres = list(_centres(task.inputs, task.families, task.set_seed, task.overrides, task.generator))
        chosen = set(centres)
        first = centres + [i for i in first if i not in chosen]
    return [first] + [rng.permutation(n).tolist() for _ in range(task.iterations - 1)]


def _centred(s: StructureSet) -> list[npt.NDArray[np.float64]]:
    # The Fuzzy ART baseline gets the same centring as the network's registration, so that the
    # comparison is about the architecture, not about translation.
    return [register(st.grid, as_objects(st.mto))[0].reshape(-1).astype(np.float64) for st in s.structures]


def _gallery(net: ARTgrid) -> tuple[GalleryRow, ...]:
    rows = []
    for c in net.categories(level=1):
        kids = tuple((k, net.category(k).count, net.category(k).prototype) for k in c.children)
        rows.append(GalleryRow(c.id, c.prototype, kids, c.count))
    return tuple(rows)


def _clustering(truth: npt.NDArray[np.int64], tested: Sequence[Pair], levels: Sequence[str]) -> tuple[
    dict[str, float], dict[str, float]
]:
    ari, pur = {}, {}
    for k, name in enumerate(levels):
        if name:
            labels = [t[k] for t in tested]
            ari[name] = adjusted_rand_index(truth.tolist(), labels)
            pur[name] = purity(truth.tolist(), labels)
    return ari, pur


def run_task(task: Task) -> RunOutcome:
    """Carry out one run (module level so that a process pool can call it)."""
    s = _structure_set(task.inputs, task.families, task.set_seed, task.generator)
    orders = _orders(task, len(s))
    scores: list[dict[str, float]] = []
    counts: list[tuple[int, int]] = []
    first_test: list[Pair] = []
    gallery: tuple[GalleryRow, ...] = ()
    if task.model == "fuzzy":
        xs = _centred(s)
        art = FuzzyART(rho=task.fuzzy_rho, alpha=0.001, beta=1.0)
        for k, order in enumerate(orders):
            learned: dict[int, Pair] = {i: (None, art.learn(xs[i])) for i in order}
            tested: list[Pair] = [(None, art.recognize(x)) for x in xs]
            sc = choice_scores([learned[i] for i in range(len(s))], tested)
            scores.append({"ga1": float("nan"), "ga2": sc["ga2"], "both": sc["ga2"]})
            counts.append((0, art.n_categories))
            if k == 0:
                first_test = tested
        ari, pur = _clustering(s.labels, first_test, ("", "ga2"))
        return RunOutcome(task, tuple(scores), tuple(counts), ari, pur)

    config = make_config(task.overrides)
    if task.model == "flat":
        config = config.with_overrides({"flat": True})
    net = ARTgrid(config)
    positions: list[float] = []
    perturbed = _perturbed(task.generator)
    founder: dict[int, int] = {}  # Ga2 category -> the input whose sequence it stores
    for k, order in enumerate(orders):
        learned = {}
        for i in order:
            st = s.structures[i]
            r = net.learn(st.grid, st.mto, sequence=list(range(len(st.mto))) if task.positions else None)
            learned[i] = (r.ga1.category, r.ga2.category)
            if r.ga2.created and r.ga2.category is not None:
                founder[r.ga2.category] = i
        tested = []
        for i, st in enumerate(s.structures):
            r = net.recognize(st.grid, st.mto)
            tested.append((r.ga1.category, r.ga2.category))
            if (task.positions and k == 0 and r.recognized and r.ga2.category is not None
                    and founder.get(r.ga2.category) != i
                    and (len(st.objects) != len(s.families[st.family].parts) or not perturbed)):
                positions += _step_distances(r, st.mto, config.ga2.d_max)
        sc = choice_scores([learned[i] for i in range(len(s))], tested)
        if task.model == "flat":
            sc = {"ga1": float("nan"), "ga2": sc["ga2"], "both": sc["ga2"]}
        scores.append(sc)
        counts.append((net.n_ga1, net.n_ga2))
        if k == 0:
            first_test = tested
            if task.gallery:
                gallery = _gallery(net)
    levels = ("", "ga2") if task.model == "flat" else ("ga1", "ga2")
    ari, pur = _clustering(s.labels, first_test, levels)
    return RunOutcome(task, tuple(scores), tuple(counts), ari, pur, gallery, tuple(positions))


def _perturbed(generator: Overrides) -> bool:
    """Whether a generator setting drops or adds blocks."""
    gen = dict(generator)
    return float(gen.get("p_drop", 0.0)) > 0 or float(gen.get("p_add", 0.0)) > 0


def _step_distances(result: ARTgridResult, objects: Sequence[ObjectTuple], d_max: float
                    ) -> list[float]:
    """Distances of the reply's stored steps, in the observation's frame, from the blocks they match."""
    if not result.assembly:
        return []
    dx, dy = result.offset
    steps = MTO(
        np.array([e.type for e in result.assembly], np.int64),
        np.array([(e.x - dx, e.y - dy, e.rotation) for e in result.assembly], np.float64),
        np.ones(len(result.assembly), np.float64),
    )
    _, _, dist = assign(as_objects(objects), steps)
    return [float(d) for d in dist if d < d_max]


def run_tasks(
    tasks: Sequence[Task], workers: int = 2, on_done: Callable[[RunOutcome], None] | None = None
) -> list[RunOutcome]:
    """Run ``tasks`` (in a pool of ``workers`` processes if > 1); outcomes in task order."""
    out: dict[int, RunOutcome] = {}
    # Longest runs first so that the pool's last minutes are not spent on one straggler.
    ranked = sorted(range(len(tasks)), key=lambda i: -tasks[i].inputs * tasks[i].iterations)
    if workers <= 1 or len(tasks) <= 1:
        for i in ranked:
            out[i] = run_task(tasks[i])
            if on_done:
                on_done(out[i])
    else:
        # spawn: a clean interpreter per worker, never a fork of a process with threads running.
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(min(workers, len(tasks), os.cpu_count() or 1)) as pool:
            results = pool.imap_unordered(_indexed, [(i, tasks[i]) for i in ranked])
            for i, outcome in results:
                out[i] = outcome
                if on_done:
                    on_done(outcome)
    return [out[i] for i in range(len(tasks))]


def _indexed(item: tuple[int, Task]) -> tuple[int, RunOutcome]:
    return item[0], run_task(item[1])


def _mean_of(dicts: Sequence[Mapping[str, float]]) -> dict[str, float | None]:
    keys = dicts[0].keys() if dicts else ()
    out: dict[str, float | None] = {}
    for k in keys:
        vals = [d[k] for d in dicts if not np.isnan(d[k])]
        out[k] = float(np.mean(vals)) if vals else None
    return out


def aggregate(outcomes: Sequence[RunOutcome]) -> list[dict[str, Any]]:
    """One entry per (model, set size, CCS): mean scores, count statistics, ARI and purity.

    Counts and scores are those of the first iteration; ``per_run`` keeps every run's values.
    """
    groups: dict[tuple[str, int, bool], list[RunOutcome]] = {}
    for o in outcomes:
        groups.setdefault((o.task.model, o.task.inputs, o.task.ccs), []).append(o)
    entries = []
    for (model, inputs, ccs), runs in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], -kv[0][2])):
        runs = sorted(runs, key=lambda o: o.task.run)
        ga1 = [o.counts[0][0] for o in runs]
        ga2 = [o.counts[0][1] for o in runs]
        entries.append(
            {
                "model": model,
                "inputs": inputs,
                "families": runs[0].task.families,
                "ccs": ccs,
                "runs": len(runs),
                "score": _mean_of([o.scores[0] for o in runs]),
                "categories": {
                    "ga1": summary(ga1),
                    "ga2": summary(ga2),
                    "total": summary([a + b for a, b in zip(ga1, ga2, strict=True)]),
                },
                "ari": _mean_of([o.ari for o in runs]),
                "purity": _mean_of([o.purity for o in runs]),
                "per_run": [
                    {"run": o.task.run, "score": _mean_of([o.scores[0]]), "ga1": o.counts[0][0], "ga2": o.counts[0][1]}
                    for o in runs
                ],
            }
        )
    return entries


def robustness(outcomes: Sequence[RunOutcome]) -> list[dict[str, Any]]:
    """One entry per (set size, registration, clean or perturbed set) of the runs of study "robustness".

    Entries carry mean Ga1/Ga2 counts, mean ARI of Ga1, mean one-iteration scores and, for perturbed sets,
    ``ga2_vs_clean`` (mean Ga2 count over that of the clean set with the same registration) and the step
    positions: how many matched stored steps there were, the share within 2 units, median and 95th percentile.
    """
    groups: dict[tuple[int, str, bool], list[RunOutcome]] = {}
    for o in outcomes:
        if o.task.study == "robustness":
            perturbed = _perturbed(o.task.generator)
            mode: str = make_config(o.task.overrides).registration
            groups.setdefault((o.task.inputs, mode, perturbed), []).append(o)
    entries: list[dict[str, Any]] = []
    for (inputs, registration, perturbed), runs in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][2],
                                                                                          kv[0][1] != "centroid")):
        dist = np.array([d for o in runs for d in o.positions], np.float64)
        entry: dict[str, Any] = {
            "inputs": inputs,
            "families": runs[0].task.families,
            "registration": registration,
            "set": "perturbed" if perturbed else "clean",
            "generator": dict(runs[0].task.generator),
            "runs": len(runs),
            "ga1": float(np.mean([o.counts[0][0] for o in runs])),
            "ga2": float(np.mean([o.counts[0][1] for o in runs])),
            "ari_ga1": float(np.mean([o.ari["ga1"] for o in runs])),
            "score": _mean_of([o.scores[0] for o in runs]),
            "steps": int(dist.size),
            "steps_within_2": float(np.mean(dist <= 2.0)) if dist.size else None,
            "step_median": float(np.median(dist)) if dist.size else None,
            "step_p95": float(np.percentile(dist, 95)) if dist.size else None,
        }
        clean = groups.get((inputs, registration, False))
        if perturbed and clean:
            entry["ga2_vs_clean"] = entry["ga2"] / float(np.mean([o.counts[0][1] for o in clean]))
        entries.append(entry)
    return entries


def iteration_scores(outcomes: Sequence[RunOutcome]) -> dict[int, dict[str, list[float]]]:
    """Per set size, the mean over runs of the scores after each iteration (runs with > 1 iteration)."""
    groups: dict[int, list[RunOutcome]] = {}
    for o in outcomes:
        if o.task.model == "artgrid" and o.task.iterations > 1:
            groups.setdefault(o.task.inputs, []).append(o)
    out: dict[int, dict[str, list[float]]] = {}
    for inputs, runs in sorted(groups.items()):
        n_it = min(len(o.scores) for o in runs)
        out[inputs] = {
            level: [float(np.mean([o.scores[k][level] for o in runs])) for k in range(n_it)]
            for level in ("ga1", "ga2", "both")
        }
        out[inputs]["ga1_count"] = [float(np.mean([o.counts[k][0] for o in runs])) for k in range(n_it)]
        out[inputs]["ga2_count"] = [float(np.mean([o.counts[k][1] for o in runs])) for k in range(n_it)]
    return out


def baseline_rows(entries: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The entries to compare on clustering: ARTgrid without CCS, flat mode and Fuzzy ART."""
    return [e for e in entries if not e["ccs"]]
