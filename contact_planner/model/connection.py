"""Connection atlas: local connection A_I(r) and potentials P_I(r) per contact pattern.

For every contact pattern I and grid shape r the quasi-static body velocity
xi(r, rdot) (body frame: m/s, m/s, rad/s) is solved for unit shape velocities
rdot; A_I(r) (3 x 2) is their best linear fit (fit="lsq": least squares over
directions spread uniformly over the circle, using xi(-rdot) = -xi(rdot); fit
= "axes": the two axis directions, as in the paper). Each row of A_I is then
split by the Hodge-Helmholtz least squares of `helmholtz` into grad P_I plus
a remainder. Atlases are cached on disk keyed by a hash of every input.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from contact_planner.core.cache import cache_dir, cache_file, write_atomic
from contact_planner.core.robot import MAX_GRID, RobotModel
from contact_planner.model import rft
from contact_planner.model.helmholtz import GridPotential
from contact_planner.model.kinematics import FootKinematics, foot_kinematics

ATLAS_VERSION = 2  # bump when the solver changes its answers
CHUNK_ELEMENTS = 1_500_000  # (points x feet) per batched solve
UNITS = ("shape axes rad; A: (m/rad, m/rad, rad/rad) body frame x forward, y left, theta ccw; "
         "P: (m, m, rad), P(0) = 0; residual: |A - grad P| / |A| per row x, y, theta")


@dataclass
class Atlas:
    """Connection fields and potentials of one robot on one grid.

    patterns: (N, legs) bool; ax1, ax2: grid axes (rad); A: (N, n1, n2, 3, 2)
    (body velocity per unit shape velocity: m/rad, m/rad, rad/rad); P: (N, n1, n2, 3)
    (m, m, rad) with P(0) = 0; residual: (N, 3) relative norm of A - grad P.
    """

    robot: str
    legs: list[str]
    patterns: np.ndarray
    ax1: np.ndarray
    ax2: np.ndarray
    A: np.ndarray
    P: np.ndarray
    residual: np.ndarray
    fit: str
    build_time_s: float
    solves: int
    shape_names: list[str] = field(default_factory=list)
    cache_path: str = ""
    from_cache: bool = False

    def save(self, path: str | Path) -> None:
        """The one atlas .npz schema (cache and `atlas --out`): the fields above plus a `units` note."""
        write_atomic(path, lambda f: np.savez_compressed(  # never leave a half-written file
            f, robot=self.robot, legs=np.array(self.legs), shape_names=np.array(self.shape_names, dtype=str),
            patterns=self.patterns, ax1=self.ax1, ax2=self.ax2, A=self.A, P=self.P, residual=self.residual,
            fit=self.fit, build_time_s=self.build_time_s, solves=self.solves, units=np.array(UNITS),
        ))

    @classmethod
    def load(cls, path: str | Path) -> Atlas:
        with np.load(path) as z:
            return cls(
                robot=str(z["robot"]), legs=[str(s) for s in z["legs"]], patterns=z["patterns"],
                ax1=z["ax1"], ax2=z["ax2"], A=z["A"], P=z["P"], residual=z["residual"],
                fit=str(z["fit"]), build_time_s=float(z["build_time_s"]), solves=int(z["solves"]),
                shape_names=[str(s) for s in z["shape_names"]] if "shape_names" in z else [],
                cache_path=str(path), from_cache=True,
            )


def cache_path(robot: RobotModel, key: str) -> Path:
    """The cache file of an atlas: `atlas-<safe robot name>-<hash>.npz` directly inside cache_dir()
    whatever the name holds (/, .., NUL, ...): cache.cache_file."""
    return cache_file(cache_dir(), ("atlas", robot.name), key, ".npz")


def atlas_key(robot: RobotModel, grid: int, fit: str, directions: int) -> str:
    payload = {
        "version": ATLAS_VERSION, "robot": robot.cache_key(), "grid": grid, "range": robot.shape_range,
        "fit": fit, "directions": directions, "eps": rft.EPS_SCHEDULE, "delta": rft.DELTA,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:20]


def atlas_cached(robot: RobotModel, grid: int | None = None, fit: str = "lsq", directions: int = 4) -> bool:
    """True if build_atlas would load this atlas from the disk cache (a file exists; not read)."""
    grid = robot.grid if grid is None else int(grid)
    return cache_path(robot, atlas_key(robot, grid, fit, len(fit_directions(fit, directions)))).is_file()


def grid_axes(robot: RobotModel, grid: int) -> tuple[np.ndarray, np.ndarray]:
    ax = np.linspace(-robot.shape_range, robot.shape_range, grid)
    return ax, ax.copy()


def fit_directions(fit: str, directions: int) -> np.ndarray:
    """Unit shape velocities (K, 2) over the half circle used by the fit."""
    if fit == "axes":
        return np.eye(2)
    if fit != "lsq":
        raise ValueError(f"unknown fit {fit!r} (expected 'lsq' or 'axes')")
    if directions < 2:
        raise ValueError("the least-squares fit needs at least 2 directions")
    ang = np.pi * np.arange(directions) / directions
    return np.stack([np.cos(ang), np.sin(ang)], -1)


def fit_connection(xi: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Least-squares A (..., 3, 2) from xi (..., K, 3) at directions dirs (K, 2)."""
    gram = dirs.T @ dirs  # xi(-d) = -xi(d): the half circle carries the full fit
    return np.einsum("...ki,kj->...ij", xi, dirs) @ np.linalg.inv(gram)


