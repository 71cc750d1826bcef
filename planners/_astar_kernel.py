"""Compiled A* kernel on the padded voxel graph of :mod:`quadopt.planners._voxel_graph` (private).

The kernel takes contiguous arrays allocated by the caller and never allocates. State lives
in those arrays, so a search can run in slices of ``max_expansions`` and resume (the caller
checks the clock between slices). Node bookkeeping is packed in one byte per voxel
(``FREE | GOAL | OPEN | CLOSED``); the open list is an indexed binary heap with decrease-key,
so it holds each node at most once and never grows beyond the node count.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["FREE", "GOAL", "OPEN", "CLOSED", "SOURCE", "FOUND", "EXHAUSTED", "BUDGET",
           "I_HEAP_SIZE", "I_BEST_NODE", "I_EXPANSIONS", "I_STARTED", "astar_search"]

FREE = np.uint8(1)
GOAL = np.uint8(2)
OPEN = np.uint8(4)
CLOSED = np.uint8(8)
#: ``parent`` value of a node reached from the start point.
SOURCE = np.uint8(26)

#: Return codes.
FOUND, EXHAUSTED, BUDGET = 0, 1, 2

#: Slots of the int64 state array.
I_HEAP_SIZE, I_BEST_NODE, I_EXPANSIONS, I_STARTED = 0, 1, 2, 3


@numba.njit(cache=True, nogil=True, inline="always")
def _sift_up(heap, key, pos, i):  # pragma: no cover - compiled
    node = heap[i]
    k = key[i]
    while i > 0:
        p = (i - 1) >> 1
        if key[p] <= k:
            break
        heap[i] = heap[p]
        key[i] = key[p]
        pos[heap[i]] = i
        i = p
    heap[i] = node
    key[i] = k
    pos[node] = i


@numba.njit(cache=True, nogil=True, inline="always")
def _sift_down(heap, key, pos, i, n):  # pragma: no cover - compiled
    node = heap[i]
    k = key[i]
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and key[c + 1] < key[c]:
            c += 1
        if key[c] >= k:
            break
        heap[i] = heap[c]
        key[i] = key[c]
        pos[heap[i]] = i
        i = c
    heap[i] = node
    key[i] = k
    pos[node] = i


@numba.njit(cache=True, nogil=True, error_model="numpy")
def astar_search(mask, strides, offsets, dirs, step_cost, need,
                 origin, resolution, goal, src_nodes, src_cost, dst_nodes, dst_cost,
                 g, parent, heap, key, pos, state, best, max_expansions):  # pragma: no cover
    """Run A* for at most ``max_expansions`` expansions; resumable.

    Args:
        mask: uint8 per padded voxel, FREE/GOAL set by the caller; OPEN/CLOSED kept here, (N,).
        strides: padded flat strides, (3,) int64.
        offsets: flat offset per direction, (26,) int64.
        dirs: direction vectors, (26, 3) int64.
        step_cost: move lengths, m, (26,).
        need: per direction, the bits (direction indices) of the neighbours that must be free:
            the target and the other voxels of the move's bounding box, (26,) int64.
        origin: lower corner of padded voxel (0, 0, 0), m, (3,).
        resolution: voxel size, m, (3,).
        goal: goal point, m, (3,) (the heuristic is the Euclidean distance to it).
        src_nodes, src_cost: start connections (flat node, segment length m).
        dst_nodes, dst_cost: goal connections (flat node, segment length m).
        g: cost-to-come, m, (N,) float64 (read only where OPEN or CLOSED).
        parent: direction index that reached each node, or SOURCE, (N,) uint8.
        heap, key, pos: indexed binary heap (node, f-value m, heap position), (N,) each.
        state: int64 [heap size, best goal connection, expansions, started], (4,).
        best: float64 [best start-to-goal cost found, m], (1,).
        max_expansions: expansion budget of this call.
    Returns:
        FOUND (``state[1]`` is the last voxel, ``best[0]`` the cost), EXHAUSTED (no path), or
        BUDGET (call again to continue).
    """
    n_heap = state[I_HEAP_SIZE]
    n_exp = state[I_EXPANSIONS]
    best_cost = best[0]
    best_node = state[I_BEST_NODE]
    sx = strides[0]
    sy = strides[1]
    rx = resolution[0]
    ry = resolution[1]
    rz = resolution[2]
    if state[I_STARTED] == 0:
        state[I_STARTED] = 1
        for s in range(src_nodes.shape[0]):  # distinct voxels (see connectors)
            v = src_nodes[s]
            mask[v] |= OPEN
            g[v] = src_cost[s]
            parent[v] = SOURCE
            heap[n_heap] = v
            pos[v] = n_heap
            n_heap += 1
        # keys of the sources, then heapify
        for i in range(n_heap):
            v = heap[i]
            ci = v // sx
            rem = v - ci * sx
            cj = rem // sy
            ck = rem - cj * sy
            hx = origin[0] + (ci + 0.5) * rx - goal[0]
            hy = origin[1] + (cj + 0.5) * ry - goal[1]
            hz = origin[2] + (ck + 0.5) * rz - goal[2]
            key[i] = g[v] + np.sqrt(hx * hx + hy * hy + hz * hz)
        for i in range(n_heap // 2, -1, -1):
            if i < n_heap:
                _sift_down(heap, key, pos, i, n_heap)

    budget_end = n_exp + max_expansions
    code = EXHAUSTED
    while True:
        if n_heap == 0:
            code = FOUND if best_node >= 0 else EXHAUSTED
            break
        if key[0] >= best_cost:
            code = FOUND
            break
        if n_exp >= budget_end:
            code = BUDGET
            break
        u = heap[0]
        n_heap -= 1
        if n_heap > 0:
            heap[0] = heap[n_heap]
            key[0] = key[n_heap]
            pos[heap[0]] = 0
            _sift_down(heap, key, pos, 0, n_heap)
        mu = mask[u]
        mask[u] = (mu & ~OPEN) | CLOSED
        n_exp += 1
        gu = g[u]
        if mu & GOAL:
            for t in range(dst_nodes.shape[0]):
                if dst_nodes[t] == u and gu + dst_cost[t] < best_cost:
                    best_cost = gu + dst_cost[t]
                    best_node = u
        ci = u // sx
        rem = u - ci * sx
        cj = rem // sy
        ck = rem - cj * sy
        ux = origin[0] + (ci + 0.5) * rx - goal[0]
        uy = origin[1] + (cj + 0.5) * ry - goal[1]
        uz = origin[2] + (ck + 0.5) * rz - goal[2]
        # free bits of the 26 neighbours, then one mask test per move (target + box corners)
        bits = 0
        for d in range(26):
            if mask[u + offsets[d]] & FREE:
                bits |= 1 << d
        for d in range(26):
            if (bits & need[d]) != need[d]:
                continue
            v = u + offsets[d]
            mv = mask[v]
            if mv & CLOSED:
                continue
            ng = gu + step_cost[d]
            if mv & OPEN:
                if ng >= g[v]:
                    continue
                hx = ux + dirs[d, 0] * rx
                hy = uy + dirs[d, 1] * ry
                hz = uz + dirs[d, 2] * rz
                g[v] = ng
                parent[v] = d
                i = pos[v]
                key[i] = ng + np.sqrt(hx * hx + hy * hy + hz * hz)
                _sift_up(heap, key, pos, i)
            else:
                hx = ux + dirs[d, 0] * rx
                hy = uy + dirs[d, 1] * ry
                hz = uz + dirs[d, 2] * rz
                g[v] = ng
                parent[v] = d
                mask[v] = mv | OPEN
                heap[n_heap] = v
                key[n_heap] = ng + np.sqrt(hx * hx + hy * hy + hz * hz)
                _sift_up(heap, key, pos, n_heap)
                n_heap += 1
    state[I_HEAP_SIZE] = n_heap
    state[I_EXPANSIONS] = n_exp
    state[I_BEST_NODE] = best_node
    best[0] = best_cost
    return code


@numba.njit(cache=True, nogil=True, error_model="numpy")
def trace_back(parent, offsets, node, out):  # pragma: no cover - compiled
    """Write the nodes from the start connection to ``node`` into ``out``; returns their count."""
    n = 0
    while True:
        out[n] = node
        n += 1
        d = parent[node]
        if d == SOURCE:
            break
        node = node - offsets[d]
    # reverse in place
    for i in range(n // 2):
        t = out[i]
        out[i] = out[n - 1 - i]
        out[n - 1 - i] = t
    return n
