"""Expected gains under contact uncertainty (the paper's finite-temperature future work).

Model: during each arc every leg independently ends up in the wrong state with
probability p (it fails to land when it should be in stance, or fails to lift
when it should swing), so the realised stance set S of an arc planned with
pattern I has probability p^d (1 - p)^(L - d), d = |S xor I|. The expected
displacement of a segment is sum_S P(S | I) D_S(segment): an (N, M, 3) table
like any other, so every exact solver applies unchanged. Sets outside the
pattern rules are evaluated by their own connection atlas; sets with fewer
than two feet down leave the body on the ground and contribute no motion.
Sets farther than the Hamming radius that holds all but 1e-4 of the
probability are dropped and the rest renormalised.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from contact_planner.core.path import ShapePath
from contact_planner.core.robot import RobotModel
from contact_planner.model.connection import Atlas, build_atlas
from contact_planner.planning.gains import displacement_table
from contact_planner.planning.request import MAX_NOISE_CELLS, PlanningError

TAIL_MASS = 1e-4
MAX_NOISE_SETS = 1024  # stance sets whose atlas a noisy plan may build (memory and time bound)


def hamming_radius(n_legs: int, p: float, tail: float = TAIL_MASS) -> int:
    """Smallest d such that P(more than d legs wrong) < tail."""
    mass = 0.0
    for d in range(n_legs + 1):
        mass += math.comb(n_legs, d) * p**d * (1 - p) ** (n_legs - d)
        if 1 - mass < tail:
            return d
    return n_legs


def realised_sets(patterns: np.ndarray, radius: int) -> np.ndarray:
    """All stance sets within `radius` flips of some pattern (S, legs) bool."""
    n_legs = patterns.shape[1]
    flips = [np.zeros(n_legs, bool)]
    for d in range(1, radius + 1):
        for idx in itertools.combinations(range(n_legs), d):
            f = np.zeros(n_legs, bool)
            f[list(idx)] = True
            flips.append(f)
    sets = patterns[:, None, :] ^ np.array(flips)[None]
    return np.unique(sets.reshape(-1, n_legs), axis=0)


def transition_weights(patterns: np.ndarray, sets: np.ndarray, p: float, radius: int) -> np.ndarray:
    """P(S | I) (N, S), truncated at the Hamming radius and renormalised."""
    d = (patterns[:, None, :] ^ sets[None, :, :]).sum(-1)
    n_legs = patterns.shape[1]
    w = np.where(d <= radius, p ** d * (1 - p) ** (n_legs - d), 0.0)
    return w / w.sum(1, keepdims=True)


def expected_displacement_table(robot: RobotModel, atlas: Atlas, path: ShapePath, field: str, p: float,
                                progress: bool | None = None) -> tuple[np.ndarray, dict]:
    """Expected (N, M, 3) displacement under per-leg contact noise p, and a summary."""
    if not (math.isfinite(p) and 0 <= p < 0.5):
        raise PlanningError(f"contact_noise: must be a probability in [0, 0.5), got {p}")
    if p == 0:
        return displacement_table(atlas, path, field), {"sets": len(robot.patterns), "radius": 0}
    radius = hamming_radius(len(robot.legs), p)
    sets = realised_sets(robot.patterns, radius)
    if len(sets) > MAX_NOISE_SETS:
        raise PlanningError(f"contact_noise: {p:g} on {robot.name} reaches {len(sets)} stance sets, each needing "
                            f"its own connection atlas (at most {MAX_NOISE_SETS}); use a smaller noise")
    if len(sets) * path.samples > MAX_NOISE_CELLS:
        raise PlanningError(f"contact_noise: {p:g} on {robot.name} reaches {len(sets)} stance sets; x {path.samples} "
                            f"samples that is {len(sets) * path.samples} table cells, at most {MAX_NOISE_CELLS} "
                            f"(at most {MAX_NOISE_CELLS // len(sets)} samples with this noise)")
    standing = sets.sum(1) >= 2
    sub = dataclasses.replace(robot, patterns=sets[standing])
    sub_atlas = build_atlas(sub, grid=len(atlas.ax1), fit=atlas.fit, progress=progress)
    disp_sets = np.zeros((len(sets), path.samples, 3))
    disp_sets[standing] = displacement_table(sub_atlas, path, field)
    w = transition_weights(robot.patterns, sets, p, radius)
    expected = np.einsum("ns,smk->nmk", w, disp_sets)
    return expected, {"sets": int(len(sets)), "radius": radius, "off_rules": int((~_in(sets, robot.patterns)).sum())}


def _in(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    kb = {row.tobytes() for row in b}
    return np.array([row.tobytes() in kb for row in a])
