"""Core benchmark: time per learn and per recognize of the ARTgrid network (align registration, the
default, and centroid registration) against its flat mode and a classic Fuzzy ART, for memories of
about 10, 100 and 1000 Ga2 categories.

Run as ``python -m service.bench.core [--sizes 10,100,1000] [--repeats 30] [--registration align|centroid|none]
[--json PATH]``.

What it measures, honestly:

- Inputs are synthetic 200 x 200 structures: ``sqrt(N)`` random families of 4-7 axis-aligned
  blocks (the catalog's footprints), each presented as jittered variants (object centres moved
  by a few units, Gaussian sigma 4). The two-level and the flat memories are *learned* through
  ``learn()`` with ``ga2.vigilance = 0.97`` (so most variants found their own Ga2 category) until
  they hold N Ga2 categories; everything else is the default configuration, RAS included. The
  two-level network is built twice: ``two-level`` with ``--registration`` (default align, the
  network's default) and ``centroid`` with centroid registration, each learning its own memory
  from the same stream, so one run compares the two registrations side by side.
- Fuzzy ART gets N categories through ``FuzzyART.from_weights``: row j is the complement-coded
  flattened grid of variant j, exactly what learning N distinct inputs stores (learning them one
  by one would take O(N^2) full-size comparisons and minutes of set-up for nothing measured).
- The two-level memory is timed twice: with its bounded search (what the network runs) and with
  the exhaustive reference search (``exhaustive_search = True``, the previous design: every
  candidate's prototype read, assignments bounded by type counts only), which returns the same
  results.
- ``python-loop`` is the two-level memory again with the bounded search's score loop in Python
  (``level.COMPILED_RUN`` off while it is timed), the previous design of that loop, which returns the same results.
- ``flat`` is the paper's single-level baseline: the flat memory searched exhaustively, every one of
  its categories' prototypes read (what the two-level hierarchy is there to avoid). The same memory
  with the bounded search is ``flat-bounded``: its bounds skip most categories unread, so it shows
  how much of the hierarchy's gain the bounds alone give, but it is not the baseline the paper
  compares with.
- Then each model sees ``repeats`` fresh variants (Fuzzy ART the first ``FUZZY_REPEATS`` = 20 of them): first
  ``recognize`` on each (nothing changes), then ``learn`` on each, applied to a copy of the memory. The models
  take turns per observation, so load from other processes falls on all of them alike; the order of the turns
  rotates from one observation to the next, so that no model always follows the one that has just emptied the
  caches (Fuzzy ART's or the flat search's sweep of its whole memory). Times are per call,
  wall clock (``time.perf_counter``), and include validation, registration and the shadow
  transform. Rendering the inputs is not timed.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from schemas.cli import doc
from schemas.cli import parser as make_parser
from service.artgrid import ARTgrid, ARTgridConfig, FuzzyART, ObjectTuple, level

__all__ = ["main"]

SHAPE = (200, 200)
# Footprints (width, height) of the catalog's blocks at rotation 0, in workspace units.
_FOOTPRINTS = {100: (20, 20), 101: (40, 20), 102: (20, 20), 103: (24, 21)}
Obj = ObjectTuple
EXHAUSTIVE = "exhaustive"  # the two-level memory searched by the reference search
CENTROID = "centroid"  # a two-level memory learned and searched with centroid registration
FLAT_BOUNDED = "flat-bounded"  # the flat memory with the bounded search (``flat`` searches it exhaustively)
PYTHON_LOOP = "python-loop"  # the two-level memory with the bounded search's score loop in Python
MODES = ("two-level", CENTROID, EXHAUSTIVE, "flat", FLAT_BOUNDED, PYTHON_LOOP, "fuzzy-art")
#: Fuzzy ART is timed on at most this many of the observations: about a second a call at 1000 categories, it would
#: otherwise take most of a run with many repeats, and its median is steady long before.
FUZZY_REPEATS = 20
#: The learned memories: mode -> configuration overrides.
BUILT: dict[str, dict[str, Any]] = {"two-level": {}, CENTROID: {"registration": "centroid"}, "flat": {"flat": True}}


@dataclass(frozen=True)
class Row:
    mode: str
    categories: int
    learn_median_ms: float
    learn_p95_ms: float
    recognize_median_ms: float
    recognize_p95_ms: float


def render(objects: Sequence[Obj], shape: tuple[int, int] = SHAPE) -> npt.NDArray[np.float32]:
    """Fill each block's axis-aligned footprint with activity 1 (rotations of 90 swap sides)."""
    grid = np.zeros(shape, np.float32)
    for t, x, y, rot in objects:
        w, h = _FOOTPRINTS[t]
        if round(rot) % 180 == 90:
            w, h = h, w
        r0, r1 = max(0, round(y - h / 2)), min(shape[0], round(y + h / 2))
        c0, c1 = max(0, round(x - w / 2)), min(shape[1], round(x + w / 2))
        grid[r0:r1, c0:c1] = 1.0
    return grid


