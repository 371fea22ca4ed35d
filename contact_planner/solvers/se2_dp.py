"""Exact-K-switch DP on the composed SE(2) displacement of one cycle (the true model).

Input: the per-segment SE(2) elements T (N, M, 3) of a closed shape path
(path_elements.segment_table: dx, dy in m, dtheta in rad, body frame at the
segment's start). One cycle under labelling I(j) is T[I(0), 0] ... T[I(M-1), M-1];
its displacement along a unit direction c in the start frame is
    sum_j c . R(theta_j) T[I(j), j][:2],   theta_j = sum_{i<j} T[I(i), i][2],
additive once the accumulated heading theta_j is in the state. The DP runs
over segments j = 0 .. M-1 with state (start pattern s, current pattern I,
switches so far k, heading bin b). Each state carries the exact heading
of the best path that reached it (not its bin centre), so the value of
every labelling the DP returns is its exact composed displacement under T;
the bins (width `bin_width` rad) only decide which paths compete (paths
within one bin: the better one survives), which is where the DP is
approximate. The ring is closed by the start pattern s: one more switch at
sample 0 if the last pattern differs. The rotation bound is checked on the
exact heading at the end. The whole front k = 0..Kmax comes out of one pass.
Closure modes: "states" keeps s in the state (N times the work); "exact"
gives the same optimum from a few passes without it (front_exact says why);
"label" carries s with each state's best path (one pass, not exact);
"hybrid" adds the "states" pass for the starts the label pass found.

Pruning (stated): a state whose heading can no longer come back within the
bound (its |theta| exceeds bound + the largest rotation the remaining
segments can make) is dropped, which is exact; `max_patterns` caps the
pattern count (the centipede needs a pre-selection, see `preselect`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from contact_planner.core.direction import direction_weights
from contact_planner.core.ring import switches_of
from contact_planner.core.se2 import compose_labels
from contact_planner.solvers import ring_dp
from contact_planner.solvers.base import Solution

NEG = -np.inf
CLOSURES = ("exact", "states", "label", "hybrid")


@dataclass
class FrontEntry:
    """Best labelling with at most `switches` contact switches; value in m along the direction."""

    switches: int
    labels: np.ndarray | None
    value: float
    end: np.ndarray | None = None  # composed (dx, dy, dtheta) of the cycle (m, m, rad)
    info: dict = field(default_factory=dict)


def prepare(table: np.ndarray, direction: np.ndarray, allowed: np.ndarray | None):
    t = np.asarray(table, float)
    if t.ndim != 3 or t.shape[2] != 3 or t.shape[0] < 1 or t.shape[1] < 2:
        raise ValueError(f"the segment table must be (patterns, segments, 3), got shape {t.shape}")
    if not np.isfinite(t).all() or np.abs(t[..., 2]).max() > np.pi:
        raise ValueError("the segment table has non-finite entries or turns by more than pi on a segment")
    c = np.asarray(direction, float)[:2]
    norm = float(np.hypot(*c))
    if not norm > 0:
        raise ValueError("the direction needs a non-zero (x, y) part")
    c = c / norm
    a = t[..., 0] * c[0] + t[..., 1] * c[1]  # gain at heading 0
    b = t[..., 0] * c[1] - t[..., 1] * c[0]  # d gain / d theta coefficient: gain = cos th a + sin th b
    ok = np.ones(t.shape[:2], bool) if allowed is None else np.asarray(allowed, bool)
    if ok.shape != t.shape[:2]:
        raise ValueError(f"the allowed mask must be (patterns, segments) = {t.shape[:2]}, got {ok.shape}")
    return t, a, b, ok


def _run(t, a, b, ok, kmax, bound, bw, starts, keep=False, label_start=False):
    """One forward pass over segments; returns final (value, heading, start) (S, N, K1, B) and choices.

    Only the live window of heading bins is worked on at each segment. With
    label_start the start pattern is not a state but, like the heading, a
    label carried by each state's best path (all starts in one row: fast,
    the closure switch count then rests on the surviving path's start).
    """
    n, m, _ = t.shape
    d = t[..., 2]
    reach = np.abs(d).max(0)  # the most any pattern turns on segment j
    remaining = np.concatenate([np.cumsum(reach[::-1])[::-1][1:], [0.0]])  # turn still possible after j
    lim = bound if bound is not None else np.inf
    span = np.minimum(np.cumsum(reach), lim + remaining)  # |theta after j| can be at most this and still end ok
    half = int(math.floor(span.max() / bw + 0.5)) + 2
    nb = 2 * half + 1
    v, th, sr, a0, a1 = _start_states(a, ok, d, kmax, bw, half, starts, label_start)
    choices = []
    lo_all = np.floor(d / bw).astype(int)  # (N, M) bins moved at least
    for j in range(1, m):
        cur, cth, csr, switch, arg = _stay_or_switch(v, th, sr, ok[:, j], a[:, j], b[:, j])
        # re-bin by the exact heading: the target bin is lo or lo + 1 bins on, per pattern
        lo = lo_all[:, j]
        live = int(math.floor((min(lim + remaining[j], np.cumsum(reach)[j])) / bw + 0.5)) + 1
        n0 = max(a0 + int(lo.min()), half - live, 0)
        n1 = min(a1 + int(lo.max()) + 1, half + live + 1, nb)
        v, th, sr, took = _rebin(cur, cth + d[:, j][None, :, None, None], csr, lo, a0, a1, n0, n1, half, bw)
        if keep:
            choices.append((~switch, arg, took, lo, a0, n0))
        a0, a1 = n0, n1
    vf = np.full((v.shape[0], n, kmax + 1, nb), NEG)
    tf = np.zeros(vf.shape)
    sf = np.zeros(vf.shape, np.int32)
    vf[..., a0:a1], tf[..., a0:a1], sf[..., a0:a1] = v, th, sr
    return vf, tf, sf, choices, half


def _start_states(a, ok, d, kmax, bw, half, starts, label_start):
    """The states after segment 0: each start pattern with no switch in the bin of its heading (value,
    exact heading, start pattern; (S, N, K1, W) over the live window [a0, a1) of bins); a0, a1."""
    n = a.shape[0]
    ns = 1 if label_start else len(starts)
    si = np.zeros(len(starts), int) if label_start else np.arange(ns)
    th0 = d[starts, 0]
    b0 = np.floor(th0 / bw + 0.5).astype(int) + half
    a0, a1 = int(b0.min()), int(b0.max()) + 1  # live window [a0, a1) of bins
    v = np.full((ns, n, kmax + 1, a1 - a0), NEG)
    th = np.zeros((ns, n, kmax + 1, a1 - a0))
    v[si, starts, 0, b0 - a0] = np.where(ok[starts, 0], a[starts, 0], NEG)
    th[si, starts, 0, b0 - a0] = th0
    sr = np.zeros(v.shape, np.int32)  # start pattern of each state's path
    sr[si, starts, 0, b0 - a0] = starts
    return v, th, sr, a0, a1


def _stay_or_switch(v, th, sr, ok_j, a_j, b_j):
    """Segment j's transition: each state stays in its pattern or switches in from the best previous pattern
    (one switch more), whichever is worth more; disallowed patterns dropped; plus segment j's gain at the
    state's heading. (value, heading, start, switched, best previous pattern)."""
    vm = v.max(1)  # best previous pattern per (s, k, b)
    arg = v.argmax(1)
    thm = np.take_along_axis(th, arg[:, None], 1)[:, 0]
    srm = np.take_along_axis(sr, arg[:, None], 1)[:, 0]
    cur, cth, csr = v.copy(), th.copy(), sr.copy()
    sw = np.broadcast_to(vm[:, None, :-1], cur[:, :, 1:].shape)
    switch = sw > cur[:, :, 1:]
    cur[:, :, 1:] = np.where(switch, sw, cur[:, :, 1:])
    cth[:, :, 1:] = np.where(switch, thm[:, None, :-1], cth[:, :, 1:])
    csr[:, :, 1:] = np.where(switch, srm[:, None, :-1], csr[:, :, 1:])
    cur[:, ~ok_j] = NEG
    cur += np.cos(cth) * a_j[None, :, None, None] + np.sin(cth) * b_j[None, :, None, None]
    return cur, cth, csr, switch, arg


