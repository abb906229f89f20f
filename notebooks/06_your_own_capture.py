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
from uvbrdf.capture.alignment.align import align_capture
from uvbrdf.capture.files.capture_io import read_capture
from uvbrdf.capture.simulator.ground_truth import GroundTruth
from uvbrdf.capture.simulator.scene import make_scene
from uvbrdf.capture.simulator.simulate import simulate_capture
from uvbrdf.common.colour import linear_to_srgb8
from uvbrdf.common.metrics import angular_error
from uvbrdf.common.prose import say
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

# %% tags=["nbval-ignore-output"]
panel = explore.explorer(stack, rec)
display(panel)  # noqa: F821 - IPython's display

# %% [markdown]
# Where the notebook is read without a kernel (on GitHub, say) the widget above shows nothing
# (and its output depends on the front-end, so the tests do not compare it);
# here is what it draws at its starting state: the pixel of the sliders (the image centre) and
# the sample relit by the light of the sliders (0, 5, 25 cm).

# %%
rc_mid = (rec.shape[0] // 2, rec.shape[1] // 2)
fig = explore.pixel_figure(stack, rec, *rc_mid)
plt.show()
half_mm = 0.5e3 * rec.pixel_size * max(rec.shape)
fig, ax = plt.subplots(figsize=(4.5, 4.5))
ax.imshow(explore.relit_srgb(rec, (0.0, 0.05, 0.25)),
          extent=(-half_mm, half_mm, half_mm, -half_mm))
ax.plot(rc_mid[1] * 1e3 * rec.pixel_size - half_mm, rc_mid[0] * 1e3 * rec.pixel_size - half_mm,
        "c+", ms=12, label="the picked pixel")
ax.set_xlabel("x (mm)")
ax.set_ylabel("y (mm)")
ax.set_title("relit, light at (0, 5, 25) cm", fontsize=9)
ax.legend(fontsize=7, loc="lower right")
plt.show()
print(f"the explorer's starting pixel: row {rc_mid[0]}, column {rc_mid[1]} (the image centre)")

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
# The same surface as a still image from four sides (relief 8x), for readers without a kernel:

# %%
fig = explore.surface_stills(rec, height, z_scale=8)
plt.show()

# %% [markdown]
# ## 5. Checks
#
# The chain ran from raw photos: every photo's boards were found, the fitted slice passes
# through the pixel's measurements, and for a simulated capture the normals are compared with the
# simulator's truth: the error map, and its tail (the share of pixels above each error, with
# its percentiles), since a few badly fitted pixels pull the mean far above the median.

# %%
ok = obs["valid"]
fit_at_obs = np.interp(obs["theta_h"][ok], obs["fit_theta_h"], obs["fit_rho"][:, 1])
rel = np.median(np.abs(fit_at_obs / obs["rho"][ok, 1] - 1))
print(f"median relative misfit of the fitted slice at the photos of the pixel of Sec. 3 (row "
      f"{r0}, column {c0}): {rel:.3f}")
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
    pct = {q: float(np.percentile(err, q)) for q in (50, 90, 95, 99)}
    worst = err >= pct[95]
    print("percentiles: " + ", ".join(f"{q}th {v:.2f}" for q, v in pct.items())
          + f", max {err.max():.1f} deg; the worst 5 % of the pixels carry "
          f"{err[worst].sum() / err.sum():.0%} of the summed error; share of pixels above 1 / 3 "
          f"/ 10 deg: {np.mean(err > 1):.1%} / {np.mean(err > 3):.1%} / {np.mean(err > 10):.1%}")
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.6), gridspec_kw={"width_ratios": [1, 1.2]})
    im = ax[0].imshow(err, cmap="magma", vmin=0, vmax=max(1.0, pct[99]), extent=ext_mm,
                      interpolation="nearest")
    fig.colorbar(im, ax=ax[0], fraction=0.046, label="angular error (deg)")
    ax[0].set_title("normal error against the truth", fontsize=9)
    ax[0].set_xlabel("x (mm)")
    ax[0].set_ylabel("y (mm)")
    srt = np.sort(err.ravel())
    ax[1].semilogx(srt, 1 - np.arange(srt.size) / srt.size, color="C3")
    for q, v in pct.items():
        ax[1].axvline(v, color="0.6", lw=0.7, ls=":")
        ax[1].text(v, 0.9, f"{q}th", fontsize=7, rotation=90, ha="right")
    ax[1].axvline(err.mean(), color="C0", lw=1, label=f"mean {err.mean():.2f} deg")
    ax[1].set_xlabel("angular error (deg)")
    ax[1].set_ylabel("share of pixels with a larger error")
    ax[1].set_title("the tail of the normal error", fontsize=9)
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    plt.show()
    assert np.median(err) < 3.0, np.median(err)
