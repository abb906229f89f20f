"""apply.explore: a pixel's measurements against its fit, relit images, the widget panel."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.apply import explore
from uvbrdf.capture.simulator.scene import make_scene
from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.core import load_library
from uvbrdf.svbrdf.pipeline import reconstruct


@pytest.fixture(scope="module")
def fitted():
    lib = load_library("synthetic", "coarse", progress=False)
    scene = make_scene("flat", lib, size_mm=10, resolution=8, seed=0,
                       materials=["synth-red-phenolic"])
    stack, _ = simulate_rectified_stack(lib, scene, n_photos=24, noise=0.0, seed=0)
    return stack, reconstruct(stack, lib, regularization=0.0, k=3, progress=False)


def test_pixel_observations_follow_the_fit(fitted):
    stack, rec = fitted
    obs = explore.pixel_observations(stack, rec, 4, 4)
    ok = obs["valid"]
    assert ok.sum() >= 20
    fit = np.interp(obs["theta_h"][ok], obs["fit_theta_h"], obs["fit_rho"][:, 0])
    # noise-free photos of one library material: the fitted slice passes through them
    assert np.median(np.abs(fit / obs["rho"][ok, 0] - 1)) < 0.05
    with pytest.raises(UvbrdfError, match="outside"):
        explore.pixel_observations(stack, rec, 8, 0)


def test_relit_and_widgets(fitted):
    stack, rec = fitted
    img = explore.relit_srgb(rec, [0.05, 0.0, 0.2])
    assert img.shape == (*rec.shape, 3) and img.dtype == np.uint8 and img.max() > 100
    pytest.importorskip("ipywidgets")
    panel = explore.explorer(stack, rec)
    assert len(panel.children) == 4
    row = panel.children[0].children[0]
    row.value = 2                                  # moving a slider redraws without error
    assert explore.notebook_backend() in ("static", "trame")
