"""A binary min-heap of (key, value) pairs for numba kernels.

The heap lives in two parallel 1-D arrays, ``keys`` (float64) and ``vals`` (int64), plus an
explicit ``size``: the entries ``keys[:size]`` / ``vals[:size]`` form the heap, with
``keys[(i - 1) // 2] <= keys[i]``.

Ties are resolved deterministically: a pushed key moves up only past parents with a strictly
larger key, a popped hole is filled from the smaller child (the left one on a tie) and the
last entry settles above children that are not strictly smaller. Searches that pop equal keys
therefore settle nodes in the same order on every run.

Typical use inside an ``@njit`` kernel::

    keys = np.empty(1024, dtype=np.float64)
    vals = np.empty(1024, dtype=np.int64)
    size = 0
    keys, vals, size = heap_push(keys, vals, size, 0.0, source)
    while size > 0:
        key, node, size = heap_pop(keys, vals, size)
        ...

:func:`heap_push` returns new arrays of twice the capacity when the old ones are full, so
always rebind all three results. Handing arrays back costs numba a reference-count update per
push; a kernel that knows an upper bound on its pushes (a label-setting search pushes at most
once per edge) can instead :func:`heap_reserve` that capacity once and push with
:func:`heap_insert`, which leaves the arrays in place. The results are the same either way.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["heap_push", "heap_pop", "heap_insert", "heap_reserve"]


@njit(cache=True)
def heap_reserve(keys, vals, size, need):
    """Arrays with room for at least ``need`` entries, holding the heap's ``size`` entries.

    Parameters
    ----------
    keys : numpy.ndarray
        (capacity,) float64, the heap keys in ``keys[:size]``.
    vals : numpy.ndarray
        (capacity,) int64, the value stored with each key.
    size : int
        Number of entries in the heap.
    need : int
        Capacity wanted (entries).

    Returns
    -------
    keys : numpy.ndarray
        The input array if its capacity is at least ``need``, else a copy of the live entries
        in an array whose capacity is doubled (from 16 for an empty one) until it holds
        ``need``.
    vals : numpy.ndarray
        The value array, grown together with ``keys``.
    """
    cap = keys.shape[0]
    if cap >= need:
        return keys, vals
    while cap < need:
        cap = 2 * cap if cap > 0 else 16
    nk = np.empty(cap, dtype=keys.dtype)
    nv = np.empty(cap, dtype=vals.dtype)
    nk[:size] = keys[:size]
    nv[:size] = vals[:size]
    return nk, nv


@njit(cache=True)
def heap_insert(keys, vals, size, key, val):
    """Insert ``(key, val)`` into arrays that have room for it (see :func:`heap_reserve`).

    Parameters
    ----------
    keys : numpy.ndarray
        (capacity,) float64, the heap keys in ``keys[:size]``; ``capacity > size`` (not
        checked).
    vals : numpy.ndarray
        (capacity,) int64, the value stored with each key.
    size : int
        Number of entries in the heap.
    key : float
        The key to insert (any unit; smaller pops first).
    val : int
        The value to store with it.

    Returns
    -------
    int
        ``size + 1``; the arrays are updated in place.
    """
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if keys[p] <= key:
            break
        keys[i] = keys[p]
        vals[i] = vals[p]
        i = p
    keys[i] = key
    vals[i] = val
    return size + 1


@njit(cache=True, inline="always")
def heap_push(keys, vals, size, key, val):
    """Insert ``(key, val)``, growing the arrays when they are full.

    Parameters
    ----------
    keys, vals, size, key, val
        As for :func:`heap_insert`, except that the arrays may be full.

    Returns
    -------
    keys : numpy.ndarray
        The key array: the input one, or a copy of twice the capacity (16 for an empty one)
        when it was full.
    vals : numpy.ndarray
        The value array, grown together with ``keys``.
    size : int
        ``size + 1``.
    """
    if size >= keys.shape[0]:
        keys, vals = heap_reserve(keys, vals, size, size + 1)
    return keys, vals, heap_insert(keys, vals, size, key, val)


@njit(cache=True)
def heap_pop(keys, vals, size):
    """Remove the entry with the smallest key.

    Parameters
    ----------
    keys : numpy.ndarray
        (capacity,) float64, the heap keys in ``keys[:size]``.
    vals : numpy.ndarray
        (capacity,) int64, the value stored with each key.
    size : int
        Number of entries in the heap, at least 1 (not checked).

    Returns
    -------
    key : float
        The smallest key.
    val : int
        The value stored with it.
    size : int
        ``size - 1``; the arrays are updated in place.
    """
    key = keys[0]
    val = vals[0]
    size -= 1
    # one exit path (the last entry is written back even when the heap is now empty): numba
    # then needs no reference-count update of the arrays per call
    lk = keys[size]
    lv = vals[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and keys[c + 1] < keys[c]:
            c += 1
        if keys[c] >= lk:
            break
        keys[i] = keys[c]
        vals[i] = vals[c]
        i = c
    keys[i] = lk
    vals[i] = lv
    return key, val, size
