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
# # 04 — Per-pixel normals and SV-BRDFs from the aligned stack
#
# *Hui et al., "Reflectance Capture using Univariate Sampling of BRDFs", ICCV 2017 — Sec. 4
# (Eqs. 4-7), Fig. 5.*
#
# Photo $q$ sees pixel $p$ of a near-planar sample, lit by the flash next to the lens, as
#
# $$I_p^q = \frac{E_q\,a_q(p)}{r_{pq}^2}\;\rho_p(\theta_h,\theta_d,\phi_d)\;(\mathbf n_p\cdot
# \mathbf l_p^q),\qquad \rho_p = D\,\mathbf c_p,\ \mathbf c_p\ge 0,$$
#
# i.e. $\mathbf I_p = B(\mathbf n_p,\mathbf l_p,\mathbf v_p)\,\mathbf c_p$ with $B = SD$. The paper
# estimates normals and abundances per pixel (Eq. 4, with an $\ell_1$ prior), first on the whole
# dictionary with flat normals to pick K = 10 **exemplars** $\hat D$, then by an **iterative local
# search** (Eq. 6: a grid of $(\tilde\theta,\tilde\phi)$ candidates around the current normal,
# $T_\theta$ from 5 to 0.1 deg and $T_\phi$ from 50 to 1 deg) alternating with the NNLS update of
# $\mathbf c$ (Eq. 7). This chapter runs `uvbrdf.svbrdf.pipeline` on simulated captures with ground
# truth and checks normals, BRDFs, novel-lighting re-renderings and held-out photos, and how all
# of it degrades.

# %%
# %matplotlib inline
import time

import matplotlib.pyplot as plt
import numpy as np

from uvbrdf.capture.scene import make_scene
from uvbrdf.capture.simulate import simulate_rectified_stack
from uvbrdf.library.core import load_library
from uvbrdf.svbrdf.baseline import fit_baseline
from uvbrdf.svbrdf.pipeline import (
    brdf_relative_error,
    degrade_srgb8,
    misregister,
    photo_subset,
    reconstruct,
    relative_rmse,
)
from uvbrdf.svbrdf.result import angular_error, normals_to_rgb

plt.rcParams.update({"figure.dpi": 80, "font.size": 9})
T0 = time.time()
lib = load_library("synthetic", "medium", progress=False)


def normal_errors(res, gt):
    e = np.degrees(angular_error(res.normals, gt.normals))
    return float(e.mean()), float(np.percentile(e, 95)), e


def novel_rmse(res, gt):
    return [relative_rmse(res.render(gt.novel_camera_positions[i], gt.novel_light_positions[i],
                                     gt.novel_light_intensities[i]), gt.novel_images[i])
            for i in range(len(gt.novel_images))]


def heldout(res_or_base, stack, photos):
    pred = np.stack([res_or_base.render(stack.camera_positions[q], stack.light_positions[q],
                                        stack.light_intensities[q], stack.light_axes[q],
                                        stack.falloff_exponent) for q in photos])
    return relative_rmse(pred, stack.intensities[photos], stack.valid[photos])


# %% [markdown]
# ## 1. The default capture
#
# 100 hand-held flash photos (1 % noise, flash 1 cm from the lens, camera 15-40 cm away, flash
# falloff $\cos^2$), of a 40 mm sample with four library materials and relief (bumps, a ridge
# and embossed lettering), rendered on a 32 x 32 grid by `uvbrdf.capture.simulate` (small, so that the
# chapter runs in CI). Six extra photos are
# held out for the held-out-photo check. The reconstruction chooses its prior strength and its
# number of exemplars by cross-validation over photos (Sec. 5 of this notebook).

# %%
scene = make_scene("default", lib, size_mm=40, resolution=32, seed=1)
stack_all, gt = simulate_rectified_stack(lib, scene, n_photos=106, noise=0.01, seed=1)
train, held = np.arange(100), np.arange(100, 106)
stack = photo_subset(stack_all, train)
t = time.time()
res = reconstruct(stack, lib, cv_crop=16)
t_default = time.time() - t
mean_err, p95_err, err = normal_errors(res, gt)
print(f"materials: {gt.material_names}")
print(f"exemplars: {res.exemplar_names[:6]} ...  (K' = {res.n_exemplars}, s = {res.meta['strength']})")
print(f"normal error: mean {mean_err:.2f} deg, 95th percentile {p95_err:.2f} deg; "
      f"in-sample error {100 * res.meta['in_sample_error']:.1f} %; {t_default:.0f} s")