def _rebin(cur, nth, csr, lo, a0, a1, n0, n1, half, bw):
    """States of the old window [a0, a1) into the bins [n0, n1) of their new exact headings nth (lo or lo + 1
    bins on, per pattern; the better path wins a bin); (value, heading, start, took the lo + 1 source)."""
    w_old = a1 - a0
    hi = (np.floor(nth / bw + 0.5).astype(int) - (np.arange(a0, a1) - half)) > lo[None, :, None, None]
    q = np.arange(n0, n1)
    src_a = q[None, :] - lo[:, None] - a0  # (N, W) index into the old window
    src_b = src_a - 1
    va = np.where(hi, NEG, cur)
    vb = np.where(hi, cur, NEG)
    ga, ta, sa = _gather_bins(np.stack([va, nth, csr]), np.clip(src_a, 0, w_old - 1))
    gb, tb, sb = _gather_bins(np.stack([vb, nth, csr]), np.clip(src_b, 0, w_old - 1))
    ga[np.broadcast_to(((src_a < 0) | (src_a >= w_old))[None, :, None, :], ga.shape)] = NEG
    gb[np.broadcast_to(((src_b < 0) | (src_b >= w_old))[None, :, None, :], gb.shape)] = NEG
    took = gb > ga
    return np.where(took, gb, ga), np.where(took, tb, ta), np.where(took, sb, sa).astype(np.int32), took


