"""Property-based tests of the Rusinkiewicz coordinates (uvbrdf.brdf.coords)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uvbrdf.brdf.coords import (
    dirs_to_half_diff,
    fold_phi_d,
    half_diff_to_dirs,
    local_frame,
    normalize,
    spherical_to_vector,
    to_local,
)

angle = st.floats(0.0, 1.0, allow_nan=False)


def _hemi(u: float, v: float) -> np.ndarray:
    return spherical_to_vector(np.arccos(1 - u * 0.999), 2 * np.pi * v)


@settings(max_examples=200, deadline=None)
@given(angle, angle, angle, angle)
def test_round_trip_dirs_angles_dirs(u1: float, v1: float, u2: float, v2: float) -> None:
    wi, wo = _hemi(u1, v1), _hemi(u2, v2)
    th, ph, td, pd = dirs_to_half_diff(wi, wo)
    wi2, wo2 = half_diff_to_dirs(th, td, pd, ph)
    np.testing.assert_allclose(wi2, wi, atol=1e-9)
    np.testing.assert_allclose(wo2, wo, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(0, np.pi / 2 - 1e-3), st.floats(0, np.pi / 2 - 1e-3), st.floats(0.01, 3.1),
       st.floats(-3.1, 3.1))
def test_round_trip_angles_dirs_angles(th: float, td: float, pd: float, ph: float) -> None:
    wi, wo = half_diff_to_dirs(th, td, pd, ph)
    th2, ph2, td2, pd2 = dirs_to_half_diff(wi, wo)
    assert np.isclose(th2, th, atol=1e-9) and np.isclose(td2, td, atol=1e-9)
    if th > 1e-6 and td > 1e-6:
        assert np.isclose(np.cos(pd2), np.cos(pd), atol=1e-7)
        assert np.isclose(np.sin(pd2), np.sin(pd), atol=1e-7)


@settings(max_examples=200, deadline=None)
@given(angle, angle, angle, angle)
def test_reciprocity_swaps_phi_d_by_pi(u1: float, v1: float, u2: float, v2: float) -> None:
    wi, wo = _hemi(u1, v1), _hemi(u2, v2)
    a = dirs_to_half_diff(wi, wo)
    b = dirs_to_half_diff(wo, wi)
    assert np.isclose(a[0], b[0], atol=1e-12) and np.isclose(a[2], b[2], atol=1e-12)
    if a[2] > 1e-6 and a[0] > 1e-6:
        assert np.isclose(np.cos(a[3] - b[3]), -1.0, atol=1e-9)  # phi_d -> phi_d + pi
        assert np.isclose(np.cos(2 * (fold_phi_d(a[3]) - fold_phi_d(b[3]))), 1.0, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(angle, angle)
def test_collocated_gives_theta_d_exactly_zero(u: float, v: float) -> None:
    w = _hemi(u, v)
    th, _, td, pd = dirs_to_half_diff(w, w)
    assert td == 0.0 and pd == 0.0
    assert np.isclose(th, np.arccos(np.clip(w[2], -1, 1)), atol=1e-7)


def test_vectorised_shapes() -> None:
    rng = np.random.default_rng(0)
    wi = normalize(rng.normal(size=(4, 5, 3)) + [0, 0, 3])
    wo = normalize(rng.normal(size=(4, 5, 3)) + [0, 0, 3])
    out = dirs_to_half_diff(wi, wo)
    assert all(o.shape == (4, 5) for o in out)
    a, b = half_diff_to_dirs(*(o for o in (out[0], out[2], out[3])), out[1])
    assert a.shape == b.shape == (4, 5, 3)


@settings(max_examples=100, deadline=None)
@given(angle, angle)
def test_local_frame_is_orthonormal_and_maps_normal_to_z(u: float, v: float) -> None:
    n = spherical_to_vector(np.arccos(1 - 2 * u), 2 * np.pi * v)
    f = local_frame(n)
    np.testing.assert_allclose(f @ f.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(to_local(n, n), [0, 0, 1], atol=1e-12)