# %% [markdown]
# Normal maps in false colour ($(\mathbf n + 1)/2$, as the paper's Fig. 5b), the angular error
# and its histogram:

# %%
fig, ax = plt.subplots(1, 4, figsize=(12, 3))
ax[0].imshow(normals_to_rgb(gt.normals)); ax[0].set_title("true normals")
ax[1].imshow(normals_to_rgb(res.normals)); ax[1].set_title("estimated normals")
im = ax[2].imshow(err, vmin=0, vmax=5, cmap="magma"); ax[2].set_title("error (deg)")
plt.colorbar(im, ax=ax[2], fraction=0.046)
ax[3].hist(err.ravel(), bins=40, range=(0, 6)); ax[3].set_xlabel("normal error (deg)")
for a in ax[:3]:
    a.axis("off")
plt.tight_layout()

# %% [markdown]
# Abundance maps of the exemplars (mean over RGB), the $\theta_h$ coverage (the smallest
# $\theta_h$ each pixel saw: where it is large the specular peak was never observed and the
# BRDF's lobe is extrapolated from the dictionary) and the normal uncertainty (Laplace
# approximation from the curvature of the data cost):

# %%
k_show = min(4, res.n_exemplars)
fig, ax = plt.subplots(1, k_show + 2, figsize=(2.6 * (k_show + 2), 2.6))
for k in range(k_show):
    ax[k].imshow(res.abundances[..., k, :].mean(-1), cmap="viridis")
    ax[k].set_title(res.exemplar_names[k].replace("synth-", ""), fontsize=8)
ax[k_show].imshow(np.degrees(res.theta_h_min()), cmap="cividis"); ax[k_show].set_title("min θh seen")
ax[k_show + 1].imshow(np.degrees(res.normal_uncertainty), vmax=3); ax[k_show + 1].set_title("σ_n (deg)")
for a in ax:
    a.axis("off")
plt.tight_layout()

# %% [markdown]
# $\sigma_n$ holds the abundances fixed, so it is optimistic: it *ranks* the pixels (where it
# is large the error tends to be large) but does not calibrate them, most of all at pixels
# where a share of a sharp exemplar can trade against the normal:

# %%
from scipy.stats import spearmanr

z = err / np.degrees(res.normal_uncertainty)
rank_corr = spearmanr(err.ravel(), res.normal_uncertainty.ravel())[0]
print(f"normal error / sigma_n: median {np.median(z):.1f}, 90th percentile "
      f"{np.percentile(z, 90):.1f}; rank correlation of error and sigma_n {rank_corr:.2f}")
assert np.median(z) > 1 and rank_corr > 0.3

# %% [markdown]
# Per-pixel BRDFs: the measured intensities divided by the shading ($E_q a_q/r^2\,\mathbf n\cdot
# \mathbf l$, with the estimated normal) against $\theta_h$, and the fitted univariate slice
# $\hat D\hat{\mathbf c}_p$ (`result.brdf_at(row, col)`, built on demand):

