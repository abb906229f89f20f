"""The exemplar step of Sec. 4: energy-normalised selection vs the raw-abundance rule."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.exemplars import select_exemplars


def _problem(seed: int = 0):
    """P pixels, each one of two true atoms (shapes 1 and 3); a dark atom and a 'mirror' atom
    (bright at one sample only) are in the dictionary too."""
    rng = np.random.default_rng(seed)
    q, m, p = 40, 8, 60
    th = np.linspace(0, 0.7, q)
    atoms = np.stack([np.exp(-((th - 0.1 * i) ** 2) / (0.02 + 0.03 * i)) + 0.2 * (i % 3)
                      for i in range(m)], axis=1)                  # (Q, M), positive
    atoms[:, 6] = 0.002 * atoms[:, 1] + 0.001                      # very dark
    atoms[:, 7] = 1e-4
    atoms[0, 7] = 5.0                                              # mirror-like: one bright sample
    colour = rng.uniform(0.3, 1.0, (m, 3))
    d = atoms[None, :, :, None] * colour[None, None]               # (1, Q, M, 3)
    d = np.repeat(d, p, axis=0).astype(np.float32)
    c = np.zeros((p, m))
    c[: p // 2, 1] = rng.uniform(0.5, 1.5, p // 2)
    c[p // 2:, 3] = rng.uniform(0.5, 1.5, p - p // 2)
    y = np.einsum("pqmc,pm->pqc", d, c)
    y = y * (1 + 0.01 * rng.normal(size=y.shape))
    return d, y.astype(np.float32), np.ones((p, q), np.float32)


def test_energy_normalised_selection_finds_the_true_atoms() -> None:
    d, y, w = _problem()
    sel = select_exemplars(d, y, w, k=2, method="l1")
    assert sorted(sel.indices.tolist()) == [1, 3]
    assert sel.scores.sum() == pytest.approx(1.0)
    assert sel.scores[6] < 0.05 and sel.scores[7] < 0.05
    # K larger than the dictionary is capped
    assert select_exemplars(d, y, w, k=50).indices.size == d.shape[2]


def test_raw_abundances_favour_the_dark_atom() -> None:
    d, y, w = _problem()
    raw = select_exemplars(d, y, w, k=2, method="raw-l1", lam=0.0)
    norm = select_exemplars(d, y, w, k=2, method="l1", lam=0.0)
    # a dark atom needs a huge abundance for the same signal: the raw rule rewards that
    assert raw.scores[6] > norm.scores[6]


def test_screening_pool_keeps_the_answer() -> None:
    d, y, w = _problem(1)
    d = np.concatenate([np.concatenate([d] * 5, axis=2)] * 5, axis=0)   # 40 atoms, 300 pixels
    y = np.concatenate([y] * 5, axis=0)
    w = np.concatenate([w] * 5, axis=0)
    sel = select_exemplars(d, y, w, k=2, pool_size=16, screen_pixels=32)
    assert sorted(i % 8 for i in sel.indices.tolist()) == [1, 3]


def test_bad_input() -> None:
    d, y, w = _problem()
    with pytest.raises(UvbrdfError):
        select_exemplars(d, y, w, method="nope")
    with pytest.raises(UvbrdfError):
        select_exemplars(d[..., 0], y, w)
    with pytest.raises(UvbrdfError):
        select_exemplars(d, y[:3], w)
    with pytest.raises(UvbrdfError, match="no valid"):
        select_exemplars(d, y, np.zeros_like(w))
