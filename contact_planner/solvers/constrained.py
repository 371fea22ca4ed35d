"""Drift-constrained planning: maximise the gain while additive side quantities stay bounded.

Side tables h_c (N, M) are additive like the gains (net rotation per cycle,
off-axis travel for a heading); the constraint is |sum_j h_c[I(j), j]| <= b_c.
- `lagrangian`: solve the exact K-arc problem for g - mu . h over a grid of
  multipliers and keep the best feasible labelling (cheap; can miss feasible
  gaits behind a duality gap).
- `exact_rotation`: dynamic programme over segments whose state carries the
  pattern, the number of switches used and the accumulated side quantity,
  discretised into bins of width b / bins_per_bound (each segment's
  contribution rounded to whole bins); the ring is closed by fixing the first
  segment's pattern. The true value of the side quantity is recomputed at the
  end; if rounding let it exceed the bound, the DP bound is tightened and the
  search repeated, so the returned gait always meets the bound.
"""

from __future__ import annotations

import time

import numpy as np

from contact_planner.solvers import ring_dp
from contact_planner.solvers.base import Solution, check_gains, labelling_value

NEG = -np.inf


def side_totals(sides: np.ndarray, labels: np.ndarray) -> np.ndarray:
    lab = np.asarray(labels)
    return sides[:, lab, np.arange(len(lab))].sum(1)


