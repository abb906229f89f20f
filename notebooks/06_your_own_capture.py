# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 06 — Your own capture: from photos to an explorable result
#
# *Hui et al., "Reflectance Capture using Univariate Sampling of BRDFs", ICCV 2017 — Sec. 4
# (acquisition, calibration, Eqs. 4-7) and Sec. 5 (surface, relighting), end to end.*
#
# The earlier chapters take each step on its own. This one runs the whole chain on a folder of
# flash photos of a sample placed in the printed target's window (`uvbrdf target`), as a
# phone delivers them: the four checkerboards found in every photo, the photos rectified onto
# the sample plane (chapter 03), per-pixel normals and BRDFs (chapter 04), the surface and
# novel lights (chapter 05). Then it lets you look inside the result: pick a pixel and see the
# BRDF values its photos measured against the fitted curve, move a light and see the sample
# relit, turn the 3-D surface around.
#
# **Your capture.** Set `CAPTURE` to a capture folder (a `capture.json` beside the photos;
# `uvbrdf init PHOTOS --out CAPTURE` writes one from a folder of phone photos, the README's
# capture protocol says how to take them). Left at `None`, the chapter uses the demo's capture
# (`make demo` writes it to `results/capture`) or, when that does not exist, simulates one:
# 24 photos of a sample with relief and four materials, rendered as a phone would take them,
# with the simulator's ground truth kept for the checks at the end. The command line does the
# same in one go: `uvbrdf run CAPTURE --out OUT` writes `OUT/report.html`.

# %%
CAPTURE = None            # e.g. "/path/to/my_capture" (folder with capture.json)
MM_PER_PIXEL = 1.0        # resolution of the rectified sample plane

# %%
# %matplotlib inline
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from uvbrdf.apply import explore
from uvbrdf.apply.relight import relight
from uvbrdf.capture.align import align_capture
from uvbrdf.capture.capture_io import read_capture
from uvbrdf.capture.scene import make_scene
from uvbrdf.capture.simulate import GroundTruth, simulate_capture
from uvbrdf.common.colour import linear_to_srgb8
from uvbrdf.common.metrics import angular_error
from uvbrdf.library.core import load_library
from uvbrdf.surface.mesh import surface_from_reconstruction
from uvbrdf.svbrdf.ground_truth import truth_normals_at
from uvbrdf.svbrdf.pipeline import reconstruct
from uvbrdf.svbrdf.result import normals_to_rgb

plt.rcParams.update({"figure.dpi": 80, "font.size": 9})
T0 = time.time()
OUT = Path("outputs") / "06_your_own_capture"
OUT.mkdir(parents=True, exist_ok=True)
lib = load_library("synthetic", "medium", progress=False)

if CAPTURE is None:
    demo = Path("..") / "results" / "capture"
    if (demo / "capture.json").is_file():
        CAPTURE = demo
    else:
        CAPTURE = OUT / "capture"
        if not (CAPTURE / "capture.json").is_file():
            scene = make_scene("default", lib, resolution=200, seed=4)
            simulate_capture(CAPTURE, lib, scene, n_photos=24, width=480, height=360, seed=4,
                             progress=False)
CAPTURE = Path(CAPTURE)
cap = read_capture(CAPTURE)
SIMULATED = (CAPTURE / "gt.npz").is_file()
print(f"capture: {CAPTURE} ({len(cap.photos)} photos"
      f"{', simulated: ground truth available' if SIMULATED else ''})")

# %% [markdown]
# ## 1. The photos
#
# A few of the photos as they were taken (before rectification): the sample in the window, the
# four boards around it, the flash's highlight moving with the phone.

# %%
show = np.linspace(0, len(cap.photos) - 1, 4).round().astype(int)
fig, ax = plt.subplots(1, 4, figsize=(12, 2.6))
for a, i in zip(ax, show, strict=True):
    img = np.asarray(cap.read_photo(int(i)), np.float64)
    a.imshow(np.clip(img / max(np.percentile(img, 99), 1e-9), 0, 1) ** (1 / 2.2))
    a.set_title(cap.photos[i].file, fontsize=8)
    a.set_xticks([]), a.set_yticks([])
fig.tight_layout()

# %% [markdown]
# ## 2. Align, reconstruct, integrate
#
# `align_capture` finds the boards, estimates each photo's camera pose from its homography
# (self-calibrating the intrinsics when the capture gives none), rectifies the photos onto the
# sample plane and records each pixel's camera and flash position: the aligned stack.
# `reconstruct` then fits the normals and SV-BRDFs with the package's defaults, and
# `surface_from_reconstruction` integrates the normals into a height field.

# %%
t = time.time()
stack = align_capture(CAPTURE, pixel_size_m=MM_PER_PIXEL * 1e-3, progress=False, verbose=False)
t_align = time.time() - t
t = time.time()
rec = reconstruct(stack, lib, progress=False)
t_rec = time.time() - t
height = surface_from_reconstruction(rec)
print(f"aligned {stack.n_photos} of {len(cap.photos)} photos in {t_align:.0f} s "
      f"({stack.shape[0]} x {stack.shape[1]} px of {MM_PER_PIXEL} mm); reconstructed in "
      f"{t_rec:.0f} s; exemplars: " + ", ".join(n.removeprefix("synth-")
                                                for n in rec.exemplar_names[:5]) + " ...")
