"""The numba key/value min-heap against the standard library's heapq."""

from __future__ import annotations

import heapq

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from geofire.heap import heap_insert, heap_pop, heap_push, heap_reserve


def _check_invariant(keys: np.ndarray, size: int) -> None:
    for i in range(1, size):
        assert keys[(i - 1) // 2] <= keys[i]


# an operation is a key to push (small integers: many duplicates) or None = pop
_OPS = st.lists(st.one_of(st.integers(-5, 5).map(float), st.floats(-1e6, 1e6), st.none()), max_size=300)


@settings(max_examples=200, deadline=None)
@given(ops=_OPS, cap=st.integers(0, 4))
def test_push_pop_matches_heapq(ops: list[float | None], cap: int) -> None:
    keys = np.empty(cap, dtype=np.float64)
    vals = np.empty(cap, dtype=np.int64)
    size = 0
    ref: list[float] = []
    pushed: dict[int, float] = {}  # live value -> its key
    for n_op, op in enumerate(ops):
        if op is None:
            if not ref:
                continue
            key, val, size = heap_pop(keys, vals, size)
            assert key == heapq.heappop(ref)
            assert pushed.pop(int(val)) == key  # each value pops once, with its own key
        else:
            val = n_op  # unique
            keys, vals, size = heap_push(keys, vals, size, op, val)
            heapq.heappush(ref, op)
            pushed[val] = op
        assert size == len(ref)
        assert keys.shape[0] >= size and vals.shape[0] == keys.shape[0]
        _check_invariant(keys, size)
        assert sorted(vals[:size].tolist()) == sorted(pushed)
    while ref:  # drain
        key, val, size = heap_pop(keys, vals, size)
        assert key == heapq.heappop(ref)
        assert pushed.pop(int(val)) == key
    assert size == 0 and not pushed


@settings(max_examples=100, deadline=None)
@given(ops=_OPS)
def test_insert_into_reserved_arrays_is_push(ops: list[float | None]) -> None:
    # the kernels with a bound on their pushes reserve it once and insert: same heap, same pops
    ka, va = np.empty(1, dtype=np.float64), np.empty(1, dtype=np.int64)
    kb, vb = heap_reserve(np.empty(0), np.empty(0, dtype=np.int64), 0, len(ops))
    sa = sb = 0
    for n_op, op in enumerate(ops):
        if op is None:
            if sa == 0:
                continue
            ra, rb = heap_pop(ka, va, sa), heap_pop(kb, vb, sb)
            assert ra == rb
            sa, sb = ra[2], rb[2]
        else:
            ka, va, sa = heap_push(ka, va, sa, op, n_op)
            sb = heap_insert(kb, vb, sb, op, n_op)
        assert sa == sb
        assert ka[:sa].tolist() == kb[:sb].tolist() and va[:sa].tolist() == vb[:sb].tolist()


def test_reserve() -> None:
    keys = np.array([1.0, 2.0, 3.0])
    vals = np.array([7, 8, 9], dtype=np.int64)
    k2, v2 = heap_reserve(keys, vals, 2, 3)  # room already: the same arrays
    assert np.shares_memory(k2, keys) and np.shares_memory(v2, vals)
    k3, v3 = heap_reserve(keys, vals, 2, 10)  # doubled until it fits: 3 -> 6 -> 12
    assert k3.shape[0] == v3.shape[0] == 12
    assert k3[:2].tolist() == [1.0, 2.0] and v3[:2].tolist() == [7, 8]
    k4, _ = heap_reserve(np.empty(0), np.empty(0, dtype=np.int64), 0, 20)
    assert k4.shape[0] == 32


def test_growth_doubles_and_keeps_entries() -> None:
    keys = np.empty(2, dtype=np.float64)
    vals = np.empty(2, dtype=np.int64)
    size = 0
    caps = []
    for v, k in enumerate([5.0, 3.0, 4.0, 1.0, 2.0]):
        keys, vals, size = heap_push(keys, vals, size, k, v)
        caps.append(keys.shape[0])
    assert caps == [2, 2, 4, 4, 8]
    out = []
    while size:
        k, v, size = heap_pop(keys, vals, size)
        out.append((k, int(v)))
    assert out == [(1.0, 3), (2.0, 4), (3.0, 1), (4.0, 2), (5.0, 0)]
    # an empty array grows too
    keys, vals, size = heap_push(np.empty(0), np.empty(0, dtype=np.int64), 0, 7.0, 9)
    assert size == 1 and keys.shape[0] == 16 and (keys[0], vals[0]) == (7.0, 9)


def test_equal_keys_pop_in_a_fixed_order() -> None:
    # the kernels' search order (and so their predecessor trees) on ties depends on this
    keys = np.empty(8, dtype=np.float64)
    vals = np.empty(8, dtype=np.int64)
    size = 0
    for v in range(5):
        keys, vals, size = heap_push(keys, vals, size, 1.0, v)
    order = []
    while size:
        _, v, size = heap_pop(keys, vals, size)
        order.append(int(v))
    assert order == [0, 4, 3, 2, 1]


@njit(cache=True)
def _heapsort(a, cap):
    keys = np.empty(cap, dtype=np.float64)
    vals = np.empty(cap, dtype=np.int64)
    size = 0
    for i in range(a.shape[0]):
        keys, vals, size = heap_push(keys, vals, size, a[i], i)
    out_k = np.empty(a.shape[0])
    out_v = np.empty(a.shape[0], dtype=np.int64)
    j = 0
    while size > 0:
        out_k[j], out_v[j], size = heap_pop(keys, vals, size)
        j += 1
    return out_k, out_v


@settings(max_examples=50, deadline=None)
@given(a=st.lists(st.integers(0, 20).map(float), max_size=500), cap=st.integers(1, 8))
def test_inlined_in_a_kernel(a: list[float], cap: int) -> None:
    arr = np.array(a, dtype=np.float64)
    k, v = _heapsort(arr, cap)
    assert k.tolist() == sorted(a)
    assert np.array_equal(arr[v], k)
    assert sorted(v.tolist()) == list(range(len(a)))


def test_search_kernel_grows_a_small_heap() -> None:
    # a caller's heap arrays smaller than the search needs are grown, with the same result
    from geofire.routing.kernels import plain_search_ws

    rng = np.random.default_rng(3)
    n = 400
    u = rng.integers(0, n, 4 * n)
    v = rng.integers(0, n, 4 * n)
    order = np.argsort(u, kind="stable")
    u, v = u[order], v[order]
    indptr = np.searchsorted(u, np.arange(n + 1)).astype(np.int64)
    heads = v.astype(np.int64)
    tt = rng.integers(1, 4, heads.size).astype(np.float64)  # integer times: many equal keys
    x = rng.uniform(0, 10, n)
    y = rng.uniform(0, 10, n)
    goal = np.zeros(n, dtype=np.bool_)
    goal[n - 1] = True
    empty = np.empty(0)

    def run(cap: int) -> tuple:
        time = np.full(n, np.inf)
        pslot = np.full(n, -1, dtype=np.int64)
        done = np.zeros(n, dtype=np.bool_)
        touched = np.empty(n, dtype=np.int64)
        out = plain_search_ws(indptr, heads, tt, empty, x, y, 0, 0.0, goal, empty, empty, 0.0, 0.0, np.inf,
                              time, pslot, done, touched, np.empty(cap), np.empty(cap, dtype=np.int64))
        return tuple(out), time.tolist(), pslot.tolist()

    assert run(1) == run(heads.size + 2)
