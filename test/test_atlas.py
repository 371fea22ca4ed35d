"""Connection atlas and potentials: mirror symmetry, potential accuracy, cache, CLI."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from contact_planner.core.robot import load_robot
from contact_planner.model.connection import Atlas, build_atlas
from contact_planner.model.helmholtz import GridPotential

FLIP = np.diag([-1.0, 1.0, 1.0])  # A_I'(-r) = diag(-1, 1, 1) A_I(r)


@pytest.fixture(scope="module")
def hexapod_atlas():
    return build_atlas(load_robot("hexapod"), grid=11, progress=False)


@pytest.mark.parametrize("name,grid", [("hexapod", 11), ("centipede", 5)])
def test_mirror_symmetry_of_connection_and_potentials(name, grid):
    robot = load_robot(name)
    atlas = build_atlas(robot, grid=grid, progress=False)
    m = robot.mirror_patterns()
    mirrored_A = atlas.A[m][:, ::-1, ::-1]  # A_I'(-r) on the symmetric grid
    scale = np.abs(atlas.A).max()
    assert np.abs(mirrored_A - FLIP @ atlas.A).max() < 1e-8 * scale
    mirrored_P = atlas.P[m][:, ::-1, ::-1]  # P_I'(-r): (x, y, theta) -> (x, -y, -theta)
    assert np.abs(mirrored_P * np.array([1, -1, -1]) - atlas.P).max() < 1e-8 * np.abs(atlas.P).max()
    # the identities are not trivially satisfied: the mirror does change patterns and fields
    assert np.abs(atlas.A[m] - atlas.A).max() > 1e-3 * scale


def test_mirror_symmetry_with_anisotropic_friction():
    import dataclasses

    from contact_planner.core.robot import Friction

    base = load_robot("hexapod")
    robot = dataclasses.replace(base, friction=Friction("coulomb", 0.2, 0.5))
    atlas = build_atlas(robot, grid=7, progress=False)
    iso = build_atlas(base, grid=7, progress=False)
    m = robot.mirror_patterns()
    assert np.abs(atlas.A[m][:, ::-1, ::-1] - FLIP @ atlas.A).max() < 1e-8 * np.abs(atlas.A).max()
    assert np.abs(atlas.A - iso.A).max() > 1e-2 * np.abs(iso.A).max()  # anisotropy changes the field


def test_gauge_and_residual(hexapod_atlas):
    a = hexapod_atlas
    centre = len(a.ax1) // 2
    assert np.abs(a.P[:, centre, centre]).max() < 1e-14
    assert a.residual.shape == (40, 3)
    assert np.all((a.residual >= 0) & (a.residual < 1))


def test_connection_predicts_small_motions(hexapod_atlas):
    # A is a linear fit: for one pattern, xi(r, rdot) is close to A(r) rdot
    from contact_planner.model.connection import body_velocities

    robot = load_robot("hexapod")
    a = hexapod_atlas
    i, j = 3, 7
    r = np.array([[a.ax1[i], a.ax2[j]]])
    d = np.array([[np.cos(0.3), np.sin(0.3)]])
    xi = body_velocities(robot, r, d, robot.patterns[:1])[0, 0, 0]
    pred = a.A[0, i, j] @ d[0]
    assert np.linalg.norm(xi - pred) < 0.5 * np.linalg.norm(xi) + 1e-12


def _synthetic(n):
    ax = np.linspace(-1, 1, n)
    X, Y = np.meshgrid(ax, ax, indexing="ij")
    phi = np.sin(1.3 * X + 0.4) * np.cos(0.7 * Y) + 0.5 * X * Y**2
    gx = 1.3 * np.cos(1.3 * X + 0.4) * np.cos(0.7 * Y) + 0.5 * Y**2
    gy = -0.7 * np.sin(1.3 * X + 0.4) * np.sin(0.7 * Y) + X * Y
    # rotational part from a stream function that vanishes on the boundary
    psi_y = (1 - X**2) ** 2 * (1 + X) * 2 * (1 - Y**2) * (-2 * Y)
    psi_x = (1 - Y**2) ** 2 * (2 * (1 - X**2) * (-2 * X) * (1 + X) + (1 - X**2) ** 2)
    field = np.stack([gx + psi_y, gy - psi_x], -1)
    return ax, field, phi - np.sin(0.4)


def test_potential_recovered_at_second_order():
    errors = []
    for n in (11, 21, 41, 81):
        ax, field, exact = _synthetic(n)
        P, rel = GridPotential(ax, ax).potential(field)
        errors.append(np.sqrt(((P - exact) ** 2).mean() / (exact**2).mean()))
        assert rel > 0.5  # the rotational part is left out, and reported
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 3.6), ratios  # halving h quarters the error
    assert errors[-1] < 5e-4


def test_second_order_also_when_the_rotational_part_reaches_the_boundary():
    # a rotational part that does not vanish on the boundary: the boundary edges' half weights matter here
    # (with full weights the potential converges at first order only); reference: the same solve at 321^2
    def field(n):
        ax = np.linspace(-1.0, 1.0, n)
        X, Y = np.meshgrid(ax, ax, indexing="ij")
        g = np.cos(X + 0.3 * Y)  # grad of sin(x + 0.3 y)
        return ax, np.stack([g - 0.8 * Y + 0.3 * X * Y, 0.3 * g + 0.8 * X**2], -1)

    ax, f = field(321)
    ref, _ = GridPotential(ax, ax).potential(f)
    errors = []
    for n in (11, 21, 41, 81):
        ax, f = field(n)
        P, _ = GridPotential(ax, ax).potential(f)
        r = ref[:: 320 // (n - 1), :: 320 // (n - 1)]
        errors.append(np.sqrt(((P - r) ** 2).mean() / (r**2).mean()))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 3.5), ratios  # measured 4.07, 4.09, 4.22 (first order: about 2)


def test_pure_gradient_has_zero_residual():
    ax = np.linspace(-1.2, 1.2, 15)
    X, Y = np.meshgrid(ax, ax, indexing="ij")
    field = np.stack([np.full_like(X, 0.3), np.full_like(Y, -0.8)], -1)  # grad of 0.3 x - 0.8 y
    P, rel = GridPotential(ax, ax).potential(field)
    assert rel < 1e-12
    assert np.abs(P - (0.3 * X - 0.8 * Y)).max() < 1e-12


def test_cache_hit_returns_the_same_atlas(hexapod_atlas):
    again = build_atlas(load_robot("hexapod"), grid=11, progress=False)
    assert again.from_cache and again.cache_path == hexapod_atlas.cache_path
    assert np.array_equal(again.A, hexapod_atlas.A)
    other = build_atlas(load_robot("hexapod"), grid=11, fit="axes", progress=False)
    assert other.cache_path != hexapod_atlas.cache_path  # the key covers the fit


def test_cli_atlas_json_and_npz(tmp_path):
    out = tmp_path / "atlas.npz"
    proc = subprocess.run(
        [sys.executable, "-m", "contact_planner.cli", "atlas", "--robot", "hexapod", "--grid", "7",
         "--json", "--out", str(out)], capture_output=True, text=True, check=True,
        env={**os.environ, "CONTACT_PLANNER_CACHE": str(tmp_path / "cache")},  # a cache file of this schema
    )
    summary = json.loads(proc.stdout)
    assert summary["patterns"] == 40 and summary["grid"] == [7, 7]
    with np.load(out) as z:
        assert z["A"].shape == (40, 7, 7, 3, 2) and z["P"].shape == (40, 7, 7, 3)
        assert z["patterns"].shape == (40, 6) and z["patterns"].dtype == bool
        assert list(z["legs"]) == ["L1", "R1", "L2", "R2", "L3", "R3"]
        assert list(z["shape_names"]) == ["alpha1", "alpha2"] and "units" in z
        out_keys = set(z.files)
    # one schema: the cache file and --out hold the same arrays, and either loads as an Atlas
    with np.load(summary["cache_path"]) as z:
        assert set(z.files) == out_keys
    back = Atlas.load(out)
    assert back.shape_names == ["alpha1", "alpha2"] and back.A.shape == (40, 7, 7, 3, 2)


def test_cli_bad_robot_is_one_clear_error(tmp_path):
    bad = tmp_path / "r.yaml"
    bad.write_text("name: x\nbody: {segments: 3}\n")
    proc = subprocess.run([sys.executable, "-m", "contact_planner.cli", "atlas", "--robot", str(bad)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "body.segment_length_m" in proc.stderr and "Traceback" not in proc.stderr