def _family(rng: np.random.Generator) -> list[Obj]:
    count = int(rng.integers(4, 8))
    types = list(_FOOTPRINTS)
    return [
        (int(types[int(rng.integers(len(types)))]), float(rng.uniform(45, 155)), float(rng.uniform(45, 155)),
         float(rng.choice([0.0, 90.0])))
        for _ in range(count)
    ]


def _variant(family: Sequence[Obj], rng: np.random.Generator) -> list[Obj]:
    return [(t, x + float(rng.normal(0, 4)), y + float(rng.normal(0, 4)), r) for t, x, y, r in family]


class _Stream:
    """Endless jittered variants cycling over ``families`` families."""

    def __init__(self, families: int, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.families = [_family(self.rng) for _ in range(families)]
        self.k = 0

    def next(self) -> tuple[npt.NDArray[np.float32], list[Obj]]:
        objs = _variant(self.families[self.k % len(self.families)], self.rng)
        self.k += 1
        return render(objs), objs


def _build(n: int, overrides: dict[str, Any], seed: int, registration: str = "align") -> ARTgrid:
    cfg = ARTgridConfig().with_overrides({"ga2.vigilance": 0.97, "registration": registration, **overrides})
    net = ARTgrid(cfg)
    stream = _Stream(max(1, round(math.sqrt(n))), seed)
    for _ in range(50 * n):
        if net.n_ga2 >= n:
            break
        grid, objs = stream.next()
        net.learn(grid, objs)
    return net


def _times(fn: Callable[..., Any], items: Sequence[Any], star: bool = False) -> list[float]:
    out = []
    for item in items:
        t0 = time.perf_counter()
        if star:
            fn(*item)
        else:
            fn(item)
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def _python_loop(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` called with the bounded search's score loop in Python (``level.python_loop``)."""
    def call(*args: Any) -> Any:
        with level.python_loop():
            return fn(*args)
    return call


def _turns(i: int) -> tuple[str, ...]:
    """The order the models are timed in on observation ``i``: :data:`MODES` rotated by ``i``.

    Whichever model runs right after Fuzzy ART (which reads its whole ~640 MB memory at 1000 categories) or
    the exhaustive flat search meets cold caches; in a fixed order that was always the two-level network.
    Rotating the start gives every model each place equally often.
    """
    k = i % len(MODES)
    return MODES[k:] + MODES[:k]


def _p95(values: Sequence[float]) -> float:
    return float(np.percentile(np.asarray(values), 95))


def _row(mode: str, categories: int, learn: Sequence[float], recog: Sequence[float]) -> Row:
    return Row(mode, categories, statistics.median(learn), _p95(learn), statistics.median(recog), _p95(recog))


def _fuzzy(n: int, seed: int) -> FuzzyART:
    stream = _Stream(max(1, round(math.sqrt(n))), seed)
    weights = np.empty((n, 2 * SHAPE[0] * SHAPE[1]), np.float64)
    for j in range(n):
        flat_grid = stream.next()[0].ravel().astype(np.float64)
        weights[j] = np.concatenate([flat_grid, 1.0 - flat_grid])
    return FuzzyART.from_weights(weights, rho=0.97, alpha=0.001, beta=0.08)


def run(sizes: Sequence[int], repeats: int, seed: int = 0, out: Callable[[str], None] = print,
        registration: str = "align") -> list[Row]:
    """Build the memories, time them and return one row per (mode, size).

    The models are timed in turn on each observation, the order rotated by one from each observation
    to the next (see :func:`_turns`), so that a change of load on a shared machine affects them alike.
    """
    rows: list[Row] = []
    for n in sizes:
        nets: dict[str, ARTgrid] = {}
        for mode, overrides in BUILT.items():
            t0 = time.perf_counter()
            nets[mode] = _build(n, overrides, seed, registration)
            net = nets[mode]
            out(f"built {mode:9s} memory: {net.n_ga1} Ga1, {net.n_ga2} Ga2 categories from "
                f"{net.n_events} learn events in {time.perf_counter() - t0:.1f} s")
        art = _fuzzy(n, seed)
        probe = _Stream(max(1, round(math.sqrt(n))), seed)  # same families as the memories
        probe.rng = np.random.default_rng(seed + 1)  # fresh jitter
        tests = [probe.next() for _ in range(repeats)]
        nets[EXHAUSTIVE] = nets["two-level"].copy()
        nets[EXHAUSTIVE].exhaustive_search = True
        nets[PYTHON_LOOP] = nets["two-level"].copy()
        nets[FLAT_BOUNDED] = nets["flat"].copy()
        nets["flat"].exhaustive_search = True  # the paper's single-level baseline reads every category
        nets = {mode: nets[mode] for mode in MODES[:-1]}
        learners = {mode: net.copy() for mode, net in nets.items()}
        recog: dict[str, list[float]] = {m: [] for m in MODES}
        learn: dict[str, list[float]] = {m: [] for m in MODES}
        for verb, models, times in (("recognize", nets, recog), ("learn", learners, learn)):
            for i, (grid, objs) in enumerate(tests):
                for mode in _turns(i):
                    if mode == PYTHON_LOOP:
                        times[mode] += _times(_python_loop(getattr(models[mode], verb)), [(grid, objs)], star=True)
                    elif mode != "fuzzy-art":
                        times[mode] += _times(getattr(models[mode], verb), [(grid, objs)], star=True)
                    elif i < FUZZY_REPEATS:
                        times[mode] += _times(getattr(art, verb), [grid])
        for mode in MODES[:-1]:
            rows.append(_row(mode, nets[mode].n_ga2, learn[mode], recog[mode]))
        rows.append(_row("fuzzy-art", n, learn["fuzzy-art"], recog["fuzzy-art"]))
        del art, nets, learners
    return rows


def _report(rows: Sequence[Row], out: Callable[[str], None]) -> None:
    out("")
    out(f"{'mode':12s} {'categories':>10s} {'learn med':>10s} {'learn p95':>10s} {'recog med':>10s} "
        f"{'recog p95':>10s}   (ms)")
    for r in rows:
        out(f"{r.mode:12s} {r.categories:10d} {r.learn_median_ms:10.3f} {r.learn_p95_ms:10.3f} "
            f"{r.recognize_median_ms:10.3f} {r.recognize_p95_ms:10.3f}")
    out("")
    by_size: dict[int, dict[str, Row]] = {}
    size_of: dict[int, int] = {}
    for k, r in enumerate(rows):
        group = k // len(MODES)
        by_size.setdefault(group, {})[r.mode] = r
        if r.mode == "fuzzy-art":
            size_of[group] = r.categories
    for group, modes in by_size.items():
        two = modes.get("two-level")
        if two is None:
            continue
        parts = [f"~{size_of.get(group, two.categories)} categories:"]
        centroid = modes.get(CENTROID)
        if centroid is not None:
            parts.append(
                f"two-level (align) / centroid recognize "
                f"{two.recognize_median_ms / centroid.recognize_median_ms:.2f}x, "
                f"learn {two.learn_median_ms / centroid.learn_median_ms:.2f}x;"
            )
        for other in MODES[2:]:
            o = modes.get(other)
            if o is not None:
                parts.append(
                    f"{other} / two-level recognize {o.recognize_median_ms / two.recognize_median_ms:.1f}x, "
                    f"learn {o.learn_median_ms / two.learn_median_ms:.1f}x;"
                )
        out(" ".join(parts))
    out("(flat: the flat memory searched exhaustively, every category read, the paper's single-level baseline; "
        "flat-bounded: the same memory with the bounded search; python-loop: two-level with the bounded search's "
        "score loop in Python, the previous design)")


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--sizes must be comma-separated integers, got {text!r}") from None
    if not sizes or any(s < 1 for s in sizes):
        raise argparse.ArgumentTypeError(f"--sizes must be positive integers, got {text!r}")
    return sizes


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns the process exit code."""
    parser = make_parser(
        "artgrid bench core", "Time ARTgrid learn/recognize (two-level, flat: exhaustive single level; flat-bounded) "
        "against Fuzzy ART on 200 x 200 inputs."
    )
    parser.add_argument("--sizes", type=_sizes, default=[10, 100, 1000],
                        help=doc("memory sizes in Ga2 categories, comma-separated", default="10,100,1000"))
    parser.add_argument("--repeats", type=_positive, default=30,
                        help=doc("timed calls per model and operation (Fuzzy ART: at most 20)"))
    parser.add_argument("--seed", type=int, default=0, help=doc("seed of the synthetic structures"))
    parser.add_argument("--registration", choices=("align", "centroid", "none"), default="align",
                        help=doc("registration of the two-level, exhaustive and flat memories (the centroid row always "
                                 "uses centroid)"))
    parser.add_argument("--json", metavar="PATH",
                        help=doc("also write the rows as a JSON list to PATH", default="none"))
    args = parser.parse_args(argv)
    rows = run(args.sizes, args.repeats, args.seed, registration=args.registration)
    _report(rows, print)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump([r.__dict__ for r in rows], fh, indent=2)
            fh.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