def body_velocities(robot: RobotModel, r: np.ndarray, dirs: np.ndarray, stance: np.ndarray,
                    progress: bool = False, on_progress: Callable[[float], None] | None = None) -> np.ndarray:
    """Body velocity xi (N, S, K, 3) for patterns stance (N, F), shapes r (S, 2), dirs (K, 2).

    `on_progress(fraction)` is called after each batch of patterns (fraction of patterns done);
    an exception raised by it aborts the computation.
    """
    kin = foot_kinematics(robot, r)
    kin_b = FootKinematics(kin.pos[:, None], kin.jac[:, None], kin.heading[:, None])  # (S, 1, F, ...)
    weights = rft.equal_load(stance)
    n, s, k, f = len(stance), len(r), len(dirs), len(robot.legs)
    per = max(1, CHUNK_ELEMENTS // (s * k * f))
    chunks = range(0, n, per)
    out = np.empty((n, s, k, 3))
    bar = _progress(len(chunks), f"atlas {robot.name}", progress)
    fp_base = rft.foot_problem(kin_b, dirs[None, :, :], np.ones(f), robot.friction)  # (S, K, F, ...)
    for lo in chunks:
        w = weights[lo:lo + per]  # (n_c, F)
        fp = rft.FootProblem(fp_base.G[:, :, None], fp_base.g[:, :, None], w[None, None])
        xi = rft.solve_body_velocity(fp, robot.friction.model)  # (S, K, n_c, 3)
        out[lo:lo + per] = xi.transpose(2, 0, 1, 3)
        bar.update(1)
        if on_progress is not None:
            on_progress(min(n, lo + per) / n)
    bar.close()
    return out


def build_atlas(robot: RobotModel, grid: int | None = None, fit: str = "lsq", directions: int = 4,
                progress: bool | None = None, use_cache: bool = True,
                on_progress: Callable[[float], None] | None = None) -> Atlas:
    """Build (or load from cache) the connection atlas of a robot.

    `progress`: a progress bar on stderr (default: if it is a terminal). `on_progress(fraction)`:
    called with the fraction done in [0, 1] (body velocities up to 0.95, then 1.0 when the atlas is
    ready, also when it is loaded from the cache); an exception raised by it aborts the build.
    """
    grid = robot.grid if grid is None else int(grid)
    if not 5 <= grid <= MAX_GRID:
        raise ValueError(f"grid must be 5 to {MAX_GRID} points per axis, got {grid}")
    dirs = fit_directions(fit, directions)
    path = cache_path(robot, atlas_key(robot, grid, fit, len(dirs)))
    if use_cache and path.is_file():
        try:
            atlas = Atlas.load(path)
            atlas.shape_names = atlas.shape_names or list(robot.shape_names)  # caches older than the field
        except (OSError, ValueError, KeyError):
            pass  # unreadable cache entry: rebuild and overwrite
        else:
            if on_progress is not None:
                on_progress(1.0)
            return atlas
    if progress is None:
        progress = sys.stderr.isatty()
    t0 = time.perf_counter()
    ax1, ax2 = grid_axes(robot, grid)
    r = np.stack(np.meshgrid(ax1, ax2, indexing="ij"), -1).reshape(-1, 2)
    step = None if on_progress is None else (lambda f: on_progress(0.95 * f))
    xi = body_velocities(robot, r, dirs, robot.patterns, progress, step)
    A = fit_connection(xi, dirs).reshape(len(robot.patterns), grid, grid, 3, 2)
    P, residual = GridPotential(ax1, ax2).potential(A.transpose(0, 3, 1, 2, 4))  # per row x, y, theta
    P = P.transpose(0, 2, 3, 1)
    atlas = Atlas(
        robot=robot.name, legs=list(robot.leg_names), patterns=robot.patterns.copy(), ax1=ax1, ax2=ax2,
        A=A, P=P, residual=residual, fit=fit, build_time_s=time.perf_counter() - t0,
        solves=int(xi[..., 0].size), shape_names=list(robot.shape_names), cache_path=str(path) if use_cache else "",
    )
    if use_cache:
        try:
            atlas.save(path)
        except OSError as exc:
            print(f"warning: atlas cache not written ({exc})", file=sys.stderr)
            atlas.cache_path = ""
    if on_progress is not None:
        on_progress(1.0)
    return atlas


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, desc: str, enabled: bool):
    if not enabled or total < 2:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="chunk", file=sys.stderr)
