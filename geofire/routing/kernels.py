"""Compiled (numba) search kernels on a CSR road graph.

All kernels work on plain arrays so they can be compiled once and reused for every query:

* ``indptr`` (n+1), ``heads`` (m): CSR adjacency; the out-edges of node ``u`` are the slots
  ``indptr[u]:indptr[u+1]`` and ``heads[s]`` is the node an edge slot leads to.
* ``tt`` (m): travel time of each slot in seconds (or any non-negative cost).
* ``closes`` (m): the time a slot closes (fire arrival on it), ``inf`` = never (an empty array:
  no fire, the checks are skipped). A slot may be
  used only if ``t_exit + margin <= closes`` (docs/architecture.md: "edge closes at fire arrival -
  safety margin").
* "virtual" nodes ``n .. n+nv-1`` stand for points snapped onto the middle of an edge (start
  points, shelters). They are joined to the real graph by a small list of *extra* edges
  (``ex_src``, ``ex_dst``, ``ex_tt``, ``ex_closes``), sorted by ``ex_src``; the CSR itself is
  never copied per query.

Because travel times do not depend on the entry time and closing times are deadlines, arriving
earlier at a node is never worse (the FIFO property), so a label-setting earliest-arrival
search (Dijkstra 1959 / A*, Hart, Nilsson & Raphael 1968) is exact; waiting never helps. The
A* heuristic is ``euclid(node, nearest goal) * h_scale`` where ``h_scale = min(length/chord) /
v_max`` is a lower bound on the remaining time, which keeps the heuristic consistent.

Predecessor encoding: ``pred_slot[v] >= 0`` is a CSR slot, ``-2 - k`` is extra edge ``k``,
``-1`` is a source.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from geofire.heap import heap_insert, heap_pop, heap_push, heap_reserve

__all__ = ["td_search", "td_search_ws", "reset_ws", "latest_departure", "components", "twin_slots", "dijkstra_all"]

INF = np.inf


@njit(cache=True, inline="always")
def _h(v, n, x, y, gx, gy, ng, h_scale, lm_from, lm_to, alt_nodes, alt_off):
    """Lower bound on the remaining time: max of the straight-line bound and the ALT
    (landmark triangle-inequality) bound; both are consistent, so is their max."""
    best = 0.0
    if ng > 0:
        vx = x[v]
        vy = y[v]
        bd = INF
        for j in range(ng):
            dx = vx - gx[j]
            dy = vy - gy[j]
            d = dx * dx + dy * dy
            if d < bd:
                bd = d
        best = np.sqrt(bd) * h_scale
    nl = lm_from.shape[0]
    if nl > 0 and v < n:
        alt = INF
        for j in range(alt_nodes.shape[0]):
            a = alt_nodes[j]
            b = 0.0
            for k in range(nl):
                d1 = lm_from[k, a] - lm_from[k, v]
                if d1 > b:
                    b = d1
                d2 = lm_to[k, v] - lm_to[k, a]
                if d2 > b:
                    b = d2
            b += alt_off[j]
            if b < alt:
                alt = b
        if alt > best:
            best = alt
    return best


@njit(cache=True)
def td_search(indptr, heads, tt, closes, cost_mult, x, y, n_virtual,
              ex_src, ex_dst, ex_tt, ex_closes, ex_mult,
              src_nodes, src_times, is_goal, gx, gy, h_scale, margin, t_max, stop_at_goal,
              lm_from, lm_to, alt_nodes, alt_off, tails):
    """Earliest-arrival A* with closing times (and an optional cost multiplier per slot).

    Parameters
    ----------
    cost_mult : (m,) float64 or empty
        Multiplies the *cost* of a slot (used for diverse alternatives); the time and the
        closing checks always use the true ``tt``. Empty = cost equals time (then the result is
        the exact earliest arrival). ``ex_mult`` is the same for the extra edges.
    x, y : (n + n_virtual,) node coordinates (virtual ones appended).
    src_nodes, src_times : sources and their start times.
    is_goal : (n + n_virtual,) bool.
    gx, gy : goal coordinates for the heuristic (empty = Dijkstra).
    t_max : labels later than this are pruned (``inf`` = no horizon); without cost multipliers the
        search also stops once the smallest key (time + lower bound) exceeds it.
    stop_at_goal : stop when the first goal is settled.
    lm_from, lm_to : (K, n) static travel times from / to K landmarks (K = 0: no ALT bound).
    alt_nodes, alt_off : real nodes through which the goals are reached and the extra time from
        each to its goal (0 for a goal that is a real node): the ALT bound is
        ``min_j (ALT(v, alt_nodes[j]) + alt_off[j])`` (Goldberg & Harrelson 2005).
    tails : (m,) int64, the node each CSR slot leaves from (``CSRGraph.tails``, or
        :func:`slot_tails` once per graph), to name the predecessor nodes.

    Returns
    -------
    time, cost, pred_slot, pred_node, goal (index of the settled goal node or -1), n_settled
    """
    n = indptr.shape[0] - 1
    ntot = n + n_virtual
    time = np.full(ntot, INF)
    # without cost multipliers the cost is the time: one array (less memory traffic)
    cost = np.full(ntot, INF) if (cost_mult.shape[0] > 0 or ex_mult.shape[0] > 0) else time
    pred_slot = np.full(ntot, -1, dtype=np.int64)
    pred_node = np.full(ntot, -1, dtype=np.int64)
    done = np.zeros(ntot, dtype=np.bool_)
    touched = np.empty(ntot, dtype=np.int64)
    cap = heads.shape[0] + ex_src.shape[0] + src_nodes.shape[0] + 1
    hk = np.empty(cap, dtype=np.float64)
    hv = np.empty(cap, dtype=np.int64)
    goal, settled, nt = td_search_ws(
        indptr, heads, tt, closes, cost_mult, x, y, n_virtual, ex_src, ex_dst, ex_tt, ex_closes, ex_mult,
        src_nodes, src_times, is_goal, gx, gy, h_scale, margin, t_max, stop_at_goal,
        lm_from, lm_to, alt_nodes, alt_off, time, cost, pred_slot, pred_node, done, touched, hk, hv)
    for i in range(nt):
        v = touched[i]
        ps = pred_slot[v]
        if ps >= 0:
            pred_node[v] = tails[ps]
        elif ps <= -2:
            pred_node[v] = ex_src[-2 - ps]
    return time, cost, pred_slot, pred_node, goal, settled


@njit(cache=True)
def slot_tails(indptr):
    """The node each CSR slot leaves from."""
    n = indptr.shape[0] - 1
    out = np.empty(indptr[n], dtype=np.int64)
    for u in range(n):
        for s in range(indptr[u], indptr[u + 1]):
            out[s] = u
    return out


@njit(cache=True)
def td_search_ws(indptr, heads, tt, closes, cost_mult, x, y, n_virtual,
                 ex_src, ex_dst, ex_tt, ex_closes, ex_mult,
                 src_nodes, src_times, is_goal, gx, gy, h_scale, margin, t_max, stop_at_goal,
                 lm_from, lm_to, alt_nodes, alt_off,
                 time, cost, pred_slot, pred_node, done, touched, hk, hv):
    """:func:`td_search` on caller-owned work arrays (``time``/``cost`` = inf, ``pred_*`` = -1,
    ``pred_node`` is written only for sources and extra edges (for CSR slots it is the slot's tail),
    ``done`` = False on entry; ``cost`` may be ``time`` itself when there are no multipliers;
    heap arrays of any capacity, grown to m + extras + sources when smaller). Every node whose
    label was set is listed in ``touched[:n_touched]`` so :func:`reset_ws` can clean up in
    O(touched), which avoids allocating and page-faulting O(n) memory per query on big graphs.

    Returns ``goal, n_settled, n_touched``."""
    n = indptr.shape[0] - 1
    use_mult = cost_mult.shape[0] > 0
    use_exm = ex_mult.shape[0] > 0
    fire = closes.shape[0] > 0  # empty closes = no fire: skip the closing checks
    nex = ex_src.shape[0]
    ng = gx.shape[0] if h_scale > 0.0 else 0
    nt = 0
    size = 0
    # label-setting: each source, slot and extra edge is pushed at most once
    hk, hv = heap_reserve(hk, hv, 0, src_nodes.shape[0] + heads.shape[0] + nex)
    for i in range(src_nodes.shape[0]):
        s = src_nodes[i]
        t0 = src_times[i]
        if t0 < time[s]:
            if time[s] == INF:
                touched[nt] = s
                nt += 1
            time[s] = t0
            cost[s] = t0
            pred_slot[s] = -1
            pred_node[s] = -1
            key = t0 + _h(s, n, x, y, gx, gy, ng, h_scale, lm_from, lm_to, alt_nodes, alt_off)
            size = heap_insert(hk, hv, size, key, s)
    goal = -1
    settled = 0
    while size > 0:
        key, u, size = heap_pop(hk, hv, size)
        if done[u]:
            continue
        if key > t_max and not (use_mult or use_exm):
            break  # every open label's lower bound on the arrival is past the last useful time
        done[u] = True
        settled += 1
        if is_goal[u]:
            if goal < 0:
                goal = u
            if stop_at_goal:
                break
        tu = time[u]
        cu = cost[u]
        if u < n:
            for s in range(indptr[u], indptr[u + 1]):
                v = heads[s]
                te = tu + tt[s]
                if te > t_max or (fire and te + margin > closes[s]):
                    continue
                c = cu + (tt[s] * cost_mult[s] if use_mult else tt[s])
                if c < cost[v]:
                    if time[v] == INF:
                        touched[nt] = v
                        nt += 1
                    cost[v] = c
                    time[v] = te
                    pred_slot[v] = s  # the predecessor node is the slot's tail
                    key = c + _h(v, n, x, y, gx, gy, ng, h_scale, lm_from, lm_to, alt_nodes, alt_off)
                    size = heap_insert(hk, hv, size, key, v)
        if nex > 0:
            lo = np.searchsorted(ex_src, u)
            for k in range(lo, nex):
                if ex_src[k] != u:
                    break
                v = ex_dst[k]
                if done[v]:
                    continue
                te = tu + ex_tt[k]
                if te + margin > ex_closes[k] or te > t_max:
                    continue
                c = cu + (ex_tt[k] * ex_mult[k] if use_exm else ex_tt[k])
                if c < cost[v]:
                    if time[v] == INF:
                        touched[nt] = v
                        nt += 1
                    cost[v] = c
                    time[v] = te
                    pred_slot[v] = -2 - k
                    pred_node[v] = u
                    key = c + _h(v, n, x, y, gx, gy, ng, h_scale, lm_from, lm_to, alt_nodes, alt_off)
                    size = heap_insert(hk, hv, size, key, v)
    return goal, settled, nt


@njit(cache=True)
def reset_ws(time, cost, pred_slot, pred_node, done, touched, nt):
    """Undo :func:`td_search_ws` on its work arrays."""
    for i in range(nt):
        v = touched[i]
        time[v] = INF
        cost[v] = INF
        pred_slot[v] = -1
        pred_node[v] = -1
        done[v] = False


@njit(cache=True)
def latest_departure(r_indptr, r_tails, r_slot, tt, closes, n_virtual,
                     rex_dst, rex_src, ex_tt, ex_closes, targets, margin):
    """Latest time one may be at each node and still reach a target safely.

    Reverse label-setting search (largest label first) on the transposed graph:
    ``L(target) = +inf`` and ``L(u) = max over slots u->v of min(closes - margin, L(v)) - tt``.
    Every label is strictly smaller than the one it came from, so settling in decreasing order is
    exact (the bottleneck-plus-sum analogue of Dijkstra). ``-inf`` = no safe way at any time.

    ``r_indptr``/``r_tails``/``r_slot``: the transposed CSR (in-edges of ``v``: the forward slot
    ``r_slot[j]`` from ``r_tails[j]``). Extra edges are given sorted by their destination
    (``rex_dst``) with their sources ``rex_src``.

    Returns
    -------
    latest (n + n_virtual,), next_slot (forward slot or ``-2-k`` extra edge, ``-1`` target),
    next_node (the node that leads towards the shelter), target (which target it leads to)
    """
    n = r_indptr.shape[0] - 1
    ntot = n + n_virtual
    lat = np.full(ntot, -INF)
    nxt_slot = np.full(ntot, -1, dtype=np.int64)
    nxt_node = np.full(ntot, -1, dtype=np.int64)
    tgt = np.full(ntot, -1, dtype=np.int64)
    done = np.zeros(ntot, dtype=np.bool_)
    has_extra = np.zeros(ntot, dtype=np.bool_)
    for k in range(rex_dst.shape[0]):
        has_extra[rex_dst[k]] = True
    hk = np.empty(1024, dtype=np.float64)
    hv = np.empty(1024, dtype=np.int64)
    size = 0
    for i in range(targets.shape[0]):
        g = targets[i]
        lat[g] = INF
        tgt[g] = g
        hk, hv, size = heap_push(hk, hv, size, -INF, g)
    while size > 0:
        key, v, size = heap_pop(hk, hv, size)
        if done[v]:
            continue
        done[v] = True
        lv = lat[v]
        if v < n:
            for j in range(r_indptr[v], r_indptr[v + 1]):
                u = r_tails[j]
                if done[u]:
                    continue
                s = r_slot[j]
                cand = min(closes[s] - margin, lv) - tt[s]
                if cand > lat[u]:
                    lat[u] = cand
                    nxt_slot[u] = s
                    nxt_node[u] = v
                    tgt[u] = tgt[v]
                    hk, hv, size = heap_push(hk, hv, size, -cand, u)
        if has_extra[v]:
            lo = np.searchsorted(rex_dst, v)
            for k in range(lo, rex_dst.shape[0]):
                if rex_dst[k] != v:
                    break
                u = rex_src[k]
                if done[u]:
                    continue
                cand = min(ex_closes[k] - margin, lv) - ex_tt[k]
                if cand > lat[u]:
                    lat[u] = cand
                    nxt_slot[u] = -2 - k
                    nxt_node[u] = v
                    tgt[u] = tgt[v]
                    hk, hv, size = heap_push(hk, hv, size, -cand, u)
    return lat, nxt_slot, nxt_node, tgt


@njit(cache=True)
def components(indptr, heads):
    """Weakly connected component label of every node (union-find with path halving)."""
    n = indptr.shape[0] - 1
    parent = np.arange(n)
    for u in range(n):
        for s in range(indptr[u], indptr[u + 1]):
            a = u
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            b = heads[s]
            while parent[b] != b:
                parent[b] = parent[parent[b]]
                b = parent[b]
            if a != b:
                if a < b:
                    parent[b] = a
                else:
                    parent[a] = b
    label = np.empty(n, dtype=np.int64)
    for u in range(n):
        a = u
        while parent[a] != a:
            a = parent[a]
        label[u] = a
    return label


@njit(cache=True)
def reverse_sealed(r_indptr, r_tails, r_slot, tt, closes, margin, depart, goals, source, budget, mark, stack):
    """Is every goal sealed off from ``source``? A breadth-first search *backwards* from the goals
    over the slots that could ever be used (``closes - margin >= depart + tt``: the earliest
    possible exit); if it runs out of nodes within ``budget`` without meeting ``source``, no
    route exists, proved after exploring only the small sealed region (typically a goal
    encircled by fire) instead of everything the traveller could reach. Returns 1 = sealed
    (unreachable), 0 = not proved (met the source or hit the budget). ``mark`` (bool, n) must be
    all False on entry and is left so; ``stack`` (int64, n) is scratch."""
    top = 0
    for i in range(goals.shape[0]):
        g = goals[i]
        if not mark[g]:
            mark[g] = True
            stack[top] = g
            top += 1
    head = 0
    result = 1
    while head < top:
        if top > budget:
            result = 0
            break
        v = stack[head]
        head += 1
        if v == source:
            result = 0
            break
        for j in range(r_indptr[v], r_indptr[v + 1]):
            u = r_tails[j]
            if mark[u]:
                continue
            s = r_slot[j]
            if closes[s] - margin < depart + tt[s]:
                continue
            mark[u] = True
            stack[top] = u
            top += 1
    for i in range(top):
        mark[stack[i]] = False
    return result


@njit(cache=True)
def plain_search_ws(indptr, heads, tt, closes, x, y, source, depart, goal_mask, gx, gy, h_scale, margin,
                    t_max, time, pred_slot, done, touched, hk, hv):
    """The common case of :func:`td_search_ws`, specialised for speed: one source, real goal
    nodes, no virtual nodes, no cost multipliers, no landmarks (straight-line bound only).
    Same semantics and work arrays (``pred_slot`` only; the predecessor is the slot's tail).
    Returns ``goal, n_settled, n_touched``."""
    fire = closes.shape[0] > 0
    ng = gx.shape[0] if h_scale > 0.0 else 0
    g0x = gx[0] if ng > 0 else 0.0
    g0y = gy[0] if ng > 0 else 0.0
    nt = 0
    time[source] = depart
    pred_slot[source] = -1
    touched[0] = source
    nt = 1
    hk, hv = heap_reserve(hk, hv, 0, heads.shape[0] + 1)  # each slot is pushed at most once
    size = heap_insert(hk, hv, 0, depart, source)
    goal = -1
    settled = 0
    while size > 0:
        key, u, size = heap_pop(hk, hv, size)
        if done[u]:
            continue
        if key > t_max:
            break
        done[u] = True
        settled += 1
        if goal_mask[u]:
            goal = u
            break
        tu = time[u]
        for s in range(indptr[u], indptr[u + 1]):
            te = tu + tt[s]
            if te > t_max or (fire and te + margin > closes[s]):
                continue
            v = heads[s]
            tv = time[v]
            if te < tv:
                if tv == INF:
                    touched[nt] = v
                    nt += 1
                time[v] = te
                pred_slot[v] = s
                if ng == 1:
                    dx = x[v] - g0x
                    dy = y[v] - g0y
                    key = te + np.sqrt(dx * dx + dy * dy) * h_scale
                elif ng > 1:
                    bd = INF
                    for j in range(ng):
                        dx = x[v] - gx[j]
                        dy = y[v] - gy[j]
                        d = dx * dx + dy * dy
                        if d < bd:
                            bd = d
                    key = te + np.sqrt(bd) * h_scale
                else:
                    key = te
                size = heap_insert(hk, hv, size, key, v)
    return goal, settled, nt


@njit(cache=True)
def twin_slots(tails, heads, length, n):
    """For each slot a->b the first slot (in slot order) b->a whose length is within 1 % of
    its own, or -1 (the other direction of the same two-way road)."""
    m = tails.shape[0]
    key = tails.astype(np.int64) * n + heads.astype(np.int64)
    order = np.argsort(key, kind="mergesort")  # stable: slot order within a key
    skey = key[order]
    out = np.full(m, -1, dtype=np.int64)
    for s in range(m):
        want = np.int64(heads[s]) * n + np.int64(tails[s])
        j = np.searchsorted(skey, want)
        tol = 0.01 * max(length[s], 1e-9)
        while j < m and skey[j] == want:
            r = order[j]
            if r != s and abs(length[r] - length[s]) <= tol:
                out[s] = r
                break
            j += 1
    return out


@njit(cache=True, inline="always")
def _place(hk, hv, pos, i, key, val):
    """Write heap entry ``i`` and record where its node now sits."""
    hk[i] = key
    hv[i] = val
    pos[val] = i


@njit(cache=True, inline="always")
def _sift_up4(hk, hv, pos, i, key, val):
    """Put ``(key, val)`` at position ``i`` of the indexed 4-ary heap or above it."""
    while i > 0:
        p = (i - 1) >> 2
        if hk[p] <= key:
            break
        _place(hk, hv, pos, i, hk[p], hv[p])
        i = p
    _place(hk, hv, pos, i, key, val)


@njit(cache=True, inline="always")
def _sift_down4(hk, hv, pos, size, key, val):
    """Put ``(key, val)`` at the root of the indexed 4-ary heap ``[:size]`` or below it."""
    i = 0
    while True:
        c = 4 * i + 1
        if c >= size:
            break
        best = c
        bk = hk[c]  # the smallest child's key, kept in a register
        for j in range(c + 1, min(c + 4, size)):
            if hk[j] < bk:
                bk = hk[j]
                best = j
        if bk >= key:
            break
        _place(hk, hv, pos, i, bk, hv[best])
        i = best
    _place(hk, hv, pos, i, key, val)


@njit(cache=True)
def dijkstra_all(indptr, heads, tt, closes, source, depart, margin):
    """Cost (earliest arrival) at every node from one source: a full Dijkstra search.

    A one-to-all search keeps almost every node in its queue once, so it uses an *indexed*
    4-ary heap with decrease-key (one entry per node, ``pos`` says where) instead of the lazy
    heap of the point-to-point kernels, which holds one entry per improved label (up to one
    per slot) and is slower here. ``closes`` as in :func:`td_search` (empty: no fire).

    Returns
    -------
    time : (n,) float64, ``inf`` where unreachable.
    pred_slot : (n,) int64, the slot each node is reached by, ``-1`` at the source and at
        unreached nodes.
    """
    n = indptr.shape[0] - 1
    fire = closes.shape[0] > 0
    time = np.full(n, INF)
    pred = np.full(n, -1, dtype=np.int64)
    pos = np.full(n, -1, dtype=np.int64)  # heap position; -1 never queued, -2 settled
    hk = np.empty(n, dtype=np.float64)
    hv = np.empty(n, dtype=np.int64)
    time[source] = depart
    _place(hk, hv, pos, 0, depart, source)
    size = 1
    while size > 0:
        u = hv[0]
        tu = hk[0]
        pos[u] = -2
        size -= 1
        if size > 0:
            _sift_down4(hk, hv, pos, size, hk[size], hv[size])
        for s in range(indptr[u], indptr[u + 1]):
            v = heads[s]
            pv = pos[v]
            if pv == -2:
                continue
            te = tu + tt[s]
            if te < time[v] and not (fire and te + margin > closes[s]):
                time[v] = te
                pred[v] = s
                if pv == -1:  # a new entry at the bottom, else decrease its key where it is
                    pv = size
                    size += 1
                _sift_up4(hk, hv, pos, pv, te, v)
    return time, pred