def lagrangian(gains: np.ndarray, sides: np.ndarray, bounds: np.ndarray, arcs: int, grid: int = 41) -> Solution:
    """Best feasible K-arc labelling over a grid of multipliers (one or two side quantities)."""
    t0 = time.perf_counter()
    g = check_gains(gains)
    sides = np.asarray(sides, float).reshape(-1, *g.shape)
    bounds = np.asarray(bounds, float).reshape(-1)
    c = len(sides)
    if c > 2:
        raise ValueError("the multiplier search handles at most two side quantities")
    scale = np.abs(g).max() / np.maximum(np.abs(sides).reshape(c, -1).max(1), 1e-300)
    axis = np.concatenate([-np.geomspace(1e-3, 1e2, grid // 2)[::-1], [0.0], np.geomspace(1e-3, 1e2, grid // 2)])
    mus = np.array(np.meshgrid(*([axis] * c), indexing="ij")).reshape(c, -1).T * scale
    best, best_sol, tried = NEG, None, 0
    closest: tuple[float, np.ndarray] = (np.inf, np.zeros(g.shape[1], int))
    for mu in mus:
        sol = ring_dp.solve_k(g - np.tensordot(mu, sides, 1), arcs)
        tried += 1
        tot = side_totals(sides, sol.labels)
        value = labelling_value(g, sol.labels)
        excess = float(np.max(np.abs(tot) - bounds))
        if excess <= 0 and value > best:
            best, best_sol = value, sol.labels
        if excess < closest[0]:
            closest = (excess, sol.labels)
    feasible = best_sol is not None
    labels = best_sol if best_sol is not None else closest[1]
    return Solution(labels, labelling_value(g, labels), "lagrangian", time.perf_counter() - t0,
                    {"feasible": feasible, "multipliers_tried": tried,
                     "side_totals": side_totals(sides, labels).tolist()})


def _dp(g, h, switch_cap, bound_bins, bw, starts, keep_choices=False):
    """Segment DP with state (start pattern s, pattern I, switches k, rotation bin); see module doc."""
    n, m = g.shape
    d = np.rint(h / bw).astype(np.int64)  # (N, M) bins per segment
    reach = np.abs(d).max(0)
    remaining = np.concatenate([np.cumsum(reach[::-1])[::-1][1:], [0]])  # bins still changeable after j
    # the live range at segment j: reachable from 0 (cumulative reach) and able to return within the bound
    cum = np.cumsum(reach)
    half = int(np.max(np.minimum(cum, bound_bins + remaining))) + 1
    nb = 2 * half + 1
    ns, k1 = len(starts), switch_cap + 1
    v = np.full((ns, n, k1, nb), NEG)
    # a first segment that already turns beyond what the rest can bring back is dead (and may lie
    # outside the window: |bin| <= half - 1 holds for every live state, not for every first shift)
    live0 = np.abs(d[starts, 0]) <= bound_bins + remaining[0]
    v[np.arange(ns)[live0], starts[live0], 0, half + d[starts[live0], 0]] = g[starts[live0], 0]
    bins = np.arange(nb) - half
    choices = []
    for j in range(1, m):
        # switch: best previous pattern per (s, k-1, bin), any new pattern
        best_prev = v.max(1)  # (s, k, B)
        arg_prev = v.argmax(1) if keep_choices else None
        sw = np.full_like(v, NEG)
        sw[:, :, 1:, :] = best_prev[:, None, :-1, :]
        stay_better = v >= sw
        cur = np.where(stay_better, v, sw)
        # shift every pattern's row by its rotation bins for segment j (slices, no fancy indexing)
        shifted = np.full_like(cur, NEG)
        for i in range(n):
            sh = int(d[i, j])
            if abs(sh) >= nb:  # every state would leave the window: all dead
                continue
            if sh >= 0:
                shifted[:, i, :, sh:] = cur[:, i, :, : nb - sh]
            else:
                shifted[:, i, :, : nb + sh] = cur[:, i, :, -sh:]
        shifted += g[:, j][None, :, None, None]
        # prune states that can no longer return within the bound
        dead = np.abs(bins) > bound_bins + remaining[j]
        shifted[..., dead] = NEG
        if keep_choices:
            choices.append((stay_better, arg_prev, d[:, j]))
        v = shifted
    # close the ring: a switch at sample 0 if the last pattern differs from the first
    ks = np.arange(k1)
    closing = np.zeros((ns, n, k1, 1), int) + ks[None, None, :, None]
    closing = closing + (np.arange(n)[None, :, None, None] != np.asarray(starts)[:, None, None, None])
    ok = (closing <= switch_cap) & (np.abs(bins)[None, None, None, :] <= bound_bins)
    final = np.where(ok, v, NEG)
    return final, choices, half


def exact_rotation(gains: np.ndarray, side: np.ndarray, bound: float, arcs: int, bins_per_bound: int = 4,
                   max_patterns: int = 96) -> Solution:
    """Best labelling with at most K switches (K arcs) and |sum side| <= bound, rotation in the state."""
    t0 = time.perf_counter()
    g = check_gains(gains)
    h = np.asarray(side, float)
    n, m = g.shape
    if not bound > 0:
        raise ValueError(f"the rotation bound must be positive, got {bound}")
    if n > max_patterns:
        raise ValueError(f"the exact drift-constrained DP is for at most {max_patterns} patterns (have {n}); "
                         "use the Lagrangian search")
    switch_cap = 0 if arcs == 1 else arcs
    bw = bound / bins_per_bound
    bound_bins = bins_per_bound
    starts = np.arange(n)
    for attempt in range(12):
        final, _, half = _dp(g, h, switch_cap, bound_bins, bw, starts)
        flat = final.reshape(n, -1)
        s = int(np.argmax(flat.max(1)))
        if not np.isfinite(flat[s].max()):
            raise ValueError("no gait meets the rotation bound with these switches")
        final_s, choices, half = _dp(g, h, switch_cap, bound_bins, bw, np.array([s]), keep_choices=True)
        labels = _backtrack(final_s[0], choices, s, half)
        true = float(h[labels, np.arange(m)].sum())
        if abs(true) <= bound + 1e-12:
            return Solution(labels, labelling_value(g, labels), "exact_rotation", time.perf_counter() - t0,
                            {"rotation": true, "bound": bound, "bin_width": bw, "attempts": attempt + 1})
        bound_bins -= 1  # rounding let it through: tighten and search again
        if bound_bins < 0:
            break
    raise ValueError("no gait meets the rotation bound once rounding is accounted for; use more bins")


def _backtrack(final: np.ndarray, choices: list, s: int, half: int) -> np.ndarray:
    n, k1, nb = final.shape
    i, k, b = (int(v) for v in np.unravel_index(int(np.argmax(final)), final.shape))
    m = len(choices) + 1
    labels = np.empty(m, int)
    labels[m - 1] = i
    for j in range(m - 1, 0, -1):
        stay, arg_prev, shift = choices[j - 1]
        src_b = b - int(shift[i])  # the bin before segment j's shift
        if stay[0, i, k, src_b]:
            b = src_b
        else:
            i, k, b = int(arg_prev[0, k - 1, src_b]), k - 1, src_b
        labels[j - 1] = i
    assert labels[0] == s
    return labels