def _gather_bins(x: np.ndarray, src: np.ndarray) -> np.ndarray:
    """y[c, s, i, k, q] = x[c, s, i, k, src[i, q]]: the bin axis re-indexed per pattern (one flat take)."""
    nc, ns, n, k1, w = x.shape
    flat = (np.arange(n)[:, None] * w + src).ravel()
    y = x.transpose(2, 4, 0, 1, 3).reshape(n * w, nc * ns * k1)[flat]
    return y.reshape(n, src.shape[1], nc, ns, k1).transpose(2, 3, 0, 4, 1)


def _closing(v, th, sr, kmax, bound):
    """Total switches (with the one at sample 0) and feasibility of every final state."""
    ns, n, k1, nb = v.shape
    total = np.arange(k1)[None, None, :, None] + (np.arange(n)[None, :, None, None] != sr)
    feasible = np.isfinite(v) & (total <= kmax)
    if bound is not None:
        feasible &= np.abs(th) <= bound
    return np.broadcast_to(total, v.shape), feasible


def _backtrack(state, choices):
    """Labels from the final state (start row, I, k, bin) of a run that kept its choices."""
    r, i, k, bb = state
    m = len(choices) + 1
    labels = np.empty(m, int)
    labels[m - 1] = i
    for j in range(m - 1, 0, -1):
        stay, arg, took, lo, a0, n0 = choices[j - 1]
        q = bb - n0  # index in the new window
        bb = bb - int(lo[i]) - int(took[r, i, k, q])  # undo the re-binning (lo or lo + 1 bins on)
        w = bb - a0
        if k >= 1 and not stay[r, i, k - 1, w]:
            i, k = int(arg[r, k - 1, w]), k - 1
        labels[j - 1] = i
    return labels


def compose_value(t: np.ndarray, labels: np.ndarray, direction: np.ndarray) -> tuple[float, np.ndarray]:
    end = compose_labels(t, labels)
    c = np.asarray(direction, float)[:2]
    c = c / np.hypot(*c)
    return float(end[:2] @ c), end


