"""The tabulation grid: node angles, MERL's index rules, trilinear weights."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf.grid import MERL_GRID, Grid, as_grid
from uvbrdf.errors import UvbrdfError


@pytest.mark.parametrize("g", [MERL_GRID, Grid(90, 45, 45), Grid(7, 5, 3)])
def test_nodes_map_back_to_themselves(g: Grid) -> None:
    assert np.array_equal(g.nearest_index(*g.angles()), np.arange(g.size))


def test_merl_theta_h_index_rule() -> None:
    # MERL: i = floor(sqrt(theta_h / (pi/2)) * 90); bin i starts at (i/90)^2 * 90 degrees
    i = np.arange(90)
    inside = ((i + 0.5) / 90) ** 2 * np.pi / 2
    assert np.array_equal(MERL_GRID.nearest_index(inside, 0.0, 0.0), i * 90 * 180)
    assert MERL_GRID.nearest_index(-0.1, 0.0, 0.0) == 0  # theta_h <= 0 -> bin 0
    assert MERL_GRID.nearest_index(np.pi / 2, 0.0, 0.0) == 89 * 90 * 180  # clamped


def test_phi_d_folding() -> None:
    a = MERL_GRID.nearest_index(0.3, 0.4, -0.5)
    b = MERL_GRID.nearest_index(0.3, 0.4, np.pi - 0.5)
    assert a == b


def test_trilinear_weights_reproduce_linear_functions() -> None:
    g = Grid(20, 10, 12)
    th, td, pd = g.angles()
    f = np.sqrt(th / (np.pi / 2)) * 3.0 + td * 2.0  # linear in the warped coordinates
    rng = np.random.default_rng(0)
    q = (rng.uniform(0, np.pi / 2 * (18 / 20) ** 2, 50), rng.uniform(0, np.pi / 2 * 0.85, 50),
         rng.uniform(0, np.pi, 50))
    idx, w = g.trilinear(*q)
    np.testing.assert_allclose(w.sum(-1), 1.0)
    np.testing.assert_allclose((f[idx] * w).sum(-1), np.sqrt(q[0] / (np.pi / 2)) * 3 + q[1] * 2,
                               atol=1e-9)


def test_univariate_indices_are_the_collocated_nodes() -> None:
    g = Grid(10, 4, 6)
    th, td, pd = (a[g.univariate_indices()] for a in g.angles())
    assert np.all(td == 0) and np.all(pd == 0)
    np.testing.assert_allclose(th, g.theta_h_nodes())


def test_as_grid_and_errors() -> None:
    assert as_grid("merl") is MERL_GRID
    assert as_grid((3, 2, 1)).size == 6
    with pytest.raises(UvbrdfError, match="unknown resolution"):
        as_grid("huge")
    with pytest.raises(UvbrdfError, match="positive integer"):
        Grid(0, 1, 1)
    with pytest.raises(UvbrdfError, match="expected NH,ND,NP"):
        as_grid("90,x,45")
    with pytest.raises(UvbrdfError, match="resolution must be"):
        as_grid(3.5)  # type: ignore[arg-type]
