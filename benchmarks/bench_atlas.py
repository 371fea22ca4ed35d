"""Batched atlas solver against the per-point scipy path, measured side by side.

Builds the hexapod atlas with the batched solver, then re-solves a random
sample of the same (pattern, shape, direction) points one at a time with
scipy.optimize (same objective, same eps continuation) and prints the
per-solve time ratio and the agreement. Optionally times the centipede atlas.

    python benchmarks/bench_atlas.py [--sample 200] [--centipede]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from contact_planner.core.robot import load_robot
from contact_planner.model import rft
from contact_planner.model.connection import CHUNK_ELEMENTS, build_atlas, fit_directions, grid_axes
from contact_planner.model.kinematics import FootKinematics, foot_kinematics


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sample", type=int, default=200)
    ap.add_argument("--centipede", action="store_true")
    args = ap.parse_args()

    robot = load_robot("hexapod")
    atlas = build_atlas(robot, use_cache=False, progress=False)
    per_batched = atlas.build_time_s / atlas.solves
    print(f"hexapod atlas: {atlas.solves} solves, grid {len(atlas.ax1)}^2, {atlas.build_time_s:.2f} s "
          f"(incl. potentials), {per_batched * 1e6:.1f} us per solve")

    # the same problems, point by point
    ax1, ax2 = grid_axes(robot, len(atlas.ax1))
    r = np.stack(np.meshgrid(ax1, ax2, indexing="ij"), -1).reshape(-1, 2)
    dirs = fit_directions("lsq", 4)
    kin = foot_kinematics(robot, r)
    kin_b = FootKinematics(kin.pos[:, None], kin.jac[:, None], kin.heading[:, None])
    fp = rft.foot_problem(kin_b, dirs[None], np.ones(len(robot.legs)), robot.friction)
    w_all = rft.equal_load(robot.patterns)
    rng = np.random.default_rng(0)
    pick = np.stack([rng.integers(0, len(r), args.sample), rng.integers(0, len(dirs), args.sample),
                     rng.integers(0, len(robot.patterns), args.sample)], 1)
    G = fp.G[pick[:, 0], 0]
    g = fp.g[pick[:, 0], pick[:, 1]]
    w = w_all[pick[:, 2]]
    t0 = time.perf_counter()
    batched, _ = rft.coulomb_solve(rft.FootProblem(G, g, w))
    t_batch_sample = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = np.array([rft.coulomb_solve_reference(G[i], g[i], w[i]) for i in range(args.sample)])
    per_point = (time.perf_counter() - t0) / args.sample
    err = np.abs(ref - batched).max(-1)

    def objective(x):
        scale = rft.solver_scales(rft.FootProblem(G, g, w))
        u = np.einsum("nfai,ni->nfa", G, x) + g
        uu = (u * u).sum(-1)
        return (w * (np.sqrt(uu + ((rft.EPS_FINAL * scale) ** 2)[:, None])
                     + 0.5 * (rft.DELTA / scale)[:, None] * uu)).sum(-1)

    gap = objective(batched) - objective(ref)
    print(f"per-point scipy (trust-exact then a root polish, same continuation): {per_point * 1e3:.2f} ms per solve "
          f"over {args.sample} samples")
    print(f"batched, full atlas: {per_batched * 1e6:.1f} us per solve -> ratio {per_point / per_batched:.0f}x")
    print(f"batched, the {args.sample} sampled points alone: {t_batch_sample / args.sample * 1e6:.1f} us per solve "
          f"(small batch) -> ratio {per_point * args.sample / t_batch_sample:.0f}x")
    print(f"agreement |xi_batched - xi_scipy|: max {err.max():.2e}, median {np.median(err):.2e}, "
          f"fraction below 1e-8: {(err < 1e-8).mean():.2f}")
    print(f"objective batched minus scipy: max {gap.max():.2e} (negative: batched is lower)")
    print(f"chunk size {CHUNK_ELEMENTS} foot elements")

    if args.centipede:
        c = load_robot("centipede")
        t0 = time.perf_counter()
        ca = build_atlas(c, use_cache=False, progress=False)
        print(f"centipede atlas: {len(ca.patterns)} patterns, grid {len(ca.ax1)}^2, {ca.solves} solves, "
              f"{time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
