"""Gains tables against closed forms: both field models on a field whose line integral is known."""

import numpy as np
import pytest

from contact_planner.core.path import ShapePath
from contact_planner.model.connection import Atlas
from contact_planner.planning.gains import displacement_table, gains_table


def _quadratic_atlas():
    """One pattern; P = quadratic per row, A = grad P (both interpolated to about 1e-5)."""
    ax = np.linspace(-1.2, 1.2, 13)
    X, Y = np.meshgrid(ax, ax, indexing="ij")
    coef = np.array([[0.3, -0.2, 0.5, 0.1, 0.0], [-0.4, 0.25, 0.0, 0.3, -0.2], [0.1, 0.2, -0.3, 0.0, 0.4]])

    def pot(x, y):  # (3, ...) rows x, y, theta: a x + b y + c x^2 + d x y + e y^2
        return np.stack([c[0] * x + c[1] * y + c[2] * x**2 + c[3] * x * y + c[4] * y**2 for c in coef])

    grad = np.stack([np.stack([c[0] + 2 * c[2] * X + c[3] * Y, c[1] + c[3] * X + 2 * c[4] * Y], -1)
                     for c in coef], -2)  # (n, n, 3, 2)
    atlas = Atlas(robot="synthetic", legs=["L1"], patterns=np.ones((1, 1), bool), ax1=ax, ax2=ax,
                  A=grad[None], P=np.moveaxis(pot(X, Y), 0, -1)[None], residual=np.zeros((1, 3)), fit="lsq",
                  build_time_s=0.0, solves=0)
    return atlas, pot


@pytest.mark.parametrize("path", [ShapePath.circle(0.9, 24), ShapePath.ellipse(0.8, 0.5, 30, (0.1, -0.2), 0.6)])
def test_both_field_models_give_the_exact_potential_difference(path):
    atlas, pot = _quadratic_atlas()
    r = path.shapes()
    p = pot(r[:, 0], r[:, 1]).T  # (M, 3)
    exact = np.roll(p, -1, axis=0) - p
    # the potential model interpolates P (cubic, about 5e-5 here); the line integral of the linear field is exact
    for field, tol in (("potential", 2e-4), ("line", 1e-9)):
        d = displacement_table(atlas, path, field)
        assert d.shape == (1, path.samples, 3)
        assert np.abs(d[0] - exact).max() < tol * np.abs(exact).max(), field
    assert np.abs(exact).max() > 0.05  # the segments do move


def test_gains_weight_the_displacement():
    d = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    assert np.allclose(gains_table(d, "lateral"), d[..., 1])
    assert np.allclose(gains_table(d, "90"), d[..., 1], atol=1e-12)
    with pytest.raises(ValueError):
        displacement_table(_quadratic_atlas()[0], ShapePath.circle(2.0, 8))  # leaves the grid


def test_cached_table_is_the_computed_one_loaded_from_beside_the_atlas(tmp_path, monkeypatch):
    import contact_planner.planning.gains as gains

    atlas, _ = _quadratic_atlas()
    path = ShapePath.circle(0.9, 24)
    assert gains.table_cache_file(atlas, path) is None  # no atlas cache file: nothing stored
    atlas.cache_path = str(tmp_path / "atlas-synthetic-0123.npz")
    f = gains.table_cache_file(atlas, path)
    assert f.parent == tmp_path and f.name.startswith("atlas-synthetic-0123-table-")
    assert f != gains.table_cache_file(atlas, ShapePath.circle(0.9, 25)) != gains.table_cache_file(atlas, path, "line")
    computed = gains.cached_displacement_table(atlas, path)
    assert f.is_file() and np.array_equal(computed, displacement_table(atlas, path))

    def no_compute(*_a):
        raise AssertionError("computed although stored")
    monkeypatch.setattr(gains, "displacement_table", no_compute)
    assert np.array_equal(gains.cached_displacement_table(atlas, path), computed)  # loaded
    monkeypatch.undo()
    f.write_bytes(b"not a table")
    assert np.array_equal(gains.cached_displacement_table(atlas, path), computed)  # unreadable: computed again
    assert np.array_equal(np.load(f), computed)


@pytest.mark.parametrize("shift", range(1, 48))
def test_a_path_on_the_atlas_boundary_is_inside_it(shift):
    """The circle of the grid's own radius, started at another sample (a Fourier path whose samples round
    a few 1e-16 rad beyond the boundary, as the true model's re-aimed paths do): both field models give the
    circle's own table, shifted."""
    from contact_planner.planning.true_model import shifted_path

    atlas, _ = _quadratic_atlas()
    circle = ShapePath.circle(float(atlas.ax1[-1]), 48)
    moved = shifted_path(circle, shift)
    for field in ("potential", "line"):
        d = displacement_table(atlas, moved, field)
        assert np.allclose(d, np.roll(displacement_table(atlas, circle, field), -shift, axis=1), atol=1e-9)
    with pytest.raises(ValueError, match="leaves the atlas grid"):  # beyond the boundary is still outside
        displacement_table(atlas, ShapePath.circle(float(atlas.ax1[-1]) + 1e-6, 48))
