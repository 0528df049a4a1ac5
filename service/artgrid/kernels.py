"""Compiled inner loops of the search (numba), with typed Python entry points.

Each kernel is compiled once for fixed argument types when this module is imported (and cached
on disk by numba, so later processes load it), never in the middle of a request. All of them
release the GIL, so recognitions in several threads run on several cores.

Exactness: every activity the network compares is a multiple of 2**-24 in [0, 1] (see
``quantize``), so every partial sum below is an integer times 2**-24 far below 2**53 * 2**-24
and exact in float64. Sums are therefore independent of the order of addition, which is why the
kernels may let the compiler reorder them (``reassoc``, to vectorise) and still return exactly
what ``numpy`` returns for the same sums.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
import numpy.typing as npt

__all__ = ["BLOCK", "align_pick", "block_bounds", "block_shape", "block_sums", "checked_quantize",
           "checked_quantize_shifted", "compass", "intersect_at", "intersect_rows", "intersect_span", "intersect_spans",
           "learned_weights", "nonzero_box", "object_bounds", "pair_checks", "pair_costs", "partial_cut",
           "quantize_into", "score_run", "search_bounds", "shadow", "shadow_into", "spans", "type_bounds", "type_keys",
           "typed_checks", "typed_pairs"]

# Side of the square blocks whose sums bound |I ^ W| before any cell is read: per block,
# sum min(I, W) <= min(sum I, sum W). 8 was the best trade between the bound's tightness and its
# cost in `artgrid bench core`.
BLOCK = 8

_OPTS: dict[str, Any] = {"nogil": True, "cache": True, "boundscheck": False}
#: Pair distances are capped here (see ``mto.pairing``).
FAR = 1e150


def _distances(in_poses: Any, st_poses: Any, dist: Any) -> float:
    """``dist[i, j]``: the distance of input centre ``i`` from stored centre ``j``, capped at :data:`FAR`; returns
    the largest (NaN if one is NaN, -inf if there are none).

    The operations of numpy's vectorised form, element by element: each product, sum and square root is rounded
    once (no contraction into fused multiply-adds), so ``dist`` is bit for bit numpy's.
    """
    top = -np.inf
    nan = False
    for i in range(in_poses.shape[0]):
        for j in range(st_poses.shape[0]):
            dx = in_poses[i, 0] - st_poses[j, 0]
            dy = in_poses[i, 1] - st_poses[j, 1]
            d = np.sqrt(dx * dx + dy * dy)
            if d > FAR:
                d = FAR
            dist[i, j] = d
            if d != d:
                nan = True
            elif d > top:
                top = d
    return np.nan if nan else top


def _pair_costs(in_types: Any, in_poses: Any, st_types: Any, st_poses: Any, dist: Any, cost: Any) -> None:
    n, e = in_types.shape[0], st_types.shape[0]
    top = _dist_k(in_poses, st_poses, dist)
    big = (top + 1.0) * (min(n, e) + 1)
    for i in range(n):
        for j in range(e):
            cost[i, j] = dist[i, j] if in_types[i] == st_types[j] else big


def _typed_pairs(in_types: Any, in_poses: Any, st_types: Any, st_poses: Any, limit: int, dist: Any, rows: Any,
                 cols: Any, near: Any) -> int:
    """``dist`` as ``_pair_costs`` computes it, and the optimal same-type pairing per type by enumeration if it is
    unambiguous (see ``typed_pairs``): its pairs in input order in ``rows``, ``cols`` and ``near`` (their distances).

    Returns the number of pairs, or -1 when a type's pairings are more than ``limit``, a distance is not a number
    or a type's best pairing is not ahead of its second by the margin.
    """
    n, e = in_types.shape[0], st_types.shape[0]
    k = min(n, e)
    top = _dist_k(in_poses, st_poses, dist)
    if top != top:
        return -1
    if top < 0.0:
        top = 0.0
    # The assignment's cross-type price times the pairs: the scale of every sum it compares.
    margin = 1e-8 * (top + 1.0) * (k + 1) * (k + 1)
    m = max(n, e)
    col_of = np.full(n, -1, np.int64)
    done = np.zeros(n, np.bool_)
    ins = np.empty(n, np.int64)
    ents = np.empty(e, np.int64)
    small = np.empty(m, np.int64)
    large = np.empty(m, np.int64)
    choice = np.empty(m, np.int64)
    best_choice = np.empty(m, np.int64)
    used = np.zeros(m, np.bool_)
    for i in range(n):
        if done[i]:
            continue
        t = in_types[i]
        a = 0
        for q in range(i, n):
            if in_types[q] == t:
                ins[a] = q
                a += 1
                done[q] = True
        b = 0
        for j in range(e):
            if st_types[j] == t:
                ents[b] = j
                b += 1
        if b == 0:
            continue
        flip = b < a  # enumerate injections of the smaller side into the larger
        s = b if flip else a
        lg = a if flip else b
        count = 1
        for q in range(s):
            count *= lg - q
            if count > limit:
                return -1
        for q in range(s):
            small[q] = ents[q] if flip else ins[q]
        for q in range(lg):
            large[q] = ins[q] if flip else ents[q]
            used[q] = False
        best = np.inf
        second = np.inf
        level = 0
        choice[0] = -1
        while level >= 0:
            c = choice[level]
            if c >= 0:
                used[c] = False
            c += 1
            while c < lg and used[c]:
                c += 1
            if c == lg:
                choice[level] = -1
                level -= 1
                continue
            choice[level] = c
            used[c] = True
            if level < s - 1:
                level += 1
                choice[level] = -1
                continue
            total = 0.0
            for q in range(s):
                if flip:
                    total += dist[large[choice[q]], small[q]]
                else:
                    total += dist[small[q], large[choice[q]]]
            if total < best:
                second = best
                best = total
                for q in range(s):
                    best_choice[q] = choice[q]
            elif total < second:
                second = total
        if second <= best + margin:
            return -1
        for q in range(s):
            if flip:
                col_of[large[best_choice[q]]] = small[q]
            else:
                col_of[small[q]] = large[best_choice[q]]
    got = 0
    for i in range(n):
        if col_of[i] >= 0:
            rows[got] = i
            cols[got] = col_of[i]
            near[got] = dist[i, col_of[i]]
            got += 1
    return got


def _pair_checks(activity: Any, cols: Any, near: Any, got: int, n: int, d_min: float, d_max: float, total: float,
                 out: Any) -> None:
    """mtoc2, mtoc3, mtoc4 of ``ras.mtoc`` from its ``got`` pairs (entry ``cols[p]`` at distance ``near[p]``, in
    input order) into ``out[1:4]``, with the reference's float operations in its order: each product, quotient
    and sum rounded once (no fused multiply-add), ``max(0.0, x)`` and ``min(1.0, x)`` as Python picks them."""
    span = d_max - d_min
    weight = 0.0
    elastic = 0.0
    matched_act = 0.0
    matched = 0
    for p in range(got):
        a = activity[cols[p]]
        d = near[p]
        weight += a
        x = (d_max - d) / span
        x = x if x > 0.0 else 0.0
        x = x if x < 1.0 else 1.0
        elastic += a * x
        if d < d_max:
            matched += 1
            matched_act += a
    out[1] = elastic / weight if weight > 0.0 else 0.0
    out[2] = matched / n if n != 0 else 0.0
    out[3] = matched_act / total if total > 0.0 else 0.0


def _typed_checks(in_types: Any, in_poses: Any, st_types: Any, st_poses: Any, activity: Any, limit: int,
                  d_min: float, d_max: float, total: float, dist: Any, rows: Any, cols: Any, near: Any,
                  out: Any) -> int:
    """:func:`_typed_pairs` and, when it finds the pairs, their checks (:func:`_pair_checks`) in the same call."""
    got = _typed_k(in_types, in_poses, st_types, st_poses, limit, dist, rows, cols, near)
    if got >= 0:
        _checks_k(activity, cols, near, got, in_types.shape[0], d_min, d_max, total, out)
    return got


def _intersect_rows(weights: Any, rows: Any, grid: Any, r0: int, r1: int, c0: int, c1: int) -> Any:
    out = np.empty(rows.shape[0], np.float64)
    for j in range(rows.shape[0]):
        w = weights[rows[j]]
        acc = 0.0
        for r in range(r0, r1):
            wr = w[r]
            gr = grid[r]
            line = 0.0
            for c in range(c0, c1):
                a = wr[c]
                b = gr[c]
                line += np.float64(a if a < b else b)
            acc += line
        out[j] = acc
    return out


def _intersect_at(sub: Any, grid: Any, r0: int, r1: int, c0: int, c1: int, y: int, x: int) -> float:
    acc = 0.0
    for r in range(r0, r1):
        sr = sub[y + r - r0]
        gr = grid[r]
        line = 0.0
        for c in range(c0, c1):
            a = sr[x + c - c0]
            b = gr[c]
            line += np.float64(a if a < b else b)
        acc += line
    return acc


def _block_sums(grid: Any, r0: int, r1: int, c0: int, c1: int, out: Any) -> None:
    # Each band of up to BLOCK rows is first added column by column (a loop that vectorises), then each block's
    # columns of that sum; exact in any order (see the module docstring), so the same sums as any other order.
    out[:] = 0.0
    w = c1 - c0
    col = np.empty(max(w, 0), np.float64)
    r = r0
    while r < r1:
        br = r // BLOCK
        stop = min(r1, (br + 1) * BLOCK)
        col[:] = 0.0
        for q in range(r, stop):
            line = grid[q, c0:c1]
            for i in range(w):
                col[i] += np.float64(line[i])
        sums = out[br]
        c = c0
        while c < c1:
            bc = c // BLOCK
            end = min(c1, (bc + 1) * BLOCK)
            acc = 0.0
            for i in range(c - c0, end - c0):
                acc += col[i]
            sums[bc] += acc
            c = end
        r = stop


def _block_bounds(blocks: Any, rows: Any, mine: Any, b0: int, b1: int, d0: int, d1: int) -> Any:
    out = np.empty(rows.shape[0], np.float64)
    for j in range(rows.shape[0]):
        w = blocks[rows[j]]
        acc = 0.0
        for r in range(b0, b1):
            for c in range(d0, d1):
                a = w[r, c]
                b = mine[r, c]
                acc += a if a < b else b
        out[j] = acc
    return out


def _search_bounds(blocks: Any, norms: Any, rows: Any, grid: Any, r0: int, r1: int, c0: int, c1: int, norm: float,
                   checks: Any, v: Any, limit: float, objects: bool, mine: Any, out: Any) -> None:
    """``_Bounded``'s bounds of its candidates ``rows`` in one pass (see ``level.search_bounds_reference``, the numpy
    form): into ``out`` the rows |I ^ W| bound from block sums, |W|, m bound, the RAS gain bound ``limit r`` and the
    m' bound, each element with the numpy form's operations in its order (no fused multiply-add), so bit for bit
    the same. ``checks`` is ``object_bounds``' answer when ``objects``; ``mine`` is room for the block sums."""
    _blocks(grid, r0, r1, c0, c1, mine)
    top = _bounds(blocks, rows, mine, r0 // BLOCK, (r1 - 1) // BLOCK + 1, c0 // BLOCK, (c1 - 1) // BLOCK + 1)
    for j in range(rows.shape[0]):
        t = top[j]
        w = norms[rows[j]]
        m = t / ((norm + w) - t)
        out[0, j] = t
        out[1, j] = w
        out[2, j] = m
        if objects:
            r = v[0] * (2.0 * checks[j, 0] - 1.0)
            for i in range(1, 4):
                vi = v[i]
                r = r + (vi * (2.0 * checks[j, i] - 1.0) if vi >= 0 else abs(vi))
            g = limit * r
            out[3, j] = g
            out[4, j] = (m + g * (1.0 - m)) + 1e-9
        else:
            out[3, j] = 0.0
            out[4, j] = m


def _insert(buf: Any, size: int, value: float) -> None:
    """Insert ``value`` into the ascending ``buf[:size]`` (a handful of entries)."""
    i = size
    while i > 0 and buf[i - 1] > value:
        buf[i] = buf[i - 1]
        i -= 1
    buf[i] = value


def _object_bounds(types: Any, xs: Any, ys: Any, acts: Any, counts: Any, totals: Any, type_act: Any, rows: Any,
                   in_types: Any, in_x: Any, in_y: Any, kinds: Any, kind_counts: Any, kind_cols: Any,
                   d_min: float, d_max: float, out: Any) -> None:
    n = in_types.shape[0]
    width = types.shape[1]
    span = d_max - d_min
    # Distances are compared with a margin so that a last-bit difference from the exact
    # assignment's arithmetic can only loosen the bound.
    reach = d_max * (1.0 + 1e-12) + 1e-12
    near_in = np.zeros(n, np.bool_)
    near_e = np.zeros(width, np.bool_)
    best = np.zeros(width, np.float64)
    all_act = np.zeros(width + 1, np.float64)
    gains = np.zeros(width + 1, np.float64)
    near_act = np.zeros(width + 1, np.float64)
    for j in range(rows.shape[0]):
        row = rows[j]
        e = counts[row]
        total = totals[row]
        # mtoc1, exactly as the vectorised type count computes it (same operations, same order).
        inter = 0.0
        for t in range(kinds.shape[0]):
            col = kind_cols[t]
            if col >= 0:
                a = type_act[row, col]
                c = np.float64(kind_counts[t])
                inter += c if c < a else a
        out[j, 0] = inter / max(np.float64(n), total)
        for i in range(n):
            near_in[i] = False
        for q in range(e):
            near_e[q] = False
            best[q] = 0.0
        for i in range(n):
            for q in range(e):
                if types[row, q] != in_types[i]:
                    continue
                dx = in_x[i] - xs[row, q]
                dy = in_y[i] - ys[row, q]
                d = np.sqrt(dx * dx + dy * dy)
                if d < reach:
                    near_in[i] = True
                    near_e[q] = True
                el = (d_max - d) / span
                if el > 1.0:
                    el = 1.0
                if el > best[q]:
                    best[q] = el
        pairs = 0
        matched = 0
        matched_act = 0.0
        den = 0.0
        num = 0.0
        for t in range(kinds.shape[0]):
            kind = kinds[t]
            a_in = 0
            for i in range(n):
                if in_types[i] == kind and near_in[i]:
                    a_in += 1
            e_t = 0
            b_t = 0
            for q in range(e):
                if types[row, q] == kind:
                    _ins(all_act, e_t, acts[row, q])
                    _ins(gains, e_t, acts[row, q] * best[q])
                    e_t += 1
                    if near_e[q]:
                        _ins(near_act, b_t, acts[row, q])
                        b_t += 1
            p_t = min(kind_counts[t], e_t)
            if p_t == 0:
                continue
            pairs += p_t
            k_t = min(a_in, b_t)
            matched += k_t
            for u in range(k_t):
                matched_act += near_act[b_t - 1 - u]
            for u in range(p_t):
                den += all_act[u]
                num += gains[e_t - 1 - u]
        if pairs == 0:
            out[j, 1] = 0.0
        elif den > 0.0:
            out[j, 1] = min(1.0, num / den)
        else:
            out[j, 1] = 1.0
        out[j, 2] = matched / n if n > 0 else 0.0
        out[j, 3] = min(1.0, matched_act / total) if total > 0.0 else 0.0


def _spans(grid: Any, r0: int, r1: int, c0: int, c1: int) -> Any:
    # One pass into room for the most runs a row can hold, then the runs found are copied out. Each row is first
    # flagged, a byte per cell edge (1 where a run starts or ends: the cell's "nonzero" differs from its left
    # neighbour's, the cells beyond the row taken as zero; a loop that vectorises), then the flags are read eight at
    # a time as 64-bit words, and a word of none is passed over whole. Against a scan cell by cell, 10-11 us against
    # 18-19 us on the service bench's shadowed inputs (boxes of about 124 x 127 cells, a third of them set).
    w = max(0, c1 - c0)
    most = max(0, r1 - r0) * ((w + 1) // 2)
    buf = np.empty((most, 3), np.int64)
    if w == 0:
        return buf
    count = w // 8 + 1
    edges = np.zeros(count * 8, np.uint8)  # bytes w + 1 on stay 0
    words = edges.view(np.uint64)
    k = 0
    for r in range(r0, r1):
        line = grid[r, c0:c1]
        edges[0] = line[0] != 0.0
        for c in range(1, w):
            edges[c] = (line[c] != 0.0) != (line[c - 1] != 0.0)
        edges[w] = line[w - 1] != 0.0
        opened = False
        for i in range(count):
            if words[i] == 0:
                continue
            for c in range(i * 8, i * 8 + 8):
                if edges[c]:
                    if opened:
                        buf[k, 2] = c0 + c
                        k += 1
                    else:
                        buf[k, 0] = r
                        buf[k, 1] = c0 + c
                    opened = not opened
    return buf[:k].copy()


def _span_sum(weight: Any, grid: Any, runs: Any, dx: int, dy: int) -> float:
    """sum of min(weight[r + dy, c + dx], grid[r, c]) over the runs, weight taken as 0 beyond its edges.

    The inner loop walks two row slices with a non-negative index: indexing ``wr[c + dx]`` directly would
    make numba guard every access against negative (wrap-around) indices, which keeps it from vectorising
    (about 5x slower).
    """
    rows = weight.shape[0]
    cols = weight.shape[1]
    acc = 0.0
    for k in range(runs.shape[0]):
        r = runs[k, 0]
        rr = r + dy
        if rr < 0 or rr >= rows:
            continue
        a = runs[k, 1]
        b = runs[k, 2]
        if a + dx < 0:
            a = -dx
        if b + dx > cols:
            b = cols - dx
        if a >= b:
            continue
        wv = weight[rr, a + dx:b + dx]
        gv = grid[r, a:b]
        line = 0.0
        for i in range(b - a):
            u = wv[i]
            v = gv[i]
            line += np.float64(u if u < v else v)
        acc += line
    return acc


def _span_sums4(weight: Any, grid: Any, runs: Any, dxs: Any, dys: Any, out: Any) -> None:
    """:func:`_span_sum` at the four shifts ``(dxs[q], dys[q])`` in one pass over the runs, into ``out[q]``.

    Every run must stay on the grid at each of the shifts. Each input row is read once for the four (about a
    tenth less time for the compass search than four passes); each sum is the exact sum :func:`_span_sum`
    gives.
    """
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    for k in range(runs.shape[0]):
        r = runs[k, 0]
        a = runs[k, 1]
        b = runs[k, 2]
        gv = grid[r, a:b]
        w0 = weight[r + dys[0], a + dxs[0]:b + dxs[0]]
        w1 = weight[r + dys[1], a + dxs[1]:b + dxs[1]]
        w2 = weight[r + dys[2], a + dxs[2]:b + dxs[2]]
        w3 = weight[r + dys[3], a + dxs[3]:b + dxs[3]]
        l0 = 0.0
        l1 = 0.0
        l2 = 0.0
        l3 = 0.0
        for i in range(b - a):
            v = gv[i]
            u = w0[i]
            l0 += np.float64(u if u < v else v)
            u = w1[i]
            l1 += np.float64(u if u < v else v)
            u = w2[i]
            l2 += np.float64(u if u < v else v)
            u = w3[i]
            l3 += np.float64(u if u < v else v)
        a0 += l0
        a1 += l1
        a2 += l2
        a3 += l3
    out[0] = a0
    out[1] = a1
    out[2] = a2
    out[3] = a3


def _span_kept(grid: Any, runs: Any, dx: int, dy: int) -> float:
    """|I| of the runs' cells that stay on the grid when moved by (dx, dy)."""
    rows = grid.shape[0]
    cols = grid.shape[1]
    acc = 0.0
    for k in range(runs.shape[0]):
        r = runs[k, 0]
        if r + dy < 0 or r + dy >= rows:
            continue
        a = runs[k, 1]
        b = runs[k, 2]
        if a + dx < 0:
            a = -dx
        if b + dx > cols:
            b = cols - dx
        if a >= b:
            continue
        gv = grid[r, a:b]
        line = 0.0
        for i in range(b - a):
            line += np.float64(gv[i])
        acc += line
    return acc


def _intersect_spans(weights: Any, rows: Any, grid: Any, runs: Any) -> Any:
    out = np.empty(rows.shape[0], np.float64)
    for j in range(rows.shape[0]):
        out[j] = _ssum(weights[rows[j]], grid, runs, 0, 0)
    return out


def _compass(weight: Any, weight_norm: float, grid: Any, runs: Any, norm: float, x0: int, x1: int, y0: int,
             y1: int, sx: int, sy: int, start_inter: float, inside: bool, steps: Any, moves: Any) -> Any:
    """The compass search of ``alignment.best_shift`` in one call; returns (dx, dy, |I ^ W|, |I| kept)."""
    nx = x1 - x0 + 1
    ny = y1 - y0 + 1
    seen = np.zeros((ny, nx), np.bool_)
    m_at = np.zeros((ny, nx), np.float64)
    i_at = np.zeros((ny, nx), np.float64)
    k_at = np.zeros((ny, nx), np.float64)
    if start_inter >= 0.0:
        kept = norm
        union = kept + weight_norm - start_inter
        seen[sy - y0, sx - x0] = True
        m_at[sy - y0, sx - x0] = (start_inter / union if union > 0 else 1.0) if kept > 0 else 0.0
        i_at[sy - y0, sx - x0] = start_inter
        k_at[sy - y0, sx - x0] = kept
    hx = sx
    hy = sy
    dxs = np.zeros(4, np.int64)
    dys = np.zeros(4, np.int64)
    sums = np.zeros(4, np.float64)
    for s in range(steps.shape[0] + 1):
        step = 0 if s == 0 else steps[s - 1]
        while True:
            moved = False
            bx = hx
            by = hy
            if inside and s > 0 and moves.shape[0] <= 4:
                # The neighbours not seen yet in one pass over the runs (up to four; a shorter list is padded
                # with its first shift, read and not kept): the same exact sums, and with every run on the grid
                # at every shift of the window, |I| kept is ``norm`` at each. The comparisons below then find
                # them seen, in the same order as before.
                n = 0
                for q in range(moves.shape[0]):
                    cx = hx + moves[q, 0] * step
                    cy = hy + moves[q, 1] * step
                    if cx < x0 or cx > x1 or cy < y0 or cy > y1 or seen[cy - y0, cx - x0]:
                        continue
                    dxs[n] = cx
                    dys[n] = cy
                    n += 1
                if n == 1:
                    sums[0] = _ssum(weight, grid, runs, dxs[0], dys[0])
                elif n > 1:
                    for p in range(n, 4):
                        dxs[p] = dxs[0]
                        dys[p] = dys[0]
                    _sums4(weight, grid, runs, dxs, dys, sums)
                for p in range(n):
                    iy = dys[p] - y0
                    ix = dxs[p] - x0
                    inter = sums[p]
                    union = norm + weight_norm - inter
                    seen[iy, ix] = True
                    m_at[iy, ix] = (inter / union if union > 0 else 1.0) if norm > 0 else 0.0
                    i_at[iy, ix] = inter
                    k_at[iy, ix] = norm
            for q in range(1 if s == 0 else moves.shape[0]):
                cx = hx + (moves[q, 0] * step if s > 0 else 0)
                cy = hy + (moves[q, 1] * step if s > 0 else 0)
                if cx < x0 or cx > x1 or cy < y0 or cy > y1:
                    continue
                iy = cy - y0
                ix = cx - x0
                if not seen[iy, ix]:
                    inter = _ssum(weight, grid, runs, cx, cy)
                    kept = norm if inside else _skept(grid, runs, cx, cy)
                    union = kept + weight_norm - inter
                    seen[iy, ix] = True
                    m_at[iy, ix] = (inter / union if union > 0 else 1.0) if kept > 0 else 0.0
                    i_at[iy, ix] = inter
                    k_at[iy, ix] = kept
                if s > 0 and m_at[iy, ix] > m_at[by - y0, bx - x0]:
                    bx = cx
                    by = cy
                    moved = True
            if s == 0 or not moved:
                break
            hx = bx
            hy = by
    out = np.empty(4, np.float64)
    out[0] = hx
    out[1] = hy
    out[2] = i_at[hy - y0, hx - x0]
    out[3] = k_at[hy - y0, hx - x0]
    return out


def _align_pick(weights: Any, rows: Any, first_top: Any, r_type: Any, norms: Any, fuzzy: bool, alpha: float,
                limit: float, grid: Any, runs: Any, norm: float, want: int, x0: int, x1: int, y0: int, y1: int,
                inside: bool, steps: Any, moves: Any, read: Any, picked: Any) -> Any:
    """The candidates ``level._Bounded.align`` aligns, chosen and aligned in one call (its Python form, step by step).

    Candidates are visited in the order of ``np.lexsort((rows, -first_top))`` (``first_top`` falling, ties by row);
    each is read at (0, 0) (|I ^ W| into ``read[i] = (k, |I ^ W|)``) and enters a list of the ``want`` best by its
    key ``first`` (the choice value, or m' bounded by ``r_type``), ties by row, until the next one's ``first_top``
    falls below the last kept key. Each kept candidate is then aligned by the compass search from (0, 0):
    ``picked[q] = (k, dx, dy, |I ^ W|, |I| kept)``, best key first. Returns (candidates read, candidates kept).
    """
    n = rows.shape[0]
    visited = np.zeros(n, np.bool_)
    keep_k = np.zeros(max(want, 1), np.int64)
    keep_key = np.zeros(max(want, 1), np.float64)  # -first, rising
    start = np.zeros(max(want, 1), np.float64)
    kept = 0
    seen = 0
    for _ in range(n):
        k = -1
        for j in range(n):
            if visited[j]:
                continue
            if k < 0 or first_top[j] > first_top[k] or (first_top[j] == first_top[k] and rows[j] < rows[k]):
                k = j
        visited[k] = True
        if kept == want and first_top[k] < -keep_key[kept - 1]:
            break
        inter = _ssum(weights[rows[k]], grid, runs, 0, 0)
        read[seen, 0] = k
        read[seen, 1] = inter
        seen += 1
        nk = norms[k]
        if fuzzy:
            first = inter / (alpha + nk)
        else:
            m0 = inter / (norm + nk - inter)
            first = m0 + limit * r_type[k] * (1.0 - m0)
        key = -first
        pos = kept
        while pos > 0 and (keep_key[pos - 1] > key or (keep_key[pos - 1] == key and rows[keep_k[pos - 1]] > rows[k])):
            pos -= 1
        if pos >= want:
            continue
        last = kept if kept < want else want - 1
        for q in range(last, pos, -1):
            keep_k[q] = keep_k[q - 1]
            keep_key[q] = keep_key[q - 1]
            start[q] = start[q - 1]
        keep_k[pos] = k
        keep_key[pos] = key
        start[pos] = inter
        if kept < want:
            kept += 1
    for q in range(kept):
        k = keep_k[q]
        got = _compass_k(weights[rows[k]], norms[k], grid, runs, norm, x0, x1, y0, y1, 0, 0, start[q], inside,
                         steps, moves)
        picked[q, 0] = k
        picked[q, 1] = got[0]
        picked[q, 2] = got[1]
        picked[q, 3] = got[2]
        picked[q, 4] = got[3]
    out = np.empty(2, np.int64)
    out[0] = seen
    out[1] = kept
    return out


def _score_run(weights: Any, rows: Any, bound: Any, gain_top: Any, norms: Any, grid: Any, runs: Any, norm: float,
               known_k: Any, known: Any, in_types: Any, in_poses: Any, shift_k: Any, shifts: Any, share: Any,
               obj_types: Any, obj_x: Any, obj_y: Any, obj_act: Any, obj_count: Any, act_total: Any, d_min: float,
               d_max: float, v: Any, limit: float, pairings: int, start: int, given: Any, order: Any, best: Any,
               paired: Any, near: Any, state: Any) -> int:
    """The score-mode loop of ``level._Bounded.run`` (its Python form, ``_Bounded.run_python``, step by step).

    Candidates are taken by falling ``bound``, in the order a first call (``start`` 0) writes into ``order``, from
    position ``start``. The Python form breaks ties by row; here they stay in candidate order, which reports the
    same candidates: a candidate is passed over only when its bound is below the last reported m' (strictly), so
    the reported ones are the best by (-m', row) of all in either order.

    Candidate ``known_k[j]`` was already read: ``known[j]`` is its ``(|I ^ W|, m)``, m < 0 where it was read at
    (0, 0) (m is derived from |I ^ W| and m' bounded with it), else it was aligned and m' is not bounded.
    Candidate ``shift_k[j]`` is scored at shift ``shifts[j]`` (its objects moved by it, as ``Objects.shifted``
    moves them). A candidate scored exactly enters ``best`` (rows ``(k, m, gain, m')``, best first, ``state[0]`` of
    them, at most ``best.shape[0]``) with the pairs its assignment found in ``paired[slot]`` (rows ``(input,
    entry)``) and ``near[slot]`` (their distances), ``state[1 + slot]`` of them (-1: none kept). The checks are
    those of ``ras.mtoc_compiled`` and the gain that of ``ras.adapted``, in their float operations and order.

    Returns -1 when the search is done, or the position of a candidate whose per-type pairing is ambiguous
    (``typed_pairs`` declines): the caller finds its checks with the general assignment and calls again from
    that position with them in ``given`` (``given[0]`` 1, ``given[1:4]`` mtoc2..mtoc4).
    """
    n = rows.shape[0]
    if start == 0:
        order[:] = np.argsort(-bound, kind="mergesort")
    inter_of = np.full(n, -1.0)
    m_of = np.full(n, -1.0)
    for j in range(known_k.shape[0]):
        inter_of[known_k[j]] = known[j, 0]
        m_of[known_k[j]] = known[j, 1]
    moved = np.full(n, -1)
    for j in range(shift_k.shape[0]):
        moved[shift_k[j]] = j
    want = best.shape[0]
    n_in = in_types.shape[0]
    with_objects = n_in > 0
    width = obj_types.shape[1]
    st_poses = np.zeros((max(width, 1), 3), np.float64)
    seen = np.empty((n_in, 3), np.float64)
    rws = np.empty(n_in, np.int64)
    cls = np.empty(n_in, np.int64)
    nr = np.empty(n_in, np.float64)
    out = np.zeros(4, np.float64)
    for p in range(start, n):
        k = order[p]
        kept = state[0]
        full = kept == want
        if full and bound[k] < best[kept - 1, 3]:
            break
        row = rows[k]
        inter = inter_of[k]
        if inter < 0.0:
            inter = _ssum(weights[row], grid, runs, 0, 0)
        if m_of[k] < 0.0:
            mk = inter / (norm + norms[k] - inter)
            tighter = mk + gain_top[k] * (1.0 - mk) + 1e-9 if with_objects else mk
        else:
            mk = m_of[k]
            tighter = 2.0  # above any m': evaluated exactly (``level._UNBOUNDED``)
        if full and tighter < best[kept - 1, 3]:
            continue
        got = -1
        if with_objects:
            if p == start and given[0] == 1.0:
                out[1] = given[1]
                out[2] = given[2]
                out[3] = given[3]
            else:
                e = obj_count[row]
                if e == 0:
                    got = 0
                    out[1] = 0.0
                    out[2] = 0.0
                    out[3] = 0.0
                else:
                    for j in range(e):
                        st_poses[j, 0] = obj_x[row, j]
                        st_poses[j, 1] = obj_y[row, j]
                    q = moved[k]
                    for i in range(n_in):
                        seen[i, 0] = in_poses[i, 0] if q < 0 else in_poses[i, 0] + np.float64(shifts[q, 0])
                        seen[i, 1] = in_poses[i, 1] if q < 0 else in_poses[i, 1] + np.float64(shifts[q, 1])
                        seen[i, 2] = in_poses[i, 2]
                    dist = np.empty((n_in, e), np.float64)
                    got = _typed_checks_k(in_types, seen, obj_types[row, :e], st_poses[:e], obj_act[row, :e],
                                          pairings, d_min, d_max, act_total[row], dist, rws, cls, nr, out)
                    if got < 0:
                        return p
            r = 0.0
            r += v[0] * (2.0 * share[k] - 1.0)
            r += v[1] * (2.0 * out[1] - 1.0)
            r += v[2] * (2.0 * out[2] - 1.0)
            r += v[3] * (2.0 * out[3] - 1.0)
            gain = limit * r * (1.0 - mk)
            score = mk + gain
        else:
            gain = 0.0
            score = mk
        # Into the ranking by (-m', row), keeping the best ``want``.
        pos = kept
        while pos > 0 and (best[pos - 1, 3] < score
                           or (best[pos - 1, 3] == score and rows[int(best[pos - 1, 0])] > row)):
            pos -= 1
        if pos >= want:
            continue
        last = kept if kept < want else want - 1
        for q in range(last, pos, -1):
            best[q, 0] = best[q - 1, 0]
            best[q, 1] = best[q - 1, 1]
            best[q, 2] = best[q - 1, 2]
            best[q, 3] = best[q - 1, 3]
            state[1 + q] = state[q]
            for i in range(max(state[q], 0)):
                paired[q, i, 0] = paired[q - 1, i, 0]
                paired[q, i, 1] = paired[q - 1, i, 1]
                near[q, i] = near[q - 1, i]
        best[pos, 0] = k
        best[pos, 1] = mk
        best[pos, 2] = gain
        best[pos, 3] = score
        state[1 + pos] = got
        for i in range(max(got, 0)):
            paired[pos, i, 0] = rws[i]
            paired[pos, i, 1] = cls[i]
            near[pos, i] = nr[i]
        if kept < want:
            state[0] = kept + 1
    return -1


def _cut_mask(region: Any, lone: Any, kept: Any, reach2: float, mask: Any) -> None:
    """``mask[i, j]`` (region r0..r1 x c0..c1): the cell centre's squared distance to the nearest ``lone`` centre
    is below ``reach2`` and below that to the nearest ``kept`` centre.

    Each squared distance is rounded as numpy rounds ``(x - cx) ** 2 + (y - cy) ** 2`` (the row's
    ``(y - cy) ** 2`` once, as numpy's broadcast computes it once); compiled without fast-math flags, so the
    comparisons are numpy's.
    """
    r0 = region[0]
    c0 = region[2]
    w = mask.shape[1]
    xs = np.empty(w, np.float64)
    for j in range(w):
        xs[j] = (c0 + j) + 0.5
    near = np.empty(w, np.float64)
    other = np.empty(w, np.float64)
    for i in range(mask.shape[0]):
        y = (r0 + i) + 0.5
        _nearest_k(near, lone, xs, y)
        _nearest_k(other, kept, xs, y)
        for j in range(w):
            mask[i, j] = near[j] < reach2 and near[j] < other[j]


def _nearest(out: Any, centres: Any, xs: Any, y: float) -> None:
    """``out[j]``: the squared distance from (``xs[j]``, ``y``) to the nearest of ``centres`` (inf if none)."""
    out[:] = np.inf
    for q in range(centres.shape[0]):
        cx = centres[q, 0]
        dy = y - centres[q, 1]
        dy2 = dy * dy
        for j in range(xs.shape[0]):
            dx = xs[j] - cx
            d = dx * dx + dy2
            out[j] = d if d < out[j] else out[j]


def _cut_sums(weight: Any, grid: Any, box: Any, region: Any, mask: Any, out: Any) -> None:
    """Into ``out``: the cells of ``mask`` set, sum min(W, I) over ``box``, and over the cells of ``mask`` (at
    ``region``'s corner) sum min(W, I), sum I and sum W (exact in any order, see the module docstring)."""
    r0 = region[0]
    c0 = region[2]
    count = 0
    cut_inter = 0.0
    cut_i = 0.0
    cut_w = 0.0
    for i in range(mask.shape[0]):
        wr = weight[r0 + i, c0:c0 + mask.shape[1]]
        gr = grid[r0 + i, c0:c0 + mask.shape[1]]
        mr = mask[i]
        for j in range(mask.shape[1]):
            on = mr[j]
            u = np.float64(wr[j]) if on else 0.0
            v = np.float64(gr[j]) if on else 0.0
            count += 1 if on else 0
            cut_inter += u if u < v else v
            cut_i += v
            cut_w += u
    inter = 0.0
    for r in range(box[0], box[1]):
        wr = weight[r, box[2]:box[3]]
        gr = grid[r, box[2]:box[3]]
        line = 0.0
        for c in range(box[3] - box[2]):
            u = wr[c]
            v = gr[c]
            line += np.float64(u if u < v else v)
        inter += line
    out[0] = count
    out[1] = inter
    out[2] = cut_inter
    out[3] = cut_i
    out[4] = cut_w


def _flagged(flags: Any) -> tuple[int, int]:
    """The first set flag of ``flags`` and one past the last (at least one must be set)."""
    first = 0
    while not flags[first]:
        first += 1
    end = flags.shape[0]
    while not flags[end - 1]:
        end -= 1
    return first, end


def _row_total(line: Any) -> float:
    """The float64 sum of a row of multiples of 2**-24 (exact in any order: compiled to reorder and vectorise)."""
    acc = 0.0
    for c in range(line.shape[0]):
        acc += np.float64(line[c])
    return acc


def _shadow(window: Any, coeffs: Any, r0: int, c0: int, out: Any, stats: Any) -> None:
    """The shadow transforms of ``window`` for several levels at once (see ``shadow.shadow_transforms``).

    ``coeffs[s, d]`` is level ``s``'s float32 ``b(d)`` (0 where ``d >= l_max``); ``out[s]`` receives its
    quantised transform with the window's corner at (``r0``, ``c0``) (the rest of ``out`` is left as it is), and
    ``stats[s]`` the support box of the transform in ``out``'s coordinates (all -1 if it is zero) and its sum
    (exact in float64 in any order, see the module docstring). The grey dilations by the cross (zero beyond the
    window) are computed one radius at a time, each row raising the halos of that row as soon as it is made; max
    and the float32 products are exact operations, so the result is bit for bit that of ``cv2.dilate`` followed
    by ``numpy``'s maximum, where and rint.

    Each max is a select in a fixed order, ``a if a > v else v`` (the first of equals kept, as a conditional
    update keeps it), so the row loops vectorise. A neighbour beyond the window is zero and the values are >= 0:
    taking the cell itself there instead changes no select.

    The window's values must be finite and in [0, 1] (``shadow.shadow_transforms`` checks them). The halos are
    raised on their int32 bit patterns. Raised as floats, a select stored back into the cell it read
    (``h = u if u > h else h``), the loop compiled to masked vector stores, which ran at 0.57 ns a cell on the
    development machine's EPYC against 0.1 ns for this integer max (the same loops timed alone). It is the same max:
    a halo starts at +0.0 and only rises, the products are >= +0.0 or -0.0 (from a -0.0 cell), the bit patterns of
    floats >= +0.0 order as the floats do, and -0.0's is the least int32, so it never replaces a halo, as ``u > g``
    with ``g`` = +0.0 never lets it.
    """
    h = window.shape[0]
    w = window.shape[1]
    levels = coeffs.shape[0]
    reach = coeffs.shape[1] - 1
    cur = window.copy()
    nxt = np.empty_like(window)
    halo = np.zeros((levels, h, w), np.float32)
    halo_bits = halo.view(np.int32)
    product = np.empty(w, np.float32)
    product_bits = product.view(np.int32)
    last = w - 1
    for d in range(1, reach + 1):
        for r in range(h):
            ra = r - 1 if r > 0 else r
            rb = r + 1 if r + 1 < h else r
            # The first and last columns on their own, the inner ones in a loop without edge tests.
            for c in (0, last):
                cl = c - 1 if c > 0 else c
                cr = c + 1 if c < last else c
                v = cur[r, c]
                a = cur[ra, c]
                v = a if a > v else v
                a = cur[rb, c]
                v = a if a > v else v
                a = cur[r, cl]
                v = a if a > v else v
                a = cur[r, cr]
                nxt[r, c] = a if a > v else v
            for c in range(1, last):
                v = cur[r, c]
                a = cur[ra, c]
                v = a if a > v else v
                a = cur[rb, c]
                v = a if a > v else v
                a = cur[r, c - 1]
                v = a if a > v else v
                a = cur[r, c + 1]
                nxt[r, c] = a if a > v else v
            for s in range(levels):
                b = coeffs[s, d]
                if b != 0.0:
                    for c in range(w):
                        product[c] = b * nxt[r, c]
                    for c in range(w):
                        u = product_bits[c]
                        g = halo_bits[s, r, c]
                        halo_bits[s, r, c] = u if u > g else g
        cur, nxt = nxt, cur
    scale = np.float32(2.0**24)
    # The box's columns: a flag per column of the window, set where a row wrote a nonzero cell, read once per level
    # (scanning each nonzero row from both ends for its first and last nonzero cell cost a tenth of the pass).
    written = np.zeros(w, np.bool_)
    for s in range(levels):
        os = out[s]
        b0 = -1
        b1 = -1
        total = 0.0
        for c in range(w):
            written[c] = False
        for r in range(h):
            dst = os[r0 + r, c0:c0 + w]
            for c in range(w):
                v = window[r, c]
                v = halo[s, r, c] if v == 0.0 else v
                q = np.float32(np.rint(v * scale)) / scale
                dst[c] = q
                written[c] = written[c] | (q != 0.0)
            line = _total_k(dst)
            if line > 0.0:  # the values are >= 0: some cell of the row is nonzero
                if b0 < 0:
                    b0 = r
                b1 = r + 1
                total += line
        if b0 < 0:
            stats[s, 0] = stats[s, 1] = stats[s, 2] = stats[s, 3] = -1.0
        else:
            d0, d1 = _flagged_k(written)
            stats[s, 0] = r0 + b0
            stats[s, 1] = r0 + b1
            stats[s, 2] = c0 + d0
            stats[s, 3] = c0 + d1
        stats[s, 4] = total


def _checked_quantize(src: Any, out: Any) -> int:
    """``quantize(float32(src))`` into ``out`` in one pass; 0 if every value is finite in [0, 1] and one is
    nonzero, else 1 (the caller's slow path names the problem). Each cell: the float32 conversion, a product
    and a quotient by a power of two (exact) and ``rint`` (half to even), as numpy computes them. The checks are
    boolean and/or reductions (no branch, no 64-bit count: see :func:`_checked_quantize_shifted`), so the loop
    vectorises on float32 lanes."""
    scale = np.float32(2.0**24)
    rows, cols = src.shape
    ok = True
    nonzero = False
    for r in range(rows):
        for c in range(cols):
            v = src[r, c]
            ok = ok & (v >= 0.0) & (v <= 1.0)  # False for NaN too
            q = np.float32(np.rint(np.float32(v) * scale)) / scale
            out[r, c] = q
            nonzero = nonzero | (q != 0.0)
    return 0 if ok and nonzero else 1


def _quantize_rows(src: Any, out: Any) -> int:
    """``quantize(src)`` of a float32 stack of rows into ``out`` in one pass; 0 if every value is finite in [0, 1]
    (all zero or not), else 1. The operations of :func:`_checked_quantize`, cell for cell."""
    scale = np.float32(2.0**24)
    ok = True
    for r in range(src.shape[0]):
        for c in range(src.shape[1]):
            v = src[r, c]
            ok = ok & (v >= 0.0) & (v <= 1.0)  # False for NaN too
            out[r, c] = np.float32(np.rint(v * scale)) / scale
    return 0 if ok else 1


def _quantize_check(src: Any, a: int, b: int) -> tuple[bool, bool]:
    """The cells ``a:b`` of a source row, quantised and discarded: (all finite in [0, 1], one nonzero)."""
    scale = np.float32(2.0**24)
    ok = True
    nonzero = False
    for c in range(a, b):
        v = src[c]
        ok = ok & (v >= 0.0) & (v <= 1.0)  # False for NaN too
        q = np.float32(np.rint(np.float32(v) * scale)) / scale
        nonzero = nonzero | (q != 0.0)
    return ok, nonzero


def _checked_quantize_shifted(src: Any, dx: int, dy: int, out: Any, box: Any) -> int:
    """:func:`_checked_quantize` of ``src`` written moved by ``dx`` columns and ``dy`` rows into ``out`` (zeros on
    entry, same shape; what leaves it is dropped, as ``registration.shift_grid`` drops it), and the bounding box of
    the nonzero cells written into ``box`` (as :func:`_nonzero_box` gives it, all -1 if none), in the one pass.
    Returns 0, or 1 where :func:`_checked_quantize` returns 1 (every cell of ``src`` is checked, on the grid after
    the move or not).

    The row loops keep no counts and no column indices: the checks and "nonzero" are boolean and/or reductions, and
    the box's columns come from one flag per column of ``out`` (set where a row wrote a nonzero cell), read once at
    the end. Counts and per-row first/last columns in int64 (the previous form) made every 8 float32 lanes widen
    into 64-bit lanes; this form took half the time for a 200 x 200 grid.
    """
    scale = np.float32(2.0**24)
    rows, cols = src.shape
    ok = True
    nonzero = False
    # Source columns whose destination is on the grid.
    a = max(0, -dx)
    b = min(cols, cols - dx)
    r0 = -1
    r1 = -1
    written = np.zeros(cols, np.bool_)  # a nonzero cell was written in this column of ``out``
    for r in range(rows):
        line = src[r]
        rr = r + dy
        if rr < 0 or rr >= rows or a >= b:
            got = _qcheck_k(line, 0, cols)
            ok = ok & got[0]
            nonzero = nonzero | got[1]
            continue
        left = _qcheck_k(line, 0, a)
        right = _qcheck_k(line, b, cols)
        ok = ok & left[0] & right[0]
        nonzero = nonzero | left[1] | right[1]
        # Slices indexed from 0: no negative-index guard in the loop.
        dst = out[rr, a + dx:b + dx]
        flags = written[a + dx:b + dx]
        part = line[a:b]
        row_nonzero = False
        for c in range(b - a):
            v = part[c]
            ok = ok & (v >= 0.0) & (v <= 1.0)  # False for NaN too
            q = np.float32(np.rint(np.float32(v) * scale)) / scale
            dst[c] = q
            on = q != 0.0
            row_nonzero = row_nonzero | on
            flags[c] = flags[c] | on
        if not row_nonzero:
            continue
        nonzero = True
        if r0 < 0:
            r0 = rr
        r1 = rr + 1
    if r0 < 0:
        box[0] = box[1] = box[2] = box[3] = -1
    else:
        c0, c1 = _flagged_k(written)
        box[0] = r0
        box[1] = r1
        box[2] = c0
        box[3] = c1
    return 0 if ok and nonzero else 1


def _learned(w: Any, i: Any, beta: float, keep: float, fuzzy: bool, out: Any) -> None:
    """One category's learning law (``Level.learn``), cell by cell with numpy's operations in numpy's order:
    float64 ``beta * I + keep * W`` (``beta * min(I, W)`` for the fuzzy law; ``keep = 1 - beta``), each product
    and the sum rounded once (no fused multiply-add), then ``quantize`` and ``clip(0, 1)`` in float32 (which
    keeps -0.0 and NaN, as numpy's does)."""
    scale = np.float32(2.0**24)
    rows, cols = w.shape
    for r in range(rows):
        for c in range(cols):
            wv = np.float64(w[r, c])
            iv = np.float64(i[r, c])
            if fuzzy:
                iv = iv if (iv < wv or iv != iv) else wv
            v = np.float32(beta * iv + keep * wv)
            q = np.float32(np.rint(v * scale)) / scale
            if q < np.float32(0.0):
                q = np.float32(0.0)
            elif q > np.float32(1.0):
                q = np.float32(1.0)
            out[r, c] = q


def _nonzero_box(bits: Any, out: Any) -> None:
    """``out`` = (first row, last row + 1, first column, last column + 1) of the nonzero cells, or all -1.

    ``bits`` is the float32 grid viewed as uint32: a cell is nonzero (NaN included) when a bit other than the
    sign is set, which lets each row be tested by a vectorised OR before any column is looked for.
    """
    rows, cols = bits.shape
    mask = np.uint32(0x7FFFFFFF)
    r0 = -1
    r1 = -1
    c0 = cols
    c1 = -1
    for r in range(rows):
        acc = np.uint32(0)
        for c in range(cols):
            acc |= bits[r, c]
        if acc & mask == 0:
            continue
        if r0 < 0:
            r0 = r
        r1 = r + 1
        first = 0
        while bits[r, first] & mask == 0:
            first += 1
        last = cols - 1
        while bits[r, last] & mask == 0:
            last -= 1
        if first < c0:
            c0 = first
        if last + 1 > c1:
            c1 = last + 1
    if r0 < 0:
        out[0] = out[1] = out[2] = out[3] = -1
    else:
        out[0] = r0
        out[1] = r1
        out[2] = c0
        out[3] = c1


def _type_bounds(type_act: Any, type_cnt: Any, act_total: Any, rows: Any, cols: Any, counts: Any, n: float,
                 out: Any) -> None:
    """``Level._type_bounds`` row by row: the same operations on each candidate, in the same order."""
    for j in range(rows.shape[0]):
        r = rows[j]
        inter = 0.0
        pairs = 0.0
        for q in range(cols.shape[0]):
            col = cols[q]
            if col < 0:
                continue
            c = counts[q]
            a = type_act[r, col]
            inter += c if c < a else a
            b = type_cnt[r, col]
            pairs += c if c < b else b
        total = act_total[r]
        out[0, j] = inter / (n if n > total else total)
        out[1, j] = 1.0 if pairs > 0.0 else 0.0
        out[2, j] = pairs / n
        m4 = inter / total if total > 0.0 else 0.0
        out[3, j] = m4 if m4 < 1.0 else 1.0


def _type_keys(bounds: Any, m_top: Any, v: Any, limit: float, out: Any) -> None:
    """The alignment's candidate key from the type bounds, element by element in the numpy form's order:
    r = v0 (2 s - 1) + sum_i (v_i (2 u_i - 1) if v_i >= 0 else |v_i|), key = m_top + limit r (1 - m_top) + 1e-9."""
    for j in range(bounds.shape[1]):
        r = v[0] * (2.0 * bounds[0, j] - 1.0)
        for i in range(1, 4):
            vi = v[i]
            r = r + (vi * (2.0 * bounds[i, j] - 1.0) if vi >= 0 else abs(vi))
        out[0, j] = r
        m = m_top[j]
        out[1, j] = m + limit * r * (1.0 - m) + 1e-9


_f32_3d = numba.types.Array(numba.float32, 3, "C")
_f32_2d = numba.types.Array(numba.float32, 2, "C")
_f64_3d = numba.types.Array(numba.float64, 3, "C")
_f64_2d = numba.types.Array(numba.float64, 2, "C")
_f64_1d = numba.types.Array(numba.float64, 1, "C")
_i64_2d = numba.types.Array(numba.int64, 2, "C")
_i64_1d = numba.types.Array(numba.int64, 1, "C")
_int = numba.int64
_real = numba.float64

_ins = numba.njit(numba.void(_f64_1d, _int, _real), **_OPTS)(_insert)
_dist_k = numba.njit(**_OPTS)(_distances)  # compiled for the layouts of the two kernels that call it
_costs_k = numba.njit(numba.void(_i64_1d, _f64_2d, _i64_1d, _f64_2d, _f64_2d, _f64_2d), **_OPTS)(_pair_costs)
_i64_any = numba.types.Array(numba.int64, 1, "A")
_f64_2any = numba.types.Array(numba.float64, 2, "A")
_typed_k = numba.njit(_int(_i64_any, _f64_2any, _i64_any, _f64_2any, _int, _f64_2d, _i64_1d, _i64_1d, _f64_1d),
                      **_OPTS)(_typed_pairs)
_f64_any = numba.types.Array(numba.float64, 1, "A")
# Read-only operands (kept pairs are read-only; a writable array converts).
_f64_ro = numba.types.Array(numba.float64, 1, "A", readonly=True)
_i64_ro = numba.types.Array(numba.int64, 1, "A", readonly=True)
_checks_k = numba.njit(numba.void(_f64_ro, _i64_ro, _f64_ro, _int, _int, _real, _real, _real, _f64_1d),
                       **_OPTS)(_pair_checks)
_typed_checks_k = numba.njit(
    _int(_i64_any, _f64_2any, _i64_any, _f64_2any, _f64_any, _int, _real, _real, _real, _f64_2d, _i64_1d, _i64_1d,
         _f64_1d, _f64_1d),
    **_OPTS,
)(_typed_checks)
_intersect = numba.njit(_f64_1d(_f32_3d, _i64_1d, _f32_2d, _int, _int, _int, _int), fastmath={"reassoc"},
                        **_OPTS)(_intersect_rows)
_at = numba.njit(_real(_f32_2d, _f32_2d, _int, _int, _int, _int, _int, _int), fastmath={"reassoc"},
                 **_OPTS)(_intersect_at)
_blocks = numba.njit(numba.void(_f32_2d, _int, _int, _int, _int, _f64_2d), **_OPTS)(_block_sums)
_bounds = numba.njit(_f64_1d(_f64_3d, _i64_1d, _f64_2d, _int, _int, _int, _int), **_OPTS)(_block_bounds)
_search_k = numba.njit(
    numba.void(_f64_3d, _f64_1d, _i64_1d, _f32_2d, _int, _int, _int, _int, _real, _f64_2d, _f64_1d, _real,
               numba.boolean, _f64_2d, _f64_2d),
    **_OPTS,
)(_search_bounds)
_objects = numba.njit(
    numba.void(_i64_2d, _f64_2d, _f64_2d, _f64_2d, _i64_1d, _f64_1d, _f64_2d, _i64_1d, _i64_1d, _f64_1d,
               _f64_1d, _i64_1d, _i64_1d, _i64_1d, _real, _real, _f64_2d),
    **_OPTS,
)(_object_bounds)

_learned_k = numba.njit(numba.void(_f32_2d, _f32_2d, _real, _real, numba.boolean, _f32_2d), **_OPTS)(_learned)
_quant_k = numba.njit(
    [_int(numba.types.Array(t, 2, layout), _f32_2d) for t in (numba.float32, numba.float64) for layout in ("C", "A")],
    **_OPTS
)(_checked_quantize)
_qrows_k = numba.njit([_int(numba.types.Array(numba.float32, 2, layout), _f32_2d) for layout in ("C", "A")],
                      **_OPTS)(_quantize_rows)
_flagged_k = numba.njit(**_OPTS)(_flagged)  # compiled for the flags of the two kernels that call it
_qcheck_k = numba.njit(**_OPTS)(_quantize_check)  # compiled for the rows the kernel below hands it
_quant_shift_k = numba.njit(
    [_int(numba.types.Array(t, 2, layout), _int, _int, _f32_2d, _i64_1d) for t in (numba.float32, numba.float64)
     for layout in ("C", "A")],
    **_OPTS
)(_checked_quantize_shifted)
_box_k = numba.njit([numba.void(numba.types.Array(numba.uint32, 2, layout), _i64_1d) for layout in ("C", "A")],
                    **_OPTS)(_nonzero_box)
_runs_t = numba.types.Array(numba.int64, 2, "C")
_spans_k = numba.njit(_i64_2d(_f32_2d, _int, _int, _int, _int), **_OPTS)(_spans)
# Finite operands (grids and weights are checked finite, in [0, 1]) and exact sums: the flags only let the
# compiler reorder the additions and use vector min, and the results stay exactly numpy's.
_SPAN_MATH = {"reassoc", "nnan", "ninf", "nsz"}
_ssum = numba.njit(_real(_f32_2d, _f32_2d, _i64_2d, _int, _int), fastmath=_SPAN_MATH, **_OPTS)(_span_sum)
_skept = numba.njit(_real(_f32_2d, _i64_2d, _int, _int), fastmath=_SPAN_MATH, **_OPTS)(_span_kept)
_sums4 = numba.njit(numba.void(_f32_2d, _f32_2d, _i64_2d, _i64_1d, _i64_1d, _f64_1d), fastmath=_SPAN_MATH,
                    **_OPTS)(_span_sums4)
_ispans = numba.njit(_f64_1d(_f32_3d, _i64_1d, _f32_2d, _i64_2d), **_OPTS)(_intersect_spans)
_bool_2d = numba.types.Array(numba.boolean, 2, "C")
_nearest_k = numba.njit(numba.void(_f64_1d, _f64_2d, _f64_1d, _real), **_OPTS)(_nearest)
_cut_mask_k = numba.njit(numba.void(_i64_1d, _f64_2d, _f64_2d, _real, _bool_2d), **_OPTS)(_cut_mask)
_cut_sums_k = numba.njit(numba.void(_f32_2d, _f32_2d, _i64_1d, _i64_1d, _bool_2d, _f64_1d), fastmath=_SPAN_MATH,
                         **_OPTS)(_cut_sums)
# The shadow kernel's row sums, compiled for the layout it calls it with.
_total_k = numba.njit(fastmath={"reassoc"}, **_OPTS)(_row_total)
_shadow_k = numba.njit(numba.void(_f32_2d, _f32_2d, _int, _int, _f32_3d, _f64_2d), **_OPTS)(_shadow)
_compass_k = numba.njit(
    _f64_1d(_f32_2d, _real, _f32_2d, _i64_2d, _real, _int, _int, _int, _int, _int, _int, _real, numba.boolean,
            _i64_1d, _i64_2d),
    **_OPTS,
)(_compass)
_pick_k = numba.njit(
    _i64_1d(_f32_3d, _i64_1d, _f64_1d, _f64_1d, _f64_1d, numba.boolean, _real, _real, _f32_2d, _i64_2d, _real, _int,
            _int, _int, _int, _int, numba.boolean, _i64_1d, _i64_2d, _f64_2d, _f64_2d),
    **_OPTS,
)(_align_pick)
_score_k = numba.njit(
    _int(_f32_3d, _i64_1d, _f64_1d, _f64_1d, _f64_1d, _f32_2d, _i64_2d, _real, _i64_1d, _f64_2d, _i64_1d, _f64_2any,
         _i64_1d, _i64_2d, _f64_1d, _i64_2d, _f64_2d, _f64_2d, _f64_2d, _i64_1d, _f64_1d, _real, _real, _f64_1d, _real,
         _int, _int, _f64_1d, _i64_1d, _f64_2d, numba.types.Array(numba.int64, 3, "C"), _f64_2d, _i64_1d),
    **_OPTS,
)(_score_run)
_types_k = numba.njit(numba.void(_f64_2d, _f64_2d, _f64_1d, _i64_1d, _i64_1d, _f64_1d, _real, _f64_2d),
                      **_OPTS)(_type_bounds)
_keys_k = numba.njit(numba.void(_f64_2d, _f64_1d, _f64_1d, _real, _f64_2d), **_OPTS)(_type_keys)


def intersect_rows(weights: npt.NDArray[np.float32], rows: npt.NDArray[np.int64], grid: npt.NDArray[np.float32],
                   box: tuple[int, int, int, int]) -> npt.NDArray[np.float64]:
    """|I ^ W_j| over ``box`` for the prototypes ``weights[rows]`` (exact, see the module docstring).

    ``box`` must contain the input's support (the grid is zero outside it).
    """
    r0, r1, c0, c1 = box
    out: npt.NDArray[np.float64] = _intersect(weights, rows, grid, r0, r1, c0, c1)
    return out


def intersect_at(sub: npt.NDArray[np.float32], grid: npt.NDArray[np.float32], box: tuple[int, int, int, int],
                 y: int, x: int) -> float:
    """|I ^ W| of the box of ``grid`` against the same-sized window of ``sub`` at row ``y``, column ``x`` (exact)."""
    r0, r1, c0, c1 = box
    return float(_at(sub, grid, r0, r1, c0, c1, y, x))


def block_shape(shape: tuple[int, int]) -> tuple[int, int]:
    """Blocks per axis for a grid of ``shape`` (the last blocks may be partial)."""
    return -(-shape[0] // BLOCK), -(-shape[1] // BLOCK)


def block_sums(grid: npt.NDArray[np.float32], box: tuple[int, int, int, int],
               out: npt.NDArray[np.float64] | None = None) -> npt.NDArray[np.float64]:
    """Per-block sums of ``grid`` (zero outside ``box``), shape :func:`block_shape`."""
    if out is None:
        out = np.empty(block_shape((grid.shape[0], grid.shape[1])), np.float64)
    r0, r1, c0, c1 = box
    _blocks(grid, r0, r1, c0, c1, out)
    return out


def block_bounds(blocks: npt.NDArray[np.float64], rows: npt.NDArray[np.int64], mine: npt.NDArray[np.float64],
                 box: tuple[int, int, int, int]) -> npt.NDArray[np.float64]:
    """Upper bounds of |I ^ W_j|: sum over the blocks of ``box`` of min(block sum of I, of W_j)."""
    r0, r1, c0, c1 = box
    out: npt.NDArray[np.float64] = _bounds(blocks, rows, mine, r0 // BLOCK, (r1 - 1) // BLOCK + 1,
                                           c0 // BLOCK, (c1 - 1) // BLOCK + 1)
    return out


def search_bounds(blocks: npt.NDArray[np.float64], norms: npt.NDArray[np.float64], rows: npt.NDArray[np.int64],
                  grid: npt.NDArray[np.float32], box: tuple[int, int, int, int], norm: float,
                  checks: npt.NDArray[np.float64] | None, ras_weights: tuple[float, ...], limit: float
                  ) -> npt.NDArray[np.float64]:
    """The bounds a bounded search starts from, as a (5, len(rows)) array: |I ^ W| bounded by block sums, |W|,
    the bound of m, of the RAS gain ``limit r`` and of m' (see :func:`_search_bounds`); ``checks`` is
    :func:`object_bounds`' answer, None for an input without objects."""
    if len(ras_weights) != 4:
        raise ValueError(f"expected 4 RAS weights, got {len(ras_weights)}")
    r0, r1, c0, c1 = box
    out = np.empty((5, rows.shape[0]), np.float64)
    mine = np.empty(block_shape((grid.shape[0], grid.shape[1])), np.float64)
    empty = np.zeros((0, 4), np.float64)
    _search_k(blocks, norms, rows, grid, r0, r1, c0, c1, float(norm), empty if checks is None else checks,
              np.array(ras_weights, np.float64), float(limit), checks is not None, mine, out)
    return out


def pair_costs(in_types: npt.NDArray[np.int64], in_poses: npt.NDArray[np.float64], st_types: npt.NDArray[np.int64],
               st_poses: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Centre distances of input objects and stored entries (capped at ``FAR``), and the assignment's costs.

    A same-type pair costs its distance, any other pair ``(max distance + 1) * (min(N, E) + 1)``: more than
    any same-type total. Both arrays equal, bit for bit, numpy's ``sqrt(dx * dx + dy * dy)``, ``minimum``
    and ``where`` over the broadcast matrices, in one pass without the temporaries.
    """
    n, e = in_types.shape[0], st_types.shape[0]
    dist = np.empty((n, e), np.float64)
    cost = np.empty((n, e), np.float64)
    _costs_k(np.ascontiguousarray(in_types, np.int64), np.ascontiguousarray(in_poses, np.float64),
             np.ascontiguousarray(st_types, np.int64), np.ascontiguousarray(st_poses, np.float64), dist, cost)
    return dist, cost


#: Pairings per object type :func:`typed_pairs` enumerates at most (7 objects of a type against 7 entries).
PAIRINGS_LIMIT = 5040


def typed_pairs(in_types: npt.NDArray[np.int64], in_poses: npt.NDArray[np.float64], st_types: npt.NDArray[np.int64],
                st_poses: npt.NDArray[np.float64]
                ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.float64]] | None:
    """The pairs ``mto.pairing`` would take from ``linear_sum_assignment`` over :func:`pair_costs`' matrix, found by
    enumerating each type's pairings: (input index, entry index, distance) in input order; None when that cannot be
    sure to be the same answer.

    Cross-type pairs cost more than any same-type total, so the optimum pairs ``min(inputs, entries)`` objects of
    each type, and per type the pairing of least summed distance; the cross-type pairs it is forced into are
    dropped. When each type's least sum is ahead of every other pairing of that type by a margin far above
    the assignment's rounding (1e-8 of its cost scale), that pairing is the only one the assignment can return.
    A near tie, a type with more than :data:`PAIRINGS_LIMIT` pairings, or a NaN returns None (the caller solves
    the assignment then). The distances are :func:`pair_costs`' bit for bit.
    """
    n, e = in_types.shape[0], st_types.shape[0]
    dist = np.empty((n, e), np.float64)
    rows = np.empty(n, np.intp)
    cols = np.empty(n, np.intp)
    near = np.empty(n, np.float64)
    got = _typed_k(np.asarray(in_types, np.int64), np.asarray(in_poses, np.float64), np.asarray(st_types, np.int64),
                   np.asarray(st_poses, np.float64), PAIRINGS_LIMIT, dist, rows, cols, near)
    if got < 0:
        return None
    return rows[:got], cols[:got], near[:got]


def pair_checks(activity: npt.NDArray[np.float64], cols: npt.NDArray[np.intp], near: npt.NDArray[np.float64], n: int,
                d_min: float, d_max: float, total: float) -> tuple[float, float, float]:
    """mtoc2, mtoc3, mtoc4 of ``ras.mtoc`` from the pairs' entries ``cols`` and distances ``near`` (bit for bit its
    values), for ``n`` input objects and stored activity ``total`` (``float(activity.sum())``)."""
    out = np.zeros(4, np.float64)
    _checks_k(activity, np.asarray(cols, np.int64), np.asarray(near, np.float64), int(cols.shape[0]), int(n),
              float(d_min), float(d_max), float(total), out)
    return float(out[1]), float(out[2]), float(out[3])


def typed_checks(in_types: npt.NDArray[np.int64], in_poses: npt.NDArray[np.float64], st_types: npt.NDArray[np.int64],
                 st_poses: npt.NDArray[np.float64], activity: npt.NDArray[np.float64], d_min: float, d_max: float,
                 total: float
                 ) -> tuple[tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.float64]],
                            tuple[float, float, float]] | None:
    """:func:`typed_pairs` and :func:`pair_checks` of its pairs in one compiled call; None when :func:`typed_pairs`
    declines (the same cases)."""
    n, e = in_types.shape[0], st_types.shape[0]
    dist = np.empty((n, e), np.float64)
    rows = np.empty(n, np.intp)
    cols = np.empty(n, np.intp)
    near = np.empty(n, np.float64)
    out = np.zeros(4, np.float64)
    got = _typed_checks_k(in_types, in_poses, st_types, st_poses, activity, PAIRINGS_LIMIT, float(d_min),
                          float(d_max), float(total), dist, rows, cols, near, out)
    if got < 0:
        return None
    return (rows[:got], cols[:got], near[:got]), (float(out[1]), float(out[2]), float(out[3]))


def object_bounds(level: Any, rows: npt.NDArray[np.int64], in_types: npt.NDArray[np.int64],
                  in_poses: npt.NDArray[np.float64], d_min: float, d_max: float,
                  type_counts: tuple[npt.NDArray[np.int64], npt.NDArray[np.intp]] | None = None
                  ) -> npt.NDArray[np.float64]:
    """Per candidate: mtoc1 exactly, and upper bounds of mtoc2, mtoc3, mtoc4 from distances alone.

    ``level`` is a :class:`~service.artgrid.level.Level` (its padded object arrays, per-type
    activities and totals are read). mtoc1 is computed with the operations of the vectorised
    type count, in its order, so it equals what the exact checks are given. Per object type t the
    exact assignment keeps p_t = min(inputs of t, entries of t) pairs, of which at most
    k_t = min(inputs with an entry of t nearer than d_max, entries with such an input) are
    matched. So mtoc3 <= sum k_t / N; mtoc4 <= the k_t largest activities of near entries over
    the total; and mtoc2, an activity-weighted mean elasticity over the pairs, <= (the p_t largest
    products activity x best elasticity of an entry) / (the p_t smallest activities), summed over
    types. Columns: mtoc1, and the bounds of mtoc2, mtoc3, mtoc4. ``type_counts`` is ``np.unique(in_types,
    return_counts=True)`` when the caller has it.
    """
    kinds, kind_counts = np.unique(in_types, return_counts=True) if type_counts is None else type_counts
    cols = np.array([level.type_cols.get(int(t), -1) for t in kinds.tolist()], np.int64)
    out = np.empty((rows.shape[0], 4), np.float64)
    _objects(level.obj_types, level.obj_x, level.obj_y, level.obj_act, level.obj_count, level.act_total,
             level.type_act, rows, in_types, np.ascontiguousarray(in_poses[:, 0]),
             np.ascontiguousarray(in_poses[:, 1]), kinds.astype(np.int64), kind_counts.astype(np.int64), cols,
             float(d_min), float(d_max), out)
    return out


def spans(grid: npt.NDArray[np.float32], box: tuple[int, int, int, int]) -> npt.NDArray[np.int64]:
    """The runs of nonzero cells of ``grid`` inside ``box``, one row ``(row, first column, end column)`` each.

    |I ^ W| vanishes where I does, so summing over the runs is exact (and reads only the support).
    """
    r0, r1, c0, c1 = box
    out: npt.NDArray[np.int64] = _spans_k(grid, r0, r1, c0, c1)
    return out


def intersect_spans(weights: npt.NDArray[np.float32], rows: npt.NDArray[np.int64], grid: npt.NDArray[np.float32],
                    runs: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
    """|I ^ W_j| for the prototypes ``weights[rows]``, read only on the runs of :func:`spans` (exact)."""
    out: npt.NDArray[np.float64] = _ispans(weights, rows, grid, runs)
    return out


def intersect_span(weight: npt.NDArray[np.float32], grid: npt.NDArray[np.float32], runs: npt.NDArray[np.int64]
                   ) -> float:
    """|I ^ W| of one prototype ``weight``, read only on the runs of :func:`spans` (exact: :func:`intersect_spans`
    for one row, without the row array and the answer's)."""
    return float(_ssum(weight, grid, runs, 0, 0))


def compass(weight: npt.NDArray[np.float32], weight_norm: float, grid: npt.NDArray[np.float32],
            runs: npt.NDArray[np.int64], norm: float, window: tuple[int, int, int, int], start: tuple[int, int],
            start_inter: float, inside: bool, steps: npt.NDArray[np.int64], moves: npt.NDArray[np.int64]
            ) -> tuple[tuple[int, int], float, float]:
    """The compass search of :func:`~service.artgrid.alignment.best_shift`, compiled (same shift, same sums).

    ``window`` is ``(x0, x1, y0, y1)``; ``start_inter`` is |I ^ W| at ``start`` if known (``start`` must then be
    (0, 0), where all of the input is on the grid), else -1; ``inside`` says that every shift of the window
    keeps the whole input on the grid. ``steps`` and ``moves`` are the step lengths and neighbour offsets, in
    the order tried.
    """
    x0, x1, y0, y1 = window
    got = _compass_k(weight, float(weight_norm), grid, runs, float(norm), x0, x1, y0, y1, start[0], start[1],
                     float(start_inter), bool(inside), steps, moves)
    return (int(got[0]), int(got[1])), float(got[2]), float(got[3])


def align_pick(weights: npt.NDArray[np.float32], rows: npt.NDArray[np.int64], first_top: npt.NDArray[np.float64],
               r_type: npt.NDArray[np.float64], norms: npt.NDArray[np.float64], fuzzy: bool, alpha: float,
               limit: float, grid: npt.NDArray[np.float32], runs: npt.NDArray[np.int64], norm: float, want: int,
               window: tuple[int, int, int, int], inside: bool, steps: npt.NDArray[np.int64],
               moves: npt.NDArray[np.int64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The alignment's choice of candidates and their compass searches in one call (see :func:`_align_pick`).

    ``window`` is ``(x0, x1, y0, y1)`` and must hold (0, 0); ``want`` >= 1. Returns the candidates read at (0, 0),
    rows ``(k, |I ^ W|)`` in the order read, and the aligned ones, rows ``(k, dx, dy, |I ^ W|, |I| kept)``, best
    key first.
    """
    if want < 1:
        raise ValueError(f"align_pick needs at least one candidate to align, got {want}")
    n = int(rows.shape[0])
    read = np.empty((n, 2), np.float64)
    picked = np.empty((min(n, want), 5), np.float64)
    x0, x1, y0, y1 = window
    got = _pick_k(weights, np.ascontiguousarray(rows, np.int64), np.ascontiguousarray(first_top, np.float64),
                  np.ascontiguousarray(r_type, np.float64), np.ascontiguousarray(norms, np.float64), bool(fuzzy),
                  float(alpha), float(limit), grid, runs, float(norm), int(want), int(x0), int(x1), int(y0), int(y1),
                  bool(inside), steps, moves, read, picked)
    return read[:got[0]], picked[:got[1]]


def score_run(weights: npt.NDArray[np.float32], rows: npt.NDArray[np.int64], bound: npt.NDArray[np.float64],
              gain_top: npt.NDArray[np.float64], norms: npt.NDArray[np.float64], grid: npt.NDArray[np.float32],
              runs: npt.NDArray[np.int64], norm: float, known_k: npt.NDArray[np.int64], known: npt.NDArray[np.float64],
              in_types: npt.NDArray[np.int64], in_poses: npt.NDArray[np.float64], shift_k: npt.NDArray[np.int64],
              shifts: npt.NDArray[np.int64], share: npt.NDArray[np.float64], level: Any, d_min: float, d_max: float,
              ras_weights: tuple[float, ...], limit: float, start: int, given: npt.NDArray[np.float64],
              order: npt.NDArray[np.int64], best: npt.NDArray[np.float64], paired: npt.NDArray[np.int64],
              near: npt.NDArray[np.float64], state: npt.NDArray[np.int64]) -> int:
    """The score-mode loop of a bounded search from position ``start`` (see :func:`_score_run`); ``level`` is the
    :class:`~service.artgrid.level.Level` whose padded object arrays are read, and the input has objects if
    ``in_types`` is not empty. Returns -1 when done, else the position in ``order`` of a candidate that needs the
    general assignment."""
    c = np.ascontiguousarray
    got: int = _score_k(weights, rows, c(bound), c(gain_top), c(norms), grid, runs, float(norm), known_k, known,
                        c(in_types, np.int64), in_poses, shift_k, shifts, c(share), level.obj_types, level.obj_x,
                        level.obj_y, level.obj_act, level.obj_count, level.act_total, float(d_min), float(d_max),
                        np.asarray(ras_weights, np.float64), float(limit), PAIRINGS_LIMIT, int(start), given, order,
                        best, paired, near, state)
    return got


def partial_cut(weight: npt.NDArray[np.float32], grid: npt.NDArray[np.float32], box: tuple[int, int, int, int],
                region: tuple[int, int, int, int], lone: npt.NDArray[np.float64], kept: npt.NDArray[np.float64],
                reach: float) -> tuple[npt.NDArray[np.bool_], int, float, float, float, float]:
    """The left-out cells of a partial match in ``region`` and its sums (see :func:`_cut_mask`, :func:`_cut_sums`).

    Returns ``(mask, cells left out, |I ^ W| over box, |I ^ W| left out, |I| left out, |W| left out)``: what
    ``partial.cut_reference`` computes with numpy, bit for bit.
    """
    r0, r1, c0, c1 = region
    mask = np.empty((r1 - r0, c1 - c0), np.bool_)
    out = np.empty(5, np.float64)
    where = np.array(region, np.int64)
    _cut_mask_k(where, np.ascontiguousarray(lone, np.float64), np.ascontiguousarray(kept, np.float64),
                float(reach * reach), mask)
    _cut_sums_k(weight, grid, np.array(box, np.int64), where, mask, out)
    return mask, int(out[0]), float(out[1]), float(out[2]), float(out[3]), float(out[4])


def shadow(window: npt.NDArray[np.float32], coeffs: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
    """Quantised shadow transforms of ``window``, one per row of ``coeffs`` (``coeffs[s, d]`` = b(d), d >= 1).

    ``window`` must hold the whole halo: cells beyond it count as 0.
    """
    out = np.empty((coeffs.shape[0], *window.shape), np.float32)
    shadow_into(window, coeffs, (0, 0), out)
    return out


def shadow_into(window: npt.NDArray[np.float32], coeffs: npt.NDArray[np.float32], corner: tuple[int, int],
                out: npt.NDArray[np.float32]) -> npt.NDArray[np.float64]:
    """:func:`shadow` written into ``out[s]`` with the window's corner at ``corner`` (row, column); returns per
    level its support box in ``out``'s coordinates (r0, r1, c0, c1; all -1 if none) and its sum."""
    stats = np.empty((coeffs.shape[0], 5), np.float64)
    _shadow_k(np.ascontiguousarray(window, np.float32), np.ascontiguousarray(coeffs, np.float32), int(corner[0]),
              int(corner[1]), out, stats)
    return stats


def checked_quantize(src: npt.NDArray[np.floating]) -> npt.NDArray[np.float32] | None:
    """``quantize(src.astype(float32))`` (bit for bit) if ``src`` (2-D, float32 or float64) is finite, in [0, 1]
    and not all zero, else None (nothing is said about why: see ``inputs.as_grid``)."""
    out = np.empty(src.shape, np.float32)
    return out if _quant_k(src, out) == 0 else None


def quantize_into(src: npt.NDArray[np.float32], out: npt.NDArray[np.float32]) -> bool:
    """``out[...] = quantize(src)`` (bit for bit) for float32 arrays of one shape, ``out`` C-contiguous, in one pass
    without temporaries; False if a value of ``src`` is NaN or outside [0, 1] (``out`` is then written all the
    same)."""
    if src.shape != out.shape or not out.flags.c_contiguous:
        raise ValueError(f"quantize_into needs two arrays of one shape, the second C-contiguous: {src.shape}, "
                         f"{out.shape}")
    if src.size == 0:
        return True
    return _qrows_k(src.reshape(-1, src.shape[-1]), out.reshape(-1, out.shape[-1])) == 0


def checked_quantize_shifted(src: npt.NDArray[np.floating], dx: int, dy: int
                             ) -> tuple[npt.NDArray[np.float32], tuple[int, int, int, int] | None] | None:
    """``shift_grid(checked_quantize(src), dx, dy)`` (bit for bit) and its :func:`nonzero_box`, in one pass without
    the unshifted copy; None where :func:`checked_quantize` gives None."""
    out = np.zeros(src.shape, np.float32)
    box = np.empty(4, np.int64)
    if _quant_shift_k(src, int(dx), int(dy), out, box) != 0:
        return None
    if box[0] < 0:
        return out, None
    return out, (int(box[0]), int(box[1]), int(box[2]), int(box[3]))


def nonzero_box(grid: npt.NDArray[np.float32]) -> tuple[int, int, int, int] | None:
    """The bounding box ``(r0, r1, c0, c1)`` of the nonzero cells of a 2-D float32 grid, None if there are none."""
    out = np.empty(4, np.int64)
    _box_k(grid.view(np.uint32), out)
    if out[0] < 0:
        return None
    return int(out[0]), int(out[1]), int(out[2]), int(out[3])


def learned_weights(w: npt.NDArray[np.float32], i: npt.NDArray[np.float32], beta: float, fuzzy: bool
                    ) -> npt.NDArray[np.float32]:
    """A prototype ``w`` after learning input ``i`` (a new array), bit for bit what the numpy form gives:
    ``clip(quantize(beta * i + (1 - beta) * w), 0, 1)`` in float64 then float32 (``min(i, w)`` for the fuzzy law)."""
    out = np.empty(w.shape, np.float32)
    _learned_k(np.ascontiguousarray(w, np.float32), np.ascontiguousarray(i, np.float32), float(beta),
               1.0 - float(beta), bool(fuzzy), out)
    return out


def type_bounds(level: Any, rows: npt.NDArray[np.int64], type_counts: tuple[npt.NDArray[np.int64], npt.NDArray[np.intp]]
                ) -> npt.NDArray[np.float64]:
    """mtoc1 and the type-count bounds of mtoc2..mtoc4 of the candidates ``rows`` of ``level``, as rows of a
    (4, len(rows)) array: exactly what ``Level._type_bounds`` (the exhaustive search's) computes with
    numpy, in one compiled pass instead of a dozen small array operations per input type.

    ``type_counts`` is the input's ``np.unique(types, return_counts=True)``; it must count at least one object.
    """
    kinds, counts = type_counts
    n = float(sum(counts.tolist()))  # a handful of counts: a Python sum (exact, integers) without numpy's dispatch
    if n <= 0:
        raise ValueError("type_bounds needs at least one input object")
    cols = np.array([level.type_cols.get(int(t), -1) for t in kinds.tolist()], np.int64)
    out = np.empty((4, rows.shape[0]), np.float64)
    _types_k(np.ascontiguousarray(level.type_act), np.ascontiguousarray(level.type_cnt),
             np.ascontiguousarray(level.act_total), np.ascontiguousarray(rows, np.int64), cols,
             counts.astype(np.float64), n, out)
    return out


def type_keys(bounds: npt.NDArray[np.float64], m_top: npt.NDArray[np.float64], ras_weights: tuple[float, ...],
              limit: float) -> npt.NDArray[np.float64]:
    """From :func:`type_bounds`' rows and the block-sum bound of m per candidate: the RAS bound r from the type
    counts (row 0) and the alignment's key m_top + limit r (1 - m_top) + 1e-9 (row 1), each element computed with
    the operations of the numpy form in the same order, so bit for bit the same."""
    if len(ras_weights) != 4:
        raise ValueError(f"expected 4 RAS weights, got {len(ras_weights)}")
    out = np.empty((2, bounds.shape[1]), np.float64)
    _keys_k(np.ascontiguousarray(bounds), np.ascontiguousarray(m_top, np.float64),
            np.array(ras_weights, np.float64), float(limit), out)
    return out