print(f"relief {1e3 * np.ptp(height):.2f} mm from lowest to highest point; in-sample error "
      f"{rec.meta['in_sample_error']:.3f} (relative RMSE of the fitted photos)")

# %%
ext_mm = 1e3 * rec.pixel_size * np.array([0, rec.shape[1], rec.shape[0], 0])
fig, ax = plt.subplots(1, 3, figsize=(12, 3.3))
ax[0].imshow(normals_to_rgb(rec.normals), extent=ext_mm)
ax[0].set_title("normals, $(\\mathbf{n}+1)/2$")
im = ax[1].imshow(1e3 * (height - height.mean()), cmap="terrain", extent=ext_mm)
ax[1].set_title("height")
fig.colorbar(im, ax=ax[1], fraction=0.046, label="mm (zero mean)")
im = ax[2].imshow(np.degrees(rec.theta_h_min()), cmap="cividis", extent=ext_mm)
ax[2].set_title(r"smallest $\theta_h$ seen (where the BRDF's peak was observed)")
fig.colorbar(im, ax=ax[2], fraction=0.046, label="deg")
for a in ax:
    a.set_xlabel("x (mm)")
ax[0].set_ylabel("y (mm)")
fig.tight_layout()

# %% [markdown]
# ## 3. Inside one pixel
#
# At a pixel, each photo's intensity divided by its shading ($E_q a_q/r^2\,\mathbf n\cdot\mathbf
# l$ at the estimated normal) is a measured BRDF value on the univariate slice. The fitted slice
# $\hat D\hat{\mathbf c}_p$ should pass through them; where the photos never reached small
# $\theta_h$ the curve's peak is extrapolated from the dictionary. The bars are the pixel's
# abundances of the exemplars. In JupyterLab the sliders of the explorer below pick any pixel
# and move a light; here, the glossiest of a 5 x 5 grid of pixels (the largest ratio between
# the fitted slice's peak and its value at the largest observed $\theta_h$):

# %%
grid = [(int(r), int(c)) for r in np.linspace(5, rec.shape[0] - 6, 5)
        for c in np.linspace(5, rec.shape[1] - 6, 5)]


def gloss(rc):
    f = explore.pixel_observations(stack, rec, *rc)["fit_rho"][:, 1]
    return f.max() / max(f[-1], 1e-12)


r0, c0 = max(grid, key=gloss)
fig = explore.pixel_figure(stack, rec, r0, c0)
plt.show()
obs = explore.pixel_observations(stack, rec, r0, c0)

# %%
panel = explore.explorer(stack, rec)
display(panel)  # noqa: F821 - IPython's display

# %% [markdown]
# ## 4. Novel lights and the surface in 3-D
#
# The reconstruction renders the sample for any camera and light with the full 3-D BRDFs
# (`uvbrdf.apply.relight`): here a light moving around the sample at 25 cm height, with the
# camera 30 cm above it.

# %%
angles = np.radians([0, 90, 180, 270])
frames = [relight(rec, [0.0, 0.0, 0.30], [0.10 * np.cos(a), 0.10 * np.sin(a), 0.25])
          for a in angles]
expo = 1.0 / max(np.percentile(np.stack(frames), 99), 1e-12)
fig, ax = plt.subplots(1, 4, figsize=(12, 3.0))
for a, f, ang in zip(ax, frames, angles, strict=True):
    a.imshow(linear_to_srgb8(f * expo), extent=ext_mm)
    a.set_title(f"light at azimuth {np.degrees(ang):.0f} deg", fontsize=8)
    a.set_xlabel("x (mm)")
fig.tight_layout()

# %% [markdown]
# The surface, textured with the reconstruction's albedo (interactive in JupyterLab with
# pyvista's trame backend; a picture when the notebook runs headless):

# %%
explore.surface_view(rec, height, z_scale=8.0)

# %% [markdown]
# ## 5. Checks
#
# The chain ran from raw photos: every photo's boards were found, the fitted slice passes
# through the pixel's measurements, and for a simulated capture the normals are compared with the
# simulator's truth.

# %%
ok = obs["valid"]
fit_at_obs = np.interp(obs["theta_h"][ok], obs["fit_theta_h"], obs["fit_rho"][:, 1])
rel = np.median(np.abs(fit_at_obs / obs["rho"][ok, 1] - 1))
print(f"median relative misfit of the fitted slice at the centre pixel's photos: {rel:.3f}")
assert stack.n_photos >= 0.8 * len(cap.photos)
assert np.all(np.isfinite(rec.normals)) and np.isfinite(height).all()
assert rel < 0.2, rel
assert panel is not None and len(frames) == 4
if SIMULATED:
    gt = GroundTruth.load(CAPTURE / "gt.npz")
    truth = truth_normals_at(gt, stack.world_points)
    err = np.degrees(angular_error(rec.normals, truth))
    print(f"normals against the simulator's truth: mean {err.mean():.2f} deg, median "
          f"{np.median(err):.2f} deg")
    assert np.median(err) < 3.0, np.median(err)
print(f"chapter ran in {time.time() - T0:.0f} s")