def solve_front(table: np.ndarray, direction: np.ndarray, kmax: int, bound: float | None = None,
                bin_width: float | None = None, allowed: np.ndarray | None = None,
                max_patterns: int = 64, closure: str = "exact", exact_at: list[int] | None = None
                ) -> list[FrontEntry]:
    """Best labelling with at most k switches for k = 0..kmax (k = 1 is impossible on a ring).

    direction: (2,) or (3,) weights; only x, y are used (unit vector in the
    start frame). bound: |net rotation| <= bound (rad), None for free.
    bin_width: heading bin (rad); default bound / 2, or 0.02 without a bound.
    allowed: (N, M) bool, patterns permitted per segment (e.g. statically stable).
    closure: "exact" (default) is the optimum of "states", which keeps the start
    pattern in the state (N times the work), from a few label passes;
    "label" carries it with each state's best path (fast; the returned value
    is still the exact composed value of the returned labels, and
    info["closure_free_bound"] bounds what the exact closure could add).
    exact_at: the switch counts whose at-most-k entry the exact closure must make
    exact (default all; the others are at least the label closure's values).
    """
    t, a, b, ok = prepare(table, direction, allowed)
    n, m, _ = t.shape
    kmax = int(kmax)
    if not 0 <= kmax <= m:
        raise ValueError(f"the number of switches must be within 0..{m} (samples), got {kmax}")
    if bound is not None and not (math.isfinite(bound) and bound > 0):
        raise ValueError(f"the rotation bound must be a positive number of radians, got {bound}")
    cap = max_patterns if closure == "states" else max_patterns * 16
    if n > cap:
        raise ValueError(f"the true-model DP with {closure} closure handles at most {cap} patterns (have {n}); "
                         "pre-select patterns (se2_dp.preselect) or use the fast model")
    bw = float(bin_width) if bin_width else (bound / 2 if bound is not None else 0.02)
    if not (math.isfinite(bw) and bw > 0):
        raise ValueError(f"the heading bin must be positive, got {bin_width}")
    if closure not in CLOSURES:
        raise ValueError(f"unknown closure mode {closure!r} (expected {', '.join(CLOSURES)})")
    usable = np.flatnonzero(ok.any(1))
    starts = usable[ok[usable, 0]]
    if len(starts) == 0:
        return [FrontEntry(k, None, NEG, info={"infeasible": True}) for k in range(kmax + 1)]
    if closure == "exact":
        out = front_exact(t, a, b, ok, kmax, bound, bw, starts, direction, exact_at=exact_at)
    else:
        out = _front(t, a, b, ok, kmax, bound, bw, starts, closure != "states", direction)
    if closure == "hybrid":  # the exact closure for the starts and last patterns the label pass found
        cand = {int(e.labels[j]) for e in out if e.labels is not None for j in (0, -1)}
        cand_starts = np.array(sorted(cand & set(starts.tolist())))
        exact = _front(t, a, b, ok, kmax, bound, bw, cand_starts, False, direction)
        for k, e in enumerate(exact):
            if e.value > out[k].value + 1e-15:
                out[k] = FrontEntry(k, e.labels, e.value, e.end, {**e.info, "closure_free_bound":
                                                                   out[k].info.get("closure_free_bound", np.nan),
                                                                   "exact_starts": len(cand_starts)})
    # at most k switches: carry the better of fewer switches forward
    for k in range(1, kmax + 1):
        if out[k - 1].value > out[k].value:
            prev = out[k - 1]
            out[k] = FrontEntry(k, prev.labels, prev.value, prev.end, {**prev.info, "from_fewer": True})
    return out


