"""Compiled kernels (numba): the grid A* search and the flow layer's disk inflation.

Imported lazily (on the first A* query or the first flow inflation wider than one cell), so
``import flowplan`` does not pay numba's import. Each kernel is compiled once per machine and
cached on disk (``@njit(cache=True)``): numba writes the cache next to this file when that
folder is writable, else into the user's cache folder (``~/.cache/numba`` style, or
``$NUMBA_CACHE_DIR`` when set). Where no cache location is writable at all, the kernels are
compiled in memory instead on every process's first call (about 1–2 s, see docs/flowplan.md).

Why numba rather than Cython or a C extension: it is a plain wheel (numba + llvmlite) that
installs with the README's ``pip install -e ".[test]"`` and needs no compiler on the machine,
and the source stays Python next to its reference implementation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["astar_search", "inflate_disk"]


def _jit(fn):
    """``njit(cache=True)``, or an in-memory ``njit`` where no cache folder is writable."""
    try:
        return njit(cache=True, boundscheck=False)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available"
        return njit(cache=False, boundscheck=False)(fn)


_SQRT2_M1 = math.sqrt(2.0) - 1.0


@_jit
def _heuristic(i, j, v, t, ti, tj, r, hscale, fwd, back, active, na):  # pragma: no cover
    """h of cell ``v`` = (i, j) toward ``t`` = (ti, tj): the octile distance [m] times the
    smallest multiplier, raised by the ``na`` active landmarks' ALT bounds."""
    a = abs(i - ti)
    b = abs(j - tj)
    hv = r * (max(a, b) + _SQRT2_M1 * min(a, b)) * hscale
    for q in range(na):
        k = active[q]
        v1 = fwd[k, t] - fwd[k, v]
        v2 = back[k, v] - back[k, t]
        if v1 > hv:
            hv = v1
        if v2 > hv:
            hv = v2
    return hv


