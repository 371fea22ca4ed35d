"""Exact ring DP against the paper's C(M, K) domain-wall enumeration, side by side.

Hexapod (40 patterns) at M = 48, K = 2..6: both solvers on the same gains
table; the enumeration stops at a time cap and reports how far it got. Then
the DP alone on the centipede (794 patterns) at M = 64, K up to 8.

    python benchmarks/bench_solvers.py [--cap 30] [--direction lateral]
"""

from __future__ import annotations

import argparse
import math
import time

from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanRequest
from contact_planner.solvers import domain_walls, ring_dp


def best_of(fn, repeat=3):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cap", type=float, default=30.0, help="time cap per enumeration (s)")
    ap.add_argument("--direction", default="lateral")
    args = ap.parse_args()

    hexa = Planner("hexapod")
    g = hexa.gains(PlanRequest(direction=args.direction, samples=48))
    print(f"hexapod {args.direction}, N = {g.shape[0]} patterns, M = {g.shape[1]} samples")
    print("   K   C(M,K)        enum visited   enum time (s)   DP time (s)   ratio     same optimum")
    for k in range(2, 7):
        t_dp, dp = best_of(lambda k=k: ring_dp.solve_k(g, k))
        t0 = time.perf_counter()
        en = domain_walls.solve(g, k, time_cap_s=args.cap)
        t_en = time.perf_counter() - t0
        done = en.info["complete"]
        # extrapolate the full enumeration time from the visited share when capped
        full = t_en * en.info["placements"] / en.info["visited"]
        if done:
            same = f"{abs(en.objective - dp.objective) < 1e-12}"
        else:
            same = f"n/a (partial enum <= DP: {en.objective <= dp.objective + 1e-12})"
        ratio = (t_en if done else full) / t_dp
        print(f"  {k:>2}   {math.comb(48, k):<12,d}  {en.info['visited']:<12,d}  {t_en:>12.3f}{'' if done else '*'}"
              f"   {t_dp:>11.5f}   {ratio:>8.0f}x  {same}")
    print("  * capped; the ratio uses the full enumeration time extrapolated from the visited share")

    cent = Planner("centipede")
    gc = cent.gains(PlanRequest(direction=args.direction, samples=64))
    print(f"centipede {args.direction}, N = {gc.shape[0]} patterns, M = {gc.shape[1]} samples (DP only)")
    for k in (2, 4, 6, 8):
        t_dp, dp = best_of(lambda k=k: ring_dp.solve_k(gc, k))
        print(f"  K = {k}: {t_dp * 1e3:7.1f} ms, objective {dp.objective:.6f}, switches {dp.n_switches}")
    t_front, _ = best_of(lambda: ring_dp.solve_front(gc, 8))
    print(f"  whole front K = 1..8 in one pass: {t_front * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