def _front(t, a, b, ok, kmax, bound, bw, starts, label, direction, wrap=None) -> list[FrontEntry]:
    """One DP pass (label or exact closure) and the backtracked best labelling per exact switch count.

    wrap: a list that receives, per k, the best open value of a path with at most k
    switches inside that ends in one of `starts` (the bound of front_exact).
    """
    out = [FrontEntry(k, None, NEG, info={"infeasible": True}) for k in range(kmax + 1)]
    v, th, sr, choices, half = _run(t, a, b, ok, kmax, bound, bw, starts, keep=label, label_start=label)
    total, feas = _closing(v, th, sr, kmax, bound)
    vals = np.where(feas, v, NEG)
    # closure-free bound: the best path with at most k switches inside, the one at sample 0 not counted
    inside = np.where(np.isfinite(v) & ((np.abs(th) <= bound) if bound is not None else True), v, NEG)
    open_best = np.maximum.accumulate(inside.max(axis=(0, 1, 3)))
    if wrap is not None:  # per final pattern I and k: the best open path with at most k switches inside
        per = inside.max(axis=(0, 3))  # (N, kmax + 1)
        if per.shape[1] > 1:
            per[:, 1] = NEG  # one switch inside never ends where it started
        wrap.append(np.maximum.accumulate(per, axis=1))
    best = {}
    for k in range(kmax + 1):
        sel = np.where(total == k, vals, NEG)
        if k != 1 and np.isfinite(sel.max()):
            best[k] = (np.unravel_index(int(np.argmax(sel)), sel.shape), float(sel.max()))
    if best and not label:
        chosen = np.unique([int(sr[st[0]]) for st in best.values()])
        *_, choices, _ = _run(t, a, b, ok, kmax, bound, bw, chosen, keep=True)
    for k, ((s_idx, i, kk, bb), dp_value) in best.items():
        s = int(sr[s_idx, i, kk, bb])
        row = 0 if label else int(np.searchsorted(chosen, s))
        labels = _backtrack((row, int(i), int(kk), int(bb)), choices)
        value, end = compose_value(t, labels, direction)
        out[k] = FrontEntry(k, labels, value, end, {"dp_value": dp_value, "start_pattern": s,
                                                    "closure_free_bound": float(open_best[k])})
    return out


def at_most(front: list[FrontEntry]) -> np.ndarray:
    return np.maximum.accumulate(np.array([e.value for e in front]))


def _closure_gap(per_live: np.ndarray, best: np.ndarray, cols: np.ndarray) -> float:
    """How much (m) a wrapping labelling of the live starts' bounds (S, kmax + 1) could still add to `best` at the
    at-most-k entries `cols` (0 where no bound is finite)."""
    ub = per_live.max(0)[cols]
    with np.errstate(invalid="ignore"):  # inf when only a wrapping labelling could be feasible
        d = np.where(np.isfinite(ub), ub - best[cols], 0.0)
    return float(np.max(d))


def front_exact(t, a, b, ok, kmax, bound, bw, starts, direction, few_starts: int = 3,
                 max_passes: int = 48, max_s: float = 20.0, exact_at: list[int] | None = None) -> list[FrontEntry]:
    """The exact ring closure by label passes and a bound on the start patterns (branch and bound).

    Why it is the optimum of the start-in-state DP ("states") when the headings sit
    on the bins (off the bins both are bin-approximate and can differ by a bin's
    effect either way: measured 0 .. +2.2e-4 BL on the hexapod's circles):
    - a labelling whose pattern changes at sample 0 (first != last) is found by
      the label pass over all starts: a path that beats its prefix in a state
      ends, with its suffix, with the same inside switches and a closure of at
      most one switch, so it is feasible for the same at-most-k and no worse;
    - a labelling with first == last (its first arc wraps round sample 0) has no
      closure switch, so for a set S of start patterns the best open path that
      starts and ends in S bounds it; S is split until the bound is below the
      best found or S is one start, where the label pass is the exact DP (at
      most `few_starts` live starts get one pass each).
    Only the at-most-k entries of `exact_at` (default all k) are made exact.
    info["passes"] counts the label passes ("states" costs one per start);
    after `max_passes` or `max_s` seconds the search stops and info["closure_gap"] (m) says how much
    a wrapping labelling could still add (0 when the closure is exact).
    """
    t0 = time.perf_counter()
    wrap: list = []
    out = _front(t, a, b, ok, kmax, bound, bw, starts, True, direction, wrap)
    best = at_most(out)
    stack = [(np.asarray(starts), wrap[0])]  # start set and its per-pattern bound (N, kmax + 1)
    passes = 1

    cols = np.arange(kmax + 1) if exact_at is None else np.asarray(exact_at, int)

    def beaten(ub):
        tol = 1e-12 * (1 + np.abs(np.where(np.isfinite(best), best, 0.0)))
        return (~np.isfinite(ub) | (ub <= best + tol))[..., cols]

    gap = 0.0
    while stack:
        s_set, per = stack.pop()
        live = s_set[~beaten(per[s_set]).all(1)]  # starts whose wrap round sample 0 could still win
        if len(live) == 0 or len(s_set) == 1:
            continue  # nothing better can wrap with these starts (or the one-start pass was exact)
        if passes >= max_passes or time.perf_counter() - t0 > max_s:
            gap = max(gap, _closure_gap(per[live], best, cols))
            continue
        order = live[np.argsort(-per[live].max(1))]
        parts = [order[i:i + 1] for i in range(len(order))] if len(live) <= few_starts else [order[::2], order[1::2]]
        for part in parts:  # one pass per start when few are live, else the two most promising go apart
            if len(part) == 0:
                continue
            w: list = []
            sub = _front(t, a, b, ok, kmax, bound, bw, part, True, direction, w)
            passes += 1
            for k, e in enumerate(sub):
                if e.value > out[k].value:
                    out[k] = e
            best = at_most(out)
            stack.append((part, np.minimum(per, w[0])))
    for e in out:
        e.info["passes"] = passes
        e.info["closure_gap"] = gap
    return out


