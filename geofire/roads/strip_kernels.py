"""Numba kernels of :mod:`geofire.roads.windowed`: one strip of a skeleton cut into pieces.

Imported on first use only (numba compiles, and caches, them then).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["pieces"]


@njit(cache=True)
def grow(buf: np.ndarray, n: int) -> np.ndarray:
    return np.concatenate((buf, np.empty_like(buf))) if n >= buf.shape[0] else buf


@njit(cache=True)
def two_neighbours(sk: np.ndarray, x: int, offs: np.ndarray) -> tuple[int, int]:
    first = -1
    second = -1
    for o in offs:
        if sk[x + o]:
            if first < 0:
                first = x + o
            else:
                second = x + o
    return first, second


@njit(cache=True)
def walk(sk: np.ndarray, lab: np.ndarray, offs: np.ndarray, visited: np.ndarray, pix: np.ndarray,
         npx: int, x: int, cur: int, a0: int, a1: int, loop: bool) -> tuple[np.ndarray, int, int]:
    # from x into its neighbour cur along core chain pixels: to the first pixel that is not
    # one (returned), or round a loop back to x
    prev = x
    while not (loop and cur == x):
        pix = grow(pix, npx)
        pix[npx] = cur
        npx += 1
        visited[cur] = 1
        other = -1
        for o in offs:
            if sk[cur + o] and cur + o != prev:
                other = cur + o
                break
        if not loop and not (a0 <= other < a1 and lab[other] == 0):
            return pix, npx, other
        prev = cur
        cur = other
    return pix, npx, -1


@njit(cache=True)
def pieces(sk: np.ndarray, lab: np.ndarray, W2: np.int64, lo: np.int64, hi: np.int64
           ) -> tuple[np.ndarray, np.ndarray]:
    # sk: flat uint8 skeleton of the strip window (a zero column each side); lab: flat node
    # label (0 = not a node pixel); core rows lo..hi-1. A piece is a run of core chain pixels
    # (2 neighbours); it ends where the next pixel is not one (a node pixel, or a chain pixel
    # across the seam). Record: start, stop into the pixels, the pixel beyond each end
    # (-1, -1: a loop inside the core, walked from its first pixel).
    offs = np.array([-W2 - 1, -W2, -W2 + 1, -1, 1, W2 - 1, W2, W2 + 1], dtype=np.int64)
    visited = np.zeros(sk.shape[0], dtype=np.uint8)
    pix = np.empty(4096, dtype=np.int64)
    rec = np.empty((256, 4), dtype=np.int64)
    npx = 0
    nrec = 0
    a0 = int(lo * W2)
    a1 = int(hi * W2)
    for sweep in range(2):  # 0: pieces with ends, 1: what is left, loops inside the core
        for x in range(a0, a1):
            if sk[x] == 0 or lab[x] != 0 or visited[x]:
                continue
            nb0, nb1 = two_neighbours(sk, x, offs)
            ext0 = not (a0 <= nb0 < a1 and lab[nb0] == 0)
            ext1 = not (a0 <= nb1 < a1 and lab[nb1] == 0)
            if sweep == 0 and not (ext0 or ext1):
                continue
            rec = grow(rec, nrec)
            start = npx
            pix = grow(pix, npx)
            pix[npx] = x
            npx += 1
            visited[x] = 1
            if sweep == 1:
                b0 = -1
                pix, npx, b1 = walk(sk, lab, offs, visited, pix, npx, x, nb0, a0, a1, True)
            elif ext0 and ext1:
                b0, b1 = nb0, nb1
            else:
                b0 = nb0 if ext0 else nb1
                pix, npx, b1 = walk(sk, lab, offs, visited, pix, npx, x, nb1 if ext0 else nb0, a0, a1, False)
            rec[nrec, 0] = start
            rec[nrec, 1] = npx
            rec[nrec, 2] = b0
            rec[nrec, 3] = b1
            nrec += 1
    return pix[:npx], rec[:nrec]