# %%
g = stack.geometry()
fig, ax = plt.subplots(1, 4, figsize=(12, 2.8))
for a, lab in zip(ax, range(4)):
    rr, cc = np.argwhere(gt.abundances[..., lab] > 0.99)[len(np.argwhere(gt.abundances[..., lab] > 0.99)) // 2]
    n = res.normals[rr, cc]
    l_, v_ = g.light_dirs[:, rr, cc], g.view_dirs[:, rr, cc]
    h_ = (l_ + v_) / np.linalg.norm(l_ + v_, axis=-1, keepdims=True)
    th = np.arccos(np.clip(h_ @ n, -1, 1))
    shade = g.irradiance[:, rr, cc] * np.clip(l_ @ n, 1e-6, None)[:, None]
    ok = stack.valid[:, rr, cc]
    meas = stack.intensities[:, rr, cc] / shade
    grid_th = np.linspace(0, th.max(), 200)
    fit = res.brdf_at(rr, cc).univariate(grid_th)
    for c, col in enumerate("rgb"):
        a.semilogy(np.degrees(th[ok]), meas[ok, c], ".", color=col, ms=3)
        a.semilogy(np.degrees(grid_th), fit[:, c], "-", color=col, lw=1)
    a.set_title(gt.material_names[lab].replace("synth-", ""), fontsize=8)
    a.set_xlabel("θh (deg)")
ax[0].set_ylabel("ρ (1/sr)")
plt.tight_layout()

# %% [markdown]
# ### Novel lighting, held-out photos and per-pixel BRDF error
#
# The result re-renders the sample for any camera and light (`result.render(camera, light)`,
# full 3-D exemplar tables, so non-collocated lights see the BRDF's $\theta_d$ dependence).
# The simulator's ground truth holds four renderings with the light 10-15 cm from the camera.
# Held-out photos are six capture photos the reconstruction did not see. The per-pixel BRDF
# relative error is over all measured cells of the 3-D table, at pure pixels of each material.

# %%
nov = novel_rmse(res, gt)
ho = heldout(res, stack_all, held)
base100 = fit_baseline(stack)
ho_base100 = heldout(base100, stack_all, held)
true_rows = [lib.names.index(n) for n in gt.material_names]
brdf_err = {}
for lab, name in enumerate(gt.material_names):
    px = np.argwhere(gt.abundances[..., lab] > 0.99)[::25][:4]
    brdf_err[name] = float(np.median(brdf_relative_error(res, lib.table[true_rows],
                                                         gt.abundances, px)))
print("novel-lighting relative RMSE:", np.round(nov, 3))
print(f"held-out photos: {ho:.3f} (in-sample {res.meta['in_sample_error']:.3f}); "
      f"baseline {ho_base100:.3f} (in-sample {base100.in_sample_error:.3f})")
print("per-pixel BRDF relative error:", {k.replace('synth-', ''): round(v, 3) for k, v in brdf_err.items()})

# %%
i = int(np.argmax(nov))
img_r = res.render(gt.novel_camera_positions[i], gt.novel_light_positions[i], gt.novel_light_intensities[i])
top = np.percentile(gt.novel_images[i], 99.5)
fig, ax = plt.subplots(1, 3, figsize=(9, 3))
ax[0].imshow(np.clip(gt.novel_images[i] / top, 0, 1) ** (1 / 2.2)); ax[0].set_title("novel light: truth")
ax[1].imshow(np.clip(img_r / top, 0, 1) ** (1 / 2.2)); ax[1].set_title("re-rendered")
ax[2].imshow(np.abs(img_r - gt.novel_images[i]).sum(-1) / top, vmax=1); ax[2].set_title("|difference|")
for a in ax:
    a.axis("off")
plt.tight_layout()

# %% [markdown]
# What limits the novel-lighting error? Swap in the ground truth for one half of the estimate at
# a time: true normals with the estimated BRDFs, estimated normals with the true BRDFs (the
# remaining 1-2 % with both true come from rendering on the plane z = 0 instead of the relief's
# true heights).

# %%
import dataclasses

true_ab = np.repeat(gt.abundances[..., None], 3, -1).astype(np.float32)
oracle = dataclasses.replace(res, normals=gt.normals, abundances=true_ab,
                             exemplar_names=list(gt.material_names),
                             exemplar_table=lib.table[true_rows])
nov_both = novel_rmse(oracle, gt)
nov_true_n = novel_rmse(dataclasses.replace(res, normals=gt.normals), gt)
nov_true_brdf = novel_rmse(dataclasses.replace(oracle, normals=res.normals), gt)
print("true normals + true BRDFs:      ", np.round(nov_both, 3))
print("true normals + estimated BRDFs: ", np.round(nov_true_n, 3))
print("estimated normals + true BRDFs: ", np.round(nov_true_brdf, 3))
print("estimated both:                 ", np.round(nov, 3))

# %% [markdown]
# The normals dominate (the estimated BRDFs at the true normals are within a few per cent on
# three of the four images), and only in a handful of pixels: with the light 10-15 cm from the
# camera a flat sample shows no highlight in the 40 mm window, so the image's energy sits in
# the few tilted pixels whose mirror direction happens to meet the light. There a few tenths of
# a degree of normal error move a sharp highlight off its pixel. The BRDF half used to matter
# as much: an exemplar whose peak lies at half-angles the pixel never saw (the
# $\theta_h$-coverage map) costs almost nothing in the fit but lights up under the new light;
# the two guards below are what removed most of it. The target (3 %) is **not met** on these highlight-dominated
# images: even the true BRDFs rendered at the estimated normals (the third row) stay far from
# it, and those normals fit the training photos as well as the true ones do.
#
# How accurate would the normals have to be? Render the *true* BRDFs at the true normals, each
# tilted by a fixed angle $\delta$ in a random direction
# (`uvbrdf.svbrdf.result.perturb_normals`, five draws per $\delta$):

# %%
from uvbrdf.svbrdf.result import perturb_normals

deltas = [0.0, 0.02, 0.05, 0.1, 0.2, 0.5]
sens = np.array([np.mean([novel_rmse(dataclasses.replace(
    oracle, normals=perturb_normals(gt.normals, np.radians(d), seed=s)), gt) for s in range(5)],
    axis=0) for d in deltas])
for d, row in zip(deltas, sens, strict=True):
    print(f"normals off by {d:4.2f} deg: novel-lighting RMSE {np.round(row, 3)}")
fig, ax = plt.subplots(figsize=(5, 3))
for i in range(sens.shape[1]):
    ax.plot(deltas[1:], sens[1:, i], "o-", label=f"novel image {i}")
ax.axhline(0.03, color="k", ls="--", lw=1, label="target 3 %")
ax.axvline(err.mean(), color="gray", ls=":", lw=1, label="estimate's mean error")
ax.set_xscale("log"); ax.set_xlabel("normal error (deg), true BRDFs"); ax.set_ylabel("relative RMSE")
ax.legend(fontsize=7); plt.tight_layout()

# %% [markdown]
# With exact BRDFs, normals 0.05 deg off already miss the 3 % on some of these images, and the
# target needs them to about 0.02 deg, the level where the rendering's own approximation (the
# plane instead of the relief, first row) takes the rest of the budget. That is an order of
# magnitude below the mean error of the estimate (dotted line) and below what a per-pixel fit
# of 100 photos at 1 % noise pins down where a sharp lobe shows in only a few of them. The
# target, as stated for images whose energy sits in a few glints, is out of reach of any
# per-pixel estimate of this capture; a prior across pixels (one material, one smooth surface)
# would be the way to get closer.

# %%
assert sens[deltas.index(0.05)].max() > 0.03        # 0.05 deg of normal error already misses it
assert sens[deltas.index(0.5)].max() > 5 * 0.03     # the estimate's error level: far beyond it
assert np.all(np.diff(sens.max(axis=1)) > 0)        # the worst image degrades monotonically

# %% [markdown]
# ### Two guards against lobes the pixel never saw
#
# Two steps after the search keep small shares of sharp exemplars from trading against the
# normal (`uvbrdf.svbrdf.pipeline`, options `polish_levels` and `unseen_rise`):
#
# * **Polish**: the last two levels of the schedule again, every candidate normal with its own
#   NNLS fit of the abundances (variable projection), for the pixels that mix exemplars one of
#   which still rises beyond the half-angles the pixel saw. The scale-refit search scores a candidate
#   with the pixel's current BRDF, so a yellow-plastic pixel that had taken 11 % of a sharp
#   copper (which lit its brightest photos at a normal 0.8 deg off) could not get rid of it: at
#   the right normal the copper would overshoot.
# * **Unseen lobes**: an exemplar whose slice rises more than tenfold between the smallest
#   $\theta_h$ a pixel saw and $\theta_h = 0$ is dropped from that pixel when the fit's
#   residual grows by less than 50 % without it (one at a time, the others refitted).
#
# Without them, on this capture:

# %%
res_plain = reconstruct(stack, lib, cv_crop=16, polish_levels=0, unseen_rise=0.0)
m_plain, p_plain, _ = normal_errors(res_plain, gt)
nov_plain = novel_rmse(res_plain, gt)
ho_plain = heldout(res_plain, stack_all, held)
print(f"without: normals {m_plain:.2f} / {p_plain:.2f} deg, held-out {ho_plain:.3f}, "
      f"novel {np.round(nov_plain, 3)}")
print(f"with:    normals {mean_err:.2f} / {p95_err:.2f} deg, held-out {ho:.3f}, "
      f"novel {np.round(nov, 3)}")

# %% [markdown]
# Over four simulated default captures (this one and seeds 3, 5, 7) the two steps took the
# normals from 0.48 / 1.25 to 0.37 / 0.99 deg (mean / 95th percentile), the held-out-photo error
# from 0.130 to 0.062 (on seed 7 a PVC pixel had taken 24 % of a chrome mirror whose peak it
# never saw: a held-out photo that met the peak made that capture's error 1.65 with the polish
# alone) and the worst novel-lighting image from 0.31 to 0.12 (geometric mean); outside the
# dictionary the held-out error is 0.154 (0.167 without them), with 9 photos 0.236 (the
# baseline's: 0.275). Those numbers predate the Levenberg-Marquardt refinement below; with it
# (today's defaults) the two steps still take the four captures' held-out error from 0.395 to
# 0.056 (seed 7's chrome share alone makes 1.41 without the pruning) and the worst novel image
# from 0.113 to 0.063, while the normals are the same to 0.005 deg. On this capture alone the
# held-out error is slightly lower without them (above): the guards pay off where a lobe's peak
# was missed, not everywhere.

# %% [markdown]
# ### The last step: Levenberg-Marquardt on each normal
#
# The grid of Eq. (6) moves a normal along $\theta$ and $\phi$ by fixed steps. A sharp lobe
# that a pixel only saw on its flank (no photo near its peak) makes the data cost a narrow,
# curved valley in the normal: every candidate of the $3\times3$ window goes uphill even where
# the valley falls towards the truth, and the search stops there. Without noise and with the
# true materials as the dictionary the grid search alone leaves copper normals 2-3 degrees off
# at costs $10^6$ times that of the truth. So, without priors, the search's end point is refined
# by Levenberg-Marquardt steps on the normal's two tangent-plane coordinates, the abundances
# refitted by NNLS for every normal tried (variable projection; `uvbrdf.svbrdf.kernel.refine_at`,
# option `refine_iterations`). On the noise-free version of this capture:

# %%
true_lib = lib.subset(gt.material_names)
stack0_all, gt0 = simulate_rectified_stack(lib, scene, n_photos=100, noise=0.0, seed=1)
wp0 = stack0_all.world_points.copy()
wp0[..., 2] = gt0.height                 # the true heights: only the search is left to blame
stack0 = dataclasses.replace(stack0_all, world_points=wp0)
copper = gt0.labels == gt0.material_names.index("synth-copper-sharp")
e0 = {}
for name, iters in (("grid search only", 0), ("with refinement", 20)):
    r0 = reconstruct(stack0, true_lib, cv_crop=16, refine_iterations=iters)
    e0[name] = np.degrees(angular_error(r0.normals, gt0.normals))
    print(f"{name:17s}: normals {e0[name].mean():.3f} / {np.percentile(e0[name], 95):.3f} deg, "
          f"copper {e0[name][copper].mean():.3f} deg, in-sample {r0.meta['in_sample_error']:.4f}")
assert e0["with refinement"][copper].mean() < 0.3 * e0["grid search only"][copper].mean()
assert e0["with refinement"].mean() < 0.05

# %% [markdown]
# With 1 % noise the refinement can only reach what the photos determine, but it still moved
# every summary the right way: over the four simulated default captures (this one and seeds 3,
# 5, 7) normals 0.372 / 0.987 -> 0.309 / 0.879 deg, held-out photos 0.062 -> 0.059, the worst
# novel-lighting image 0.122 -> 0.066 (geometric mean; the polish was cut from two levels to one
# at the same time, which the refinement makes up for). Since the refinement goes below any grid,
# the search now stops one level short of the paper's schedule (0.15 / 1.5 deg instead of
# 0.1 / 1 deg; `uvbrdf.svbrdf.search.PAPER_SCHEDULE` keeps the paper's): the same four captures
# then give 0.307 / 0.880 deg, 0.056 and 0.063, with 9 photos (priors, no refinement) the
# held-out errors are no worse, and the 256 x 256 benchmark takes 22 s instead of 30.

# %% [markdown]
# ### Where the search starts
#
# The paper starts the local search from the flat normal. With relief, tilts beyond the first
# threshold let sharp lobes be explained by the wrong exemplars and the search stalls in a local
# minimum. `uvbrdf` starts from where each pixel's brightness peaks over the photos (with the
# light at the lens that is where $\mathbf h = \mathbf n$ for any isotropic BRDF whose slice
# falls off from its peak: a radially symmetric quadratic fit of $\log I$ in the half vector's
# projection, `uvbrdf.svbrdf.search.peak_normals`), walks the schedule pixel by pixel, and
# restarts badly fitted pixels from the half vectors of their brightest photos:

# %%
res_flat = reconstruct(stack, lib, regularization=0.0, start="flat", restarts=0)
m_flat, p_flat, _ = normal_errors(res_flat, gt)
print(f"flat start (the paper): normals {m_flat:.2f} / {p_flat:.2f} deg, "
      f"in-sample {res_flat.meta['in_sample_error']:.3f}")
print(f"peak start + restarts:  normals {mean_err:.2f} / {p95_err:.2f} deg, "
      f"in-sample {res.meta['in_sample_error']:.3f}")

# %% [markdown]
# ### RGB: one normal, one abundance vector times an RGB gain
#
# The issue suggests abundances per channel. Measured here, per-channel abundances let one
# channel borrow a lobe the others do not have: a red-only highlight at half-angles the pixel
# never saw costs nothing in the fit and shows up in held-out photos. The default model is
# therefore $c_{pkc} = a_{pk}\,g_{pc}$ (K + 2 unknowns per pixel instead of 3K): every lobe has
# the same shape in all channels, the gain carries the pixel's colour. The comparison on the
# default capture:

# %%
res_ind = reconstruct(stack, lib, regularization=0.0, channels="independent")
ho_ind = heldout(res_ind, stack_all, held)
nov_ind = novel_rmse(res_ind, gt)
m_ind, p_ind, _ = normal_errors(res_ind, gt)
print(f"per-channel abundances: normals {m_ind:.2f} / {p_ind:.2f} deg, held-out {ho_ind:.3f}, "
      f"novel {np.round(nov_ind, 3)}")
print(f"RGB-gain abundances:    normals {mean_err:.2f} / {p95_err:.2f} deg, held-out {ho:.3f}, "
      f"novel {np.round(nov, 3)}")

# %% [markdown]
# ## 2. Outside the dictionary
#
# The method's real use is on materials its dictionary does not contain: leave the four true
# materials out and reconstruct again.

# %%
lib_out = lib.without(list(gt.material_names))
res_out = reconstruct(stack, lib_out, regularization=1.0)
mean_o, p95_o, err_o = normal_errors(res_out, gt)
nov_o = novel_rmse(res_out, gt)
ho_o = heldout(res_out, stack_all, held)
brdf_err_o = {}
for lab, name in enumerate(gt.material_names):
    px = np.argwhere(gt.abundances[..., lab] > 0.99)[::25][:4]
    brdf_err_o[name] = float(np.median(brdf_relative_error(res_out, lib.table[true_rows],
                                                           gt.abundances, px)))
print(f"exemplars: {[n.replace('synth-', '') for n in res_out.exemplar_names[:5]]} ...")
print(f"normal error {mean_o:.2f} / {p95_o:.2f} deg; held-out {ho_o:.3f}; novel {np.round(nov_o, 3)}")
print("BRDF error:", {k.replace('synth-', ''): round(v, 3) for k, v in brdf_err_o.items()})

# %% [markdown]
# ## 3. Few photos: held-out photos against the flat-normal Lambert + global-lobe baseline
#
# An independent, direct implementation of Sec. 4 fitted 9-photo hand-held captures closely but
# re-rendered held-out photos worse than a baseline with flat normals, per-pixel Lambert albedo
# and one global specular lobe (`uvbrdf.svbrdf.baseline`). Here the same comparison on a
# 9-photo capture (six more photos held out). The cross-validation (leave-one-photo-out with 9
# photos) chooses both the prior strength and how many exemplars to keep, among regularised
# models only: leave-one-photo-out does not see the unregularised ten-exemplar fit fail (each
# left-out photo resembles its eight neighbours, while new photos catch highlights at
# half-angles none of the nine saw), so it is not offered to the CV; it is fitted below for
# comparison, with and without the two guards of Sec. 1 (polish, unseen-lobe pruning).

# %%
scene9 = make_scene("default", lib, size_mm=40, resolution=24, seed=2)
stack9_all, gt9 = simulate_rectified_stack(lib, scene9, n_photos=15, noise=0.01, seed=2)
tr9, ho9_idx = np.arange(9), np.arange(9, 15)
stack9 = photo_subset(stack9_all, tr9)
res9 = reconstruct(stack9, lib, cv_crop=24)   # the whole 24 x 24 sample
ho9 = heldout(res9, stack9_all, ho9_idx)
base9 = fit_baseline(stack9)
ho9_base = heldout(base9, stack9_all, ho9_idx)
res9_raw = reconstruct(stack9, lib, regularization=0.0)
ho9_raw = heldout(res9_raw, stack9_all, ho9_idx)
res9_bare = reconstruct(stack9, lib, regularization=0.0, polish_levels=0, unseen_rise=0.0)
ho9_bare = heldout(res9_bare, stack9_all, ho9_idx)
cv9 = res9.meta["cv"]
print(f"CV chose K' = {cv9['chosen'][0]}, s = {cv9['chosen'][1]}")
print(f"9 photos, held-out error: ours {ho9:.3f} (in-sample {res9.meta['in_sample_error']:.3f}), "
      f"unregularised K=10 {ho9_raw:.3f} (in-sample {res9_raw.meta['in_sample_error']:.3f}), "
      f"the same without the guards {ho9_bare:.3f} "
      f"(in-sample {res9_bare.meta['in_sample_error']:.3f}), "
      f"baseline {ho9_base:.3f} (in-sample {base9.in_sample_error:.3f})")

# %%
fig, ax = plt.subplots(figsize=(5, 2.8))
labels = [f"K={k}, s={s:g}" for k, s in cv9["models"]]
ax.plot(cv9["heldout_error"], "o-", label="held-out (LOO)")
ax.plot(cv9["train_error"], "s--", label="in-sample")
ax.set_xticks(range(len(labels)), labels, rotation=45, ha="right")
ax.set_ylabel("relative RMSE"); ax.legend(); ax.set_title("leave-one-photo-out CV, 9 photos")
plt.tight_layout()

# %% [markdown]
# ## 4. Graceful degradation
#
# Curves on a smaller sample (16 x 16 px, fixed prior strength s = 1, K = 10 unless varied):
# number of photos, noise, K, flash offset, 8-bit sRGB input with clipped highlights
# (over-exposed by up to two stops) and misregistration of up to two pixels.

# %%
scene_s = make_scene("default", lib, size_mm=30, resolution=16, seed=7)


def run(n_photos=100, noise=0.01, k=10, offset=0.01, degrade=None, seed=7):
    st, g_ = simulate_rectified_stack(lib, scene_s, n_photos=n_photos, noise=noise,
                                      flash_offset_m=offset, seed=seed)
    if degrade is not None:
        st = degrade(st)
    r = reconstruct(st, lib, regularization=1.0, k=k, exemplar_pixels=256)
    m, p, _ = normal_errors(r, g_)
    return m, p, r.meta["in_sample_error"]


curves = {
    "photos": ([10, 25, 50, 100], lambda v: run(n_photos=v)),
    "noise %": ([0.1, 1, 5], lambda v: run(noise=v / 100)),
    "K": ([1, 3, 10], lambda v: run(k=v)),
    "flash offset cm": ([0.5, 1, 3], lambda v: run(offset=v / 100)),
    "sRGB-8 gain": ([1, 4], lambda v: run(degrade=lambda s: degrade_srgb8(s, gain=v))),
    "misregistration px": ([0, 2], lambda v: run(degrade=lambda s: misregister(s, v))),
}
curve_res = {name: (xs, [f(x) for x in xs]) for name, (xs, f) in curves.items()}
fig, ax = plt.subplots(1, 6, figsize=(15, 2.6), sharey=True)
for a, (name, (xs, ys)) in zip(ax, curve_res.items()):
    a.plot(xs, [y[0] for y in ys], "o-", label="mean")
    a.plot(xs, [y[1] for y in ys], "s--", label="95th pct")
    a.set_xlabel(name)
ax[0].set_ylabel("normal error (deg)"); ax[0].legend()
plt.tight_layout()

# %% [markdown]
# ## 5. What the numbers say
#
# * **Normals** on the default capture (100 photos, 1 % noise, 1 cm offset, four materials,
#   relief) meet the targets (mean <= 1 deg, 95th percentile <= 3 deg); outside the dictionary
#   they degrade gracefully.
# * **Held-out photos** beat the flat-normal Lambert + global-lobe baseline with 9 photos and
#   with 100, and also when the dictionary does not contain the true materials (the table
#   below). With 9 photos the leave-one-photo-out CV (one-standard-error
#   rule) keeps few exemplars and a prior. Unregularised and without the guards, ten exemplars
#   overfit exactly as the independent implementation did (small in-sample error, large
#   held-out error); the unseen-lobe pruning removes most of that overfit (the shares it drops
#   are the lobes none of the nine photos saw), so the unregularised fit with the guards is
#   as good as the CV's choice here (0.24 vs 0.23; both below the baseline's 0.275).
# * **Novel lighting** improved with the polish, the unseen-lobe pruning and the final
#   Levenberg-Marquardt refinement (the worst image 2.4 -> 0.4 -> 0.27 here; over four
#   captures 0.12 -> 0.063, geometric mean; one of the four, seed 3, is within 3 % on all four
#   images) but stays above the 3 % target: its error sits in highlights on a
#   handful of tilted pixels, which a few tenths of a degree of normal error move off their
#   pixel (the swap test above: with the guards it is now mostly the normals; the lobes at
#   half-angles the collocated photos never saw, which the $\theta_h$-coverage map shows,
#   were the other half before). The sensitivity curve puts a number on it: even with exact
#   BRDFs the target needs normals to about 0.02 deg on these glint-dominated images.  The
#   pixels behind the worst image here are a glossy violet acrylic whose peak no photo saw
#   (smallest half-angle 3 deg): their estimated normals, 0.3-0.7 deg off, fit the training
#   photos *better* than the true ones (relative cost 0.00116 vs 0.00117), so no per-pixel
#   estimator can do better from these photos; a prior across pixels (one material, one
#   smooth surface) would be needed.
# * **Starting point**: the brightness-peak start with restarts beats the paper's flat start on
#   normals and in-sample fit.

# %%
print(f"notebook run time {time.time() - T0:.0f} s")
targets = {
    "normals mean <= 1 deg": mean_err <= 1.0,
    "normals p95 <= 3 deg": p95_err <= 3.0,
    "held-out beats baseline, 9 photos": ho9 < ho9_base,
    "held-out beats baseline, 100 photos": ho < ho_base100,
    "held-out beats baseline, out of dictionary": ho_o < ho_base100,
    "novel lighting <= 3 %": max(nov) <= 0.03,
}
for k, v in targets.items():
    print(f"{'PASS' if v else 'FAIL'}  {k}")
assert mean_err <= 1.0 and p95_err <= 3.0, (mean_err, p95_err)
assert ho9 < ho9_base and ho < ho_base100, (ho9, ho9_base, ho, ho_base100)
assert ho9_bare > ho9 and ho9_bare > ho9_raw, (ho9_bare, ho9, ho9_raw)  # what the overfit costs
assert mean_err < m_flat and p95_err < p_flat, (mean_err, m_flat, p95_err, p_flat)
# the guards cut the novel-lighting error and cost no normal accuracy (with the refinement
# the normals are the same to 0.01 deg with and without them)
assert max(nov) < max(nov_plain) and mean_err < m_plain + 0.02, (mean_err, m_plain, nov, nov_plain)
assert mean_o < 2.0 and ho_o < ho_base100, (mean_o, ho_o, ho_base100)   # out of dictionary
ph = curve_res["photos"][1]
assert ph[-1][0] < ph[0][0]                                # 100 photos beat 10