def solve(table: np.ndarray, direction: np.ndarray | str, switches: int, bound: float | None = None,
          bin_width: float | None = None, allowed: np.ndarray | None = None,
          objective: str = "per-cycle", period_s: float = 4.0, switch_s: float = 0.0,
          closure: str = "exact") -> Solution:
    """Best labelling with at most `switches` switches; objective per cycle (m) or per second (m/s).

    Per second: the cycle lasts period_s + switches * switch_s (switch time
    counted). The switch count is in the DP state, so the best ratio is the
    best over the front's entries (exactly what Dinkelbach iterations on the
    DP would converge to, without iterating).
    """
    t0 = time.perf_counter()
    if isinstance(direction, str):
        if direction.strip().lower() == "turn":
            return _turn(table, switches, allowed, t0)
        direction = direction_weights(direction)
    # per cycle only the at-most-`switches` entry decides; per second every entry of the front does
    front = solve_front(table, direction, switches, bound, bin_width, allowed, closure=closure,
                        exact_at=[int(switches)] if objective == "per-cycle" else None)
    best, best_score = None, NEG
    for e in front:
        if e.labels is None:
            continue
        k = len(switches_of(e.labels))
        if objective == "per-cycle":
            score = e.value
        elif objective == "per-second":
            score = e.value / (period_s + k * switch_s)
        else:
            raise ValueError(f"unknown objective {objective!r} (expected per-cycle or per-second)")
        if score > best_score + 1e-15:
            best, best_score = e, score
    if best is None:
        raise ValueError("no gait meets the rotation bound with these switches"
                         + ("" if allowed is None else " and the stability constraint"))
    assert best.labels is not None and best.end is not None  # entries without a gait score -inf
    return Solution(best.labels, float(best_score), "se2_dp", time.perf_counter() - t0,
                    {"value_m": best.value, "end": best.end.tolist(), "bound": bound, **best.info,
                     "front_m": [e.value for e in front],
                     "front_exact_at": "all" if objective != "per-cycle" or closure != "exact" else [int(switches)]})


def _turn(table, switches, allowed, t0):
    """Turning in place: the net rotation is exactly additive over segments, so the ring DP is exact."""
    g = np.array(np.asarray(table, float)[..., 2])
    if allowed is not None:
        g[~np.asarray(allowed, bool)] = -1e3 * (np.abs(g).sum() + 1)
    arcs = max(int(switches), 1)
    sol = ring_dp.solve_k(g, arcs)
    return Solution(sol.labels, sol.objective, "se2_dp(turn: ring_dp)", time.perf_counter() - t0, {})


def preselect(table: np.ndarray, direction: np.ndarray, keep: int) -> np.ndarray:
    """Indices of `keep` patterns with the largest best-segment gain along the direction (or rotation).

    A heuristic pre-selection for robots with many patterns: it can drop a
    pattern the exact optimum uses; say so when it is used.
    """
    t, a, b, _ = prepare(table, direction, None)
    score = np.maximum(np.abs(a), np.abs(b)).max(1) + np.abs(t[..., 2]).max(1) * 1e-9
    return np.sort(np.argsort(-score)[:keep])