@_jit
def astar_search(ec, cols, offs, mdi, mdj, s, t, r, hscale, fwd, back, nactive, active, stamp, g, h,
                 parent, gen, hp):  # pragma: no cover - compiled
    """A* from flat cell ``s`` to ``t`` on the 8-slot edge costs ``ec`` (n·8,) [m].

    ``stamp``/``g``/``h``/``parent`` (n,) are the workspace, reused across queries: a cell's
    entries are valid only where ``stamp`` equals this query's ``2·gen`` (touched) or
    ``2·gen + 1`` (closed), so nothing is re-initialised per query. ``gen`` (1,) int64 is
    advanced here. The heap arrays are grown (and returned) when full.

    Returns ``(cost, expanded, path ((L, 2) cells (i, j), start → goal), hp)``; ``cost = inf``
    and an empty path when ``t`` is unreachable. ``hp`` is the heap, rows ``(f, g, cell)``
    float64 (a cell index is exact in a float below 2^53; one row per entry keeps an entry in
    one cache line, where three separate arrays cost three misses per move). Heap keys are
    ``f`` quantised to ``1e-13·h(s)`` (see below), ties going to the larger ``g``.
    """
    gen[0] += 1
    if 2 * gen[0] + 1 >= 2147483647:  # int32 stamps exhausted: one full reset per 1e9 queries
        stamp[:] = 0
        gen[0] = 1
    seen = np.int32(2 * gen[0])
    done = np.int32(seen + 1)
    ti = t // cols
    tj = t - ti * cols
    # ALT: of the landmarks whose tables reach t, the ``nactive`` with the best bound at s
    # (ties: the lower index), chosen by insertion into ``active``.
    na = 0
    best = np.empty(max(nactive, 1), np.float64)
    for k in range(fwd.shape[0]):
        if not (math.isfinite(fwd[k, t]) and math.isfinite(back[k, t])):
            continue
        bk = max(fwd[k, t] - fwd[k, s], back[k, s] - back[k, t])
        pos = na
        while pos > 0 and best[pos - 1] < bk:
            pos -= 1
        if pos >= nactive:
            continue
        last = na if na < nactive else nactive - 1
        for q in range(last, pos, -1):
            best[q] = best[q - 1]
            active[q] = active[q - 1]
        best[pos] = bk
        active[pos] = k
        if na < nactive:
            na += 1

    # h(s)
    si = s // cols
    hs = _heuristic(si, s - si * cols, s, t, ti, tj, r, hscale, fwd, back, active, na)
    # Keys are f in units of 1e-13·h(s): rounding noise (~1e-16·f per move) no longer
    # splits ties, so the larger-g rule decides them. Closed cells are not reopened, so a
    # path of L moves can come out at most ~L units (5e-10 relative at L = 5000) above the
    # optimum; measured: equal to 1e-13 (tests, benchmarks/RESULTS.md).
    invq = 1e13 / hs if hs > 0.0 else 1e13
    stamp[s] = seen
    g[s] = 0.0
    h[s] = hs
    parent[s] = -1
    hp[0, 0] = math.floor(hs * invq + 0.5)
    hp[0, 1] = 0.0
    hp[0, 2] = s
    size = 1
    expanded = 0
    while True:
        state, size, expanded = _astar_core(
            ec, cols, offs, mdi, mdj, t, r, hscale, fwd, back, active, na, invq, ti, tj,
            stamp, g, h, parent, seen, done, hp, size, expanded)
        if state != 2:
            break
        # The heap is full: grow it here, outside the hot loop (rebinding arrays inside the
        # loop made numba's reference counting cost ~40 % of the search), and resume.
        nh = np.empty((2 * hp.shape[0], 3), np.float64)
        nh[:size] = hp[:size]
        hp = nh
    found = state == 1
    if not found:
        return np.inf, expanded, np.empty((0, 2), np.int64), hp
    length = 1
    node = t
    while node != s:
        node = parent[node]
        length += 1
    path = np.empty((length, 2), np.int64)
    node = t
    for q in range(length - 1, -1, -1):
        path[q, 0] = node // cols
        path[q, 1] = node - (node // cols) * cols
        node = parent[node]
    return g[t], expanded, path, hp


@_jit
def _astar_core(ec, cols, offs, mdi, mdj, t, r, hscale, fwd, back, active, na, invq, ti,
                tj, stamp, g, h, parent, seen, done, hp, size,
                expanded):  # pragma: no cover - compiled
    """The search loop of :func:`astar_search`; returns ``(state, size, expanded)`` with
    state 1 = goal popped, 0 = heap exhausted, 2 = heap full (grow it and call again)."""
    cap = hp.shape[0]
    while size > 0:
        if size + 8 > cap:  # room for this node's pushes, else let the caller grow the heap
            return 2, size, expanded
        # pop the minimum (f, then larger g)
        u = np.int64(hp[0, 2])
        gu_e = hp[0, 1]
        size -= 1
        if size > 0:
            lf = hp[size, 0]
            lg = hp[size, 1]
            lv = hp[size, 2]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= size:
                    break
                c2 = c + 1
                if c2 < size and (hp[c2, 0] < hp[c, 0]
                                  or (hp[c2, 0] == hp[c, 0] and hp[c2, 1] > hp[c, 1])):
                    c = c2
                if hp[c, 0] < lf or (hp[c, 0] == lf and hp[c, 1] > lg):
                    hp[i, 0] = hp[c, 0]
                    hp[i, 1] = hp[c, 1]
                    hp[i, 2] = hp[c, 2]
                    i = c
                else:
                    break
            hp[i, 0] = lf
            hp[i, 1] = lg
            hp[i, 2] = lv
        if stamp[u] == done or gu_e > g[u]:
            continue  # stale entry (lazy deletion)
        stamp[u] = done
        expanded += 1
        if u == t:
            return 1, size, expanded
        gu = g[u]
        base = u * 8
        ui = u // cols  # one division per settled cell; neighbours add the move's steps
        uj = u - ui * cols
        for k8 in range(8):
            c_uv = ec[base + k8]
            if c_uv == np.inf:
                continue
            v = u + offs[k8]
            ng = gu + c_uv
            sv = stamp[v]
            if sv == done:  # consistent heuristic: a closed cell's g is final
                continue
            if sv == seen:
                if ng >= g[v]:
                    continue
                hv = h[v]
            else:
                hv = _heuristic(ui + mdi[k8], uj + mdj[k8], v, t, ti, tj, r, hscale, fwd, back,
                                active, na)
                h[v] = hv
            stamp[v] = seen
            g[v] = ng
            parent[v] = u
            fv = math.floor((ng + hv) * invq + 0.5)
            # sift up
            i = size
            size += 1
            while i > 0:
                p = (i - 1) >> 1
                if fv < hp[p, 0] or (fv == hp[p, 0] and ng > hp[p, 1]):
                    hp[i, 0] = hp[p, 0]
                    hp[i, 1] = hp[p, 1]
                    hp[i, 2] = hp[p, 2]
                    i = p
                else:
                    break
            hp[i, 0] = fv
            hp[i, 1] = ng
            hp[i, 2] = v
    return 0, size, expanded


@_jit
def inflate_disk(strength, radius2, n):  # pragma: no cover - compiled
    """Index of the cell each cell takes its flow field from: the strongest within the disk.

    ``strength`` (rows, cols) float64 ``>= 0``; the disk holds the offsets ``(di, dj)`` with
    ``di² + dj² <= radius2`` and ``|di|, |dj| <= n``. The rule of the former offset scan, kept
    exactly: a cell keeps its own field unless some cell in its disk is strictly stronger;
    then it takes the first strongest in ``(di, dj)`` lexicographic order. Computed row offset
    by row offset with a sliding-window maximum (a monotonic deque, first index on ties), so
    the work is ``O(rows·cols·(2n + 1))`` instead of ``O(rows·cols·n²)``.

    Returns the flat source index (rows, cols) int64.
    """
    rows, cols = strength.shape
    best_s = strength.copy()
    src = np.empty((rows, cols), np.int64)
    for i in range(rows):
        for j in range(cols):
            src[i, j] = i * cols + j
    dq = np.empty(cols, np.int64)
    wmax = np.empty(cols, np.float64)
    warg = np.empty(cols, np.int64)
    for di in range(-n, n + 1):
        w = 0
        while (w + 1) <= n and di * di + (w + 1) * (w + 1) <= radius2:
            w += 1
        if di * di > radius2:
            continue
        for i in range(rows):
            ii = i + di
            if ii < 0 or ii >= rows:
                continue
            row = strength[ii]
            # sliding max over columns [j - w, j + w], first (lowest) index on ties
            head = 0
            tail = 0
            nxt = 0  # next column to enter the window
            for j in range(cols):
                hi = j + w
                if hi > cols - 1:
                    hi = cols - 1
                while nxt <= hi:
                    x = row[nxt]
                    while tail > head and row[dq[tail - 1]] < x:  # keep earlier equals
                        tail -= 1
                    dq[tail] = nxt
                    tail += 1
                    nxt += 1
                lo = j - w
                while dq[head] < lo:
                    head += 1
                wmax[j] = row[dq[head]]
                warg[j] = dq[head]
            for j in range(cols):
                if wmax[j] > best_s[i, j]:
                    best_s[i, j] = wmax[j]
                    src[i, j] = ii * cols + warg[j]
    return src