print(f"chapter ran in {time.time() - T0:.0f} s")

# %% [markdown]
# ## 6. A real capture
#
# Every capture of the chapters is simulated, so the truth is known; the paper's Figs. 1 and
# 5-7 are real phone captures. A public real one: MaterialGAN (Guo et al. 2020) published
# hand-held flash captures of near-planar samples, rectified to the sample plane, nine 8-bit
# photos each with the camera positions (the flash at the lens). Their repository states no
# licence, so the project does not redistribute them: `uvbrdf fetch materialgan-cards-blue`
# downloads the printed-cards capture from the authors' repository at your request
# (`data_manifest/materialgan-cards-blue.json` records the source and the pinned commit), and
# `uvbrdf import materialgan FOLDER --out CAPTURE` turns it into a capture. When that folder
# is found (the fetch cache, or `$UVBRDF_DATA_DIR/real_cards-blue`), the cells below run on it.
# Otherwise (offline, and under the tests) they run on a **simulated stand-in**:
# `uvbrdf.capture.simulator.fewphoto_scenes.fewphoto_scene("card")`, nine simulated photos of a
# printed card with metallic ink, 8-bit, with clipped highlights and misregistration, and the cell
# says so. Either way a photo is left out of the fit and re-rendered by three models fitted to
# the other eight: the **few-photo model** (`uvbrdf.svbrdf.few_photo.fit_few_photo`, what
# `uvbrdf run` uses for up to twelve photos: a nested family from the flat baseline up to
# per-pixel normals and lobes, its level chosen by leave-one-photo-out, chapter 04 Sec. 10),
# the dictionary reconstruction of Sec. 4 (Eqs. 4-7), and the flat-normal baseline
# (`uvbrdf.svbrdf.baseline`). The flash power of a phone photo is unknown, so each
# re-rendering is compared after the one brightness scale that fits the photo best, clipped
# pixels counting as lower bounds (`uvbrdf.common.metrics.heldout_scaled_error`).

# %%
from uvbrdf.capture.files.materialgan import import_materialgan  # noqa: E402
from uvbrdf.capture.image_formation import saturated_mask  # noqa: E402
from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene  # noqa: E402
from uvbrdf.capture.stack import crop_stack, photo_subset  # noqa: E402
from uvbrdf.common.metrics import heldout_scaled_error  # noqa: E402
from uvbrdf.library.data import find_local_file  # noqa: E402
from uvbrdf.svbrdf.baseline import fit_baseline  # noqa: E402
from uvbrdf.svbrdf.evaluation import render_photos  # noqa: E402
from uvbrdf.svbrdf.few_photo import fit_few_photo  # noqa: E402
from uvbrdf.svbrdf.few_photo_levels import LEVELS  # noqa: E402

found = find_local_file("materialgan-cards-blue", "camera_pos.txt")
REAL = found is not None and all((found.parent / f"{i:02d}.png").is_file() for i in range(9))
if REAL:
    real_cap = import_materialgan(found.parent, OUT / "materialgan_cards_blue", overwrite=True)
    st_real = align_capture(real_cap, progress=False, verbose=False)
    print(f"REAL capture: MaterialGAN real_cards-blue from {found.parent} ({st_real.n_photos} "
          "photos, rectified by the authors)")
else:
    st_real, _ = fewphoto_scene("card", resolution=64, seed=0)
    print("SIMULATED STAND-IN: the MaterialGAN capture was not found (fetch it with `uvbrdf "
          "fetch materialgan-cards-blue`); these cells run on fewphoto_scene('card'), "
          f"{st_real.n_photos} simulated photos. Nothing below is a real measurement.")
h_r, w_r = st_real.shape
side = min(48, h_r, w_r)
st_real = crop_stack(st_real, slice((h_r - side) // 2, (h_r + side) // 2),
                     slice((w_r - side) // 2, (w_r + side) // 2))
LEFT_OUT = st_real.n_photos // 2
fit_q = np.setdiff1d(np.arange(st_real.n_photos), [LEFT_OUT])
train_real = photo_subset(st_real, fit_q)
fp_real = fit_few_photo(train_real, cv_pixels=side)
rec_real = reconstruct(train_real, lib, progress=False)
base_real = fit_baseline(train_real)
obs_q, ok_q = st_real.intensities[LEFT_OUT], st_real.valid[LEFT_OUT]
clip_q = saturated_mask(obs_q) & ~ok_q
preds = {"few-photo model": fp_real.render_photo(st_real, LEFT_OUT),
         "dictionary reconstruction": render_photos(rec_real, st_real, [LEFT_OUT])[0],
         "flat baseline": render_photos(base_real, st_real, [LEFT_OUT])[0]}
ho_real = {k: heldout_scaled_error(p, obs_q, ok_q, clip_q)[0] for k, p in preds.items()}
ho_scale = {k: float((p[ok_q] * obs_q[ok_q]).sum() / (p[ok_q] ** 2).sum())
            for k, p in preds.items()}
shares = ", ".join(f"{lv} {100 * v:.0f} %" for lv, v in fp_real.meta["level_share"].items()
                   if v > 0)
print(f"{side} x {side} px of the centre; fitted {fit_q.size} photos, photo {LEFT_OUT} left out; "
      "its re-rendering error (relative RMSE after the best brightness scale): "
      + ", ".join(f"{k} {v:.3f}" for k, v in ho_real.items())
      + f"; few-photo levels: {shares}")

# %%
lbl = "real" if REAL else "SIMULATED stand-in"
ext_r = 1e3 * st_real.pixel_size * np.array([0, side, side, 0])
top = max(float(np.percentile(st_real.intensities[LEFT_OUT], 99.5)), 1e-12)
fig, ax = plt.subplots(1, 5, figsize=(16, 3.5))
ax[0].imshow(np.clip(st_real.intensities[LEFT_OUT] / top, 0, 1) ** (1 / 2.2), extent=ext_r)
ax[0].set_title(f"{lbl}: photo {LEFT_OUT} (left out)", fontsize=9)
for a, (name, p) in zip(ax[1:4], preds.items(), strict=True):
    a.imshow(np.clip(ho_scale[name] * p / top, 0, 1) ** (1 / 2.2), extent=ext_r)
    a.set_title(f"{name}, fitted to the other {fit_q.size}\nrel. RMSE {ho_real[name]:.3f} "
                "(best scale)", fontsize=9)
im = ax[4].imshow(fp_real.level, cmap="viridis", vmin=-0.5, vmax=len(LEVELS) - 0.5,
                  extent=ext_r, interpolation="nearest")
ax[4].set_title("few-photo model: level per pixel", fontsize=9)
cb = fig.colorbar(im, ax=ax[4], ticks=range(len(LEVELS)), fraction=0.046)
cb.ax.set_yticklabels(LEVELS, fontsize=8)
for a in ax:
    a.set_xlabel("x (mm)")
ax[0].set_ylabel("y (mm)")
fig.tight_layout()
plt.show()

# %%
best = min(ho_real, key=ho_real.get)
e_fp, e_rec, e_base = (ho_real[k] for k in preds)
say(f"""
    On the {lbl} capture the left-out photo's relative RMSE after its best brightness scale is
    {e_fp:.3f} for the few-photo model, {e_rec:.3f} for the dictionary reconstruction and
    {e_base:.3f} for the flat-normal baseline; the lowest is the {best}'s. The few-photo model
    chose its levels by leave-one-photo-out on the {fit_q.size} photos it saw ({shares} of the
    pixels): with so few photos a ten-exemplar mixture per pixel is barely constrained under a
    new flash position, and the nested model adds freedom only where the left-out photos
    showed a gain (chapter 04, Secs. 7 and 10).
    """)
assert all(np.isfinite(v) and 0 < v < 1 for v in ho_real.values()), ho_real
assert np.all(np.isfinite(fp_real.normals)) and np.all(np.isfinite(rec_real.normals))
# the few-photo model contains the baseline and keeps it unless the held-out photos show a gain
assert ho_real["few-photo model"] <= 1.05 * ho_real["flat baseline"], ho_real
print(f"section 6 on the {lbl} capture; chapter ran in {time.time() - T0:.0f} s")
