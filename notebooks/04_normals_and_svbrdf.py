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
# Chapter 03 turned hand-held flash photos into an **aligned stack**: for every pixel $p$ of the
# sample and every photo $q$, an intensity $I_p^q$ with known camera and flash positions. This
# chapter recovers from it a normal $\mathbf n_p$ and a BRDF $\rho_p$ per pixel. It first runs
# the paper's algorithm exactly as published, on a simulated capture whose truth is known, then
# adds the package's changes to it one at a time, each with the failure it fixes and what it
# gains, and ends with what holds when the true materials are not in the dictionary and when
# only nine photos exist.
#
# **The image formation.** The flash, a point source of intensity $E_q$ next to the lens with an
# angular falloff $a_q$, lights pixel $p$ from distance $r_{pq}$:
#
# $$I_p^q = \frac{E_q\,a_q(p)}{r_{pq}^2}\;\rho_p(\theta_h,\theta_d,\phi_d)\;(\mathbf n_p\cdot
# \mathbf l_p^q),\qquad \rho_p = D\,\mathbf c_p,\ \mathbf c_p\ge 0,$$
#
# with $D$ the dictionary of measured BRDFs and $\mathbf c_p$ the pixel's **abundances**. Stacked
# over the photos, $\mathbf I_p = B(\mathbf n_p,\mathbf l_p,\mathbf v_p)\,\mathbf c_p$ with
# $B = SD$, where $S$ holds the shading and which BRDF values each photo samples. The paper
# solves, per pixel,
#
# $$\{\hat{\mathbf n}_p, \hat{\mathbf c}_p\} = \arg\min_{\mathbf c\ge0,\,\mathbf n}
#   \lVert\mathbf I_p - B(\mathbf n,\mathbf l_p,\mathbf v_p)\,\mathbf c\rVert_2^2
#   + \lambda\lVert\mathbf c\rVert_1 . \tag{4}$$

# %%
# %matplotlib inline
import dataclasses
import json
import shutil
import time
import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

from uvbrdf.apply.explore import pixel_observations
from uvbrdf.capture.simulator.ground_truth import GroundTruth
from uvbrdf.capture.simulator.scene import make_scene
from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
from uvbrdf.capture.stack import AlignedStack, crop_stack, photo_subset
from uvbrdf.common.metrics import angular_error
from uvbrdf.common.prose import say
from uvbrdf.library.core import load_library
from uvbrdf.svbrdf import ground_truth as gtm
from uvbrdf.svbrdf.ablation import ADDITIONS
from uvbrdf.svbrdf.baseline import fit_baseline
from uvbrdf.svbrdf.evaluation import brdf_relative_error, degrade_srgb8, misregister
from uvbrdf.svbrdf.ground_truth import truth_normals_at
from uvbrdf.svbrdf.options import ReconstructOptions, paper_options
from uvbrdf.svbrdf.pipeline import reconstruct
from uvbrdf.svbrdf.result import normal_key, normals_to_rgb, perturb_normals

plt.rcParams.update({"figure.dpi": 80, "font.size": 9})
T0 = time.time()
lib = load_library("synthetic", "medium", progress=False)

# %% [markdown]
# ## 1. The capture
#
# A 40 mm sample on a 96 x 96 grid with relief (bumps, a ridge and embossed lettering) and four
# materials of the synthetic library, photographed by a hand-held phone 15-40 cm away (1 %
# noise, flash 1 cm from the lens, $\cos^2$ flash falloff; `uvbrdf.capture.simulator.simulate`, as
# perfect alignment would deliver the stack). The reconstructions fit the first 100 photos; the
# last six are held out to check them (the cell prints the pixel size, the relief and the
# counts).

# %%
scene = make_scene("default", lib, size_mm=40, resolution=96, seed=1)
stack_all, gt = simulate_rectified_stack(lib, scene, n_photos=106, noise=0.01, seed=1)
HELD = np.arange(100, 106)
stack = photo_subset(stack_all, np.arange(100))
px_mm = 1e3 * stack.pixel_size
ext = (0, stack.shape[1] * px_mm, stack.shape[0] * px_mm, 0)
fig, ax = plt.subplots(1, 3, figsize=(11, 3.2))
photo = stack.intensities[0]
ax[0].imshow(np.clip(photo / np.percentile(photo, 99.5), 0, 1) ** (1 / 2.2), extent=ext)
ax[0].set_title("photo 0 of the aligned stack")
ax[1].imshow(normals_to_rgb(gt.normals), extent=ext)
ax[1].set_title("true normals, $(\\mathbf{n}+1)/2$")
im = ax[2].imshow(gt.labels, cmap="tab10", vmin=-0.5, vmax=9.5, extent=ext)
ax[2].set_title("true materials")
cb = fig.colorbar(im, ax=ax[2], fraction=0.046, ticks=range(len(gt.material_names)))
cb.ax.set_yticklabels([n.removeprefix("synth-") for n in gt.material_names], fontsize=7)
for a in ax:
    a.set_xlabel("x (mm)")
ax[0].set_ylabel("y (mm)")
fig.tight_layout()
print(f"{stack.shape[0]} x {stack.shape[1]} px of {px_mm:.2f} mm; relief "
      f"{1e3 * np.ptp(gt.height):.2f} mm from lowest to highest point; {stack_all.n_photos} "
      f"photos: {stack.n_photos} fitted + {len(HELD)} held out; materials: "
      + ", ".join(n.removeprefix("synth-") for n in gt.material_names))

# %% [markdown]
# ## 2. The paper's algorithm, as published
#
# `paper_options()` sets the published algorithm exactly (per colour channel, no priors) and
# `reconstruct` runs it; its two steps are shown one after the other.
#
# **Exemplars.** Solving Eq. (4) for all $M$ atoms at every pixel is expensive, so the paper
# first solves it once with every normal flat, sums the abundances over the pixels,
# $\mathcal C = \sum_p \hat{\mathbf c}_p \in \mathbb R^M$, and keeps the $K = 10$ atoms with the
# largest sums as the sample's **exemplars** $\hat D$. The scores $\mathcal C$ of this capture
# and the atoms kept:

# %%
t = time.time()
res_paper = reconstruct(stack, lib, paper_options())
t_paper = time.time() - t
ev = {"paper": gtm.evaluate(res_paper, gt, stack_all, HELD)}
scores = res_paper.meta["exemplar_scores"]
print(f"{t_paper:.0f} s; exemplars: "
      + ", ".join(n.removeprefix("synth-") for n in res_paper.exemplar_names))
found = [n for n in gt.material_names if n in res_paper.exemplar_names]
print(f"true materials among the exemplars: {len(found)} of {len(gt.material_names)} "
      f"({', '.join(n.removeprefix('synth-') for n in found)})")
names = list(scores)
fig, ax = plt.subplots(figsize=(7, 3.2))
colours = ["C3" if n in gt.material_names else "C0" for n in names]
ax.bar(range(len(names)), [scores[n] for n in names], color=colours)
ax.set_xticks(range(len(names)), [n.removeprefix("synth-") for n in names], rotation=70,
              ha="right", fontsize=6)
ax.axvline(9.5, color="k", ls=":", lw=1)
ax.set_xlabel("atom of the dictionary, by score")
ax.set_ylabel(r"summed abundance $\mathcal{C}$ (share)")
ax.set_title("exemplar scores (red: the true materials; left of the line: kept)", fontsize=8)
fig.tight_layout()
plt.show()

# %% [markdown]
# The paper's rule keeps only some of the true materials among its ten exemplars (printed
# above): summed raw abundances favour atoms that explain many pixels' brightness on flat
# normals, and a sharp metal, whose highlight flat normals put in the wrong photos, scores low.
#
# **Normals.** Then, without the $\ell_1$ term,
#
# $$\{\hat{\mathbf n}_p, \hat{\mathbf c}_p\} = \arg\min_{\mathbf c\ge0,\,\mathbf n}
#   \lVert\mathbf I_p - \hat B(\mathbf n,\mathbf l_p,\mathbf v_p)\,\mathbf c\rVert_2^2 .
#   \tag{5}$$
#
# From the flat normal, iteration $j$ scans a grid of candidate normals around the
# current one, $|\tilde\theta - \theta_p^{(j-1)}| \le T_\theta$,
# $|\tilde\phi - \phi_p^{(j-1)}| \le T_\phi$, coarse to fine ($T_\theta$ from 5 to 0.1 deg,
# $T_\phi$ from 50 to 1 deg), scores each with the abundances of the previous iteration held
# fixed,
#
# $$\hat{\mathbf n}_p^{(j)} = \arg\min_{\mathbf n\in\mathcal N^{(j)}}\lVert\mathbf I_p -
#   \hat B(\mathbf n,\mathbf l_p,\mathbf v_p)\,\mathbf c_p^{(j-1)}\rVert_2^2 , \tag{6}$$
#
# and then updates the abundances by non-negative least squares at the new normal,
# $\hat{\mathbf c}_p^{(j)} = \arg\min_{\mathbf c\ge0}\lVert\mathbf I_p - \hat B(\hat{\mathbf
# n}_p^{(j)})\,\mathbf c\rVert^2$ (Eq. 7). The normals it ends with, their error against the
# truth and the six held-out photos:

# %%
print(f"normals {ev['paper']['normals_mean']:.2f} / {ev['paper']['normals_p95']:.2f} deg "
      f"(mean / 95th percentile); held-out photos {ev['paper']['heldout']:.3f}; "
      f"in-sample {ev['paper']['in_sample']:.3f}")
fig, ax = plt.subplots(1, 2, figsize=(7.5, 3.2), gridspec_kw={"width_ratios": [1, 1.15]})
ax[0].imshow(normals_to_rgb(res_paper.normals), extent=ext)
ax[0].set_title("normals, the paper's algorithm")
err_paper = gtm.normal_errors(res_paper, gt)
im = ax[1].imshow(err_paper, vmin=0, vmax=10, cmap="magma", extent=ext)
ax[1].set_title("normal error")
fig.colorbar(im, ax=ax[1], fraction=0.046, label="angular error (deg)")
for a in ax:
    a.set_xlabel("x (mm)")
ax[0].set_ylabel("y (mm)")
fig.tight_layout()
plt.show()

# %% [markdown]
# The normals are right on the flat and gently sloped parts and wrong where the relief is steep
# or the material glossy; the rest of the chapter looks at why, and at what fixes it.
#
# ## 3. Where the published algorithm fails, and what fixes it
#
# Each change below is switched on alone on top of the paper's algorithm
# (`paper_options(**change)`) and scored the same way: normal error against the truth, the six
# held-out photos, and re-renderings under four lights 10-15 cm from a camera 30 cm above the
# sample that the capture never used (worst of the four images, relative RMSE of the linear
# images and after the tone curve). The six single-change reconstructions of this capture are
# the first capture of `benchmarks/ablation.py` (`uvbrdf.svbrdf.ablation.run_configuration`,
# the same photos, options and scores), read here from its results file: after each change's
# explanation a cell gives its scores beside the paper's algorithm's in the same benchmark run,
# and how many of the scores of Sec. 6.1 (four captures, in and out of the dictionary) it
# leaves worse than the paper's. The defaults' row is computed live in Sec. 3.7, and Sec. 6.1
# checks that the live rows agree with the file. To recompute a row:
# `run_configuration(ablation_capture(lib), lib, paper_options(**ADDITIONS[name]))`.

# %%
abl = json.loads(Path("../benchmarks/results/ablation.json").read_text())
caps = abl["captures"]
this_capture = caps["default seed 1"]["rows"]
for name in ADDITIONS:                     # each change alone (benchmarks/ablation.py)
    ev[name] = this_capture[name]["in"]
COLS = {"normals_mean": "normals, mean (deg)", "normals_p95": "normals, p95 (deg)",
        "heldout": "held-out photos", "novel_tonemapped_max": "novel light, tone-mapped"}
worse = {name: sum(caps[c]["rows"][name][d][k] > caps[c]["rows"]["paper"][d][k]
                   for c in caps for d in ("in", "out") for k in COLS) for name in ADDITIONS}
SCORES = {"normals_mean": "mean normal error", "normals_p95": "95th percentile",
          "heldout": "held-out photos", "novel_linear_max": "worst novel light",
          "novel_tonemapped_max": "tone-mapped"}


def alone(name):
    """Render one change's scores on this capture beside the paper's algorithm's (same run)."""
    e, p = this_capture[name]["in"], this_capture["paper"]["in"]
    lower = [SCORES[k] for k in SCORES if e[k] < p[k]]
    higher = [SCORES[k] for k in SCORES if e[k] > p[k]]
    say(f"""
        **{name}, alone** (this capture; in brackets the paper's algorithm in the same run):
        normals {e['normals_mean']:.2f} / {e['normals_p95']:.2f} deg, mean / 95th percentile
        ({p['normals_mean']:.2f} / {p['normals_p95']:.2f}); held-out photos
        {e['heldout']:.3f} ({p['heldout']:.3f}); worst novel light {e['novel_linear_max']:.3f}
        ({p['novel_linear_max']:.3f}), tone-mapped {e['novel_tonemapped_max']:.3f}
        ({p['novel_tonemapped_max']:.3f}). Lower than the paper's: {', '.join(lower) or 'none'};
        higher: {', '.join(higher) or 'none'}. Over the four captures in and out of the
        dictionary it is worse than the paper's on {worse[name]} of
        {2 * len(caps) * len(COLS)} scores.
        """)


print(f"read {len(ADDITIONS)} single-change rows of {len(caps)} captures from "
      "benchmarks/results/ablation.json")

# %% [markdown]
# ### 3.1 Where the search starts
#
# *Failure.* From the flat normal a pixel tilted by more than the first threshold (5 deg) must
# walk there through candidates whose cost, scored with the flat normal's abundances, is
# explained just as well by the wrong exemplars; on the relief's flanks the search stops in such
# a local minimum (the bright tails of the error map above).
#
# *Fix.* With the light at the lens, a pixel is brightest in the photo whose half vector is its
# normal, for any BRDF whose slice falls off from its peak. The search starts from a radially
# symmetric quadratic fit of $\log I$ over the half vector's projection
# (`uvbrdf.svbrdf.search.peak_normals`) and restarts badly fitted pixels from the half vectors of
# their brightest photos.

# %%
alone("peak start + restarts")

# %% [markdown]
# ### 3.2 Scoring a candidate with its own scale
#
# *Failure.* Eq. (6) scores candidates with the previous iteration's abundances. Moving the
# normal changes every pixel's shading, and a candidate that is right but needs more or less of
# the same BRDF scores worse than the current normal, so the search stalls early.
#
# *Fix.* Each candidate's abundances are rescaled by the 1-D non-negative least squares along
# $\mathbf c_p^{(j-1)}$ before it is scored: the shape of the BRDF stays fixed, its magnitude
# follows the normal (`refit="scale"`, no more expensive than Eq. 6).

# %%
alone("scale refit of candidates")

# %% [markdown]
# ### 3.3 One abundance vector times an RGB gain
#
# *Failure.* Abundances per colour channel let one channel borrow a lobe the others lack: a
# red-only highlight at half-angles the pixel never saw costs nothing in the fit and shows up in
# photos that see it.
#
# *Fix.* $c_{pkc} = a_{pk}\,g_{pc}$: every lobe has the same shape in all channels and the gain
# carries the pixel's colour ($K + 2$ unknowns per pixel instead of $3K$).

# %%
alone("RGB-gain abundances")

# %% [markdown]
# ### 3.4 Exemplars chosen again at the estimated normals
#
# *Failure.* The flat-normal fit of the exemplar step misreads tilted glossy pixels: their
# highlight appears in the wrong photos, and atoms that happen to be bright there win.
#
# *Fix.* After the first search, the exemplars are selected again with the estimated normals
# (atoms normalised by their energy, so that a dark atom is not preferred for needing a large
# abundance) and the pixels whose fit the new set changes continue the search.

# %%
alone("exemplar reselection")

# %% [markdown]
# ### 3.5 Lobes the pixel never saw
#
# *Failure.* A pixel that never saw its peak (no photo with $\theta_h$ near 0) can take a small
# share of a sharp exemplar: it costs almost nothing at the half-angles observed and lights up
# under a new light.
#
# *Fix.* Two guards after the search: the last level again with each candidate's abundances
# refitted by NNLS (variable projection) for the pixels that mix such an exemplar (*polish*),
# and an exemplar whose slice rises more than tenfold between the smallest observed $\theta_h$
# and 0 is dropped from the pixel when the residual grows by less than 50 % without it
# (*unseen-lobe pruning*).

# %%
alone("polish + unseen-lobe pruning")

# %% [markdown]
# ### 3.6 Below the grid: Levenberg-Marquardt on each normal
#
# *Failure.* A sharp lobe seen only on its flank makes the cost a narrow, curved valley in the
# normal: every candidate of the $3\times3$ grid goes uphill even where the valley falls towards
# the truth. The cleanest view of it is a capture without noise, the true materials as the whole
# dictionary and the true heights in the stack, where the only error left is the search's (the
# same sample on a 32 x 32 grid, to keep it quick):

# %%
true_lib = lib.subset(list(gt.material_names))
scene32 = make_scene("default", lib, size_mm=40, resolution=32, seed=1)   # the same sample, coarser
stack0_all, gt0 = simulate_rectified_stack(lib, scene32, n_photos=100, noise=0.0, seed=1)
wp0 = stack0_all.world_points.copy()
wp0[..., 2] = gt0.height                 # the true heights: only the search is left to blame
stack0 = dataclasses.replace(stack0_all, world_points=wp0)
sharp = gt0.labels == gt0.material_names.index("synth-copper-sharp")
e0 = {}
for name, iters in (("grid search only", 0), ("with refinement", 20)):
    r0 = reconstruct(stack0, true_lib, cv_crop=16, refine_iterations=iters)
    e0[name] = np.degrees(angular_error(r0.normals, gt0.normals))
    print(f"{name:17s}: normals {e0[name].mean():.3f} / {np.percentile(e0[name], 95):.3f} deg, "
          f"sharp copper {e0[name][sharp].mean():.3f} deg")
gain_sharp = e0["grid search only"][sharp].mean() / e0["with refinement"][sharp].mean()
print(f"the refinement takes the sharp copper's normals {gain_sharp:.1f} times closer")
sched = {"paper": paper_options().schedule, "defaults": ReconstructOptions().schedule}
print("last levels of the search (T_theta / T_phi, deg): " + "; ".join(
    f"{k} " + ", ".join(f"{np.degrees(lv.t_theta):.2g} / {np.degrees(lv.t_phi):.2g}"
                        for lv in v[-2:]) for k, v in sched.items()))

# %% [markdown]
# *Fix.* After the grid search the normal is refined by Levenberg-Marquardt steps on its two
# tangent-plane coordinates, with the abundances refitted by NNLS for every normal tried
# (variable projection; `uvbrdf.svbrdf.kernel.refine_at`). Without noise it takes the sharp
# copper's normals closer by the factor printed above; with noise it can only reach what the
# photos determine. Since the refinement goes below any grid, the default
# schedule stops one level short of the paper's (the last two levels of each are printed
# above). On the noisy capture of this chapter:

# %%
alone("Levenberg-Marquardt refinement")

# %% [markdown]
# ### 3.7 All together
#
# The package's defaults combine every change above, and with few photos add priors chosen by
# cross-validation (Sec. 6). Each change alone helps little or even hurts on some measure (the
# results after each change above, collected in the table below): the restarts need the refit
# to climb, the pruning needs a search that got the normal nearly right, the refinement needs
# a good starting point. Together:

# %%
t = time.time()
res = reconstruct(stack, lib)              # the package's defaults: everything together
t_default = time.time() - t
ev["all (the defaults)"] = gtm.evaluate(res, gt, stack_all, HELD, library=lib)


def row(name):
    e = ev[name]
    return (f"{name:32s} {e['normals_mean']:5.2f} / {e['normals_p95']:5.2f}   "
            f"{e['heldout']:6.3f}   {max(e['novel_linear']):6.3f}   "
            f"{max(e['novel_tonemapped']):6.3f}")


print(f"{'':32s} normals (deg)   held-out  novel     novel, tone-mapped")
for name in ev:
    print(row(name))
labels = list(ev)
fig, ax = plt.subplots(1, 3, figsize=(13, 3.4), sharey=True)
y = np.arange(len(labels))
for a, key, lab_ in ((ax[0], "normals_mean", "mean normal error (deg)"),
                     (ax[1], "heldout", "held-out photos, relative RMSE"),
                     (ax[2], "novel_tonemapped", "worst novel light, tone-mapped RMSE")):
    vals = [max(ev[n][key]) if isinstance(ev[n][key], list) else ev[n][key] for n in labels]
    a.barh(y, vals, color=["0.6"] + ["C0"] * (len(labels) - 2) + ["C3"])
    a.set_xlabel(lab_)
    a.set_xscale("log")
ax[0].set_yticks(y, labels, fontsize=8)
ax[0].invert_yaxis()
fig.tight_layout()
plt.show()
e_all = ev["all (the defaults)"]
print(f"defaults: {t_default:.0f} s, normals {e_all['normals_mean']:.2f} / "
      f"{e_all['normals_p95']:.2f} deg, held-out {e_all['heldout']:.3f}; the paper's: "
      f"{t_paper:.0f} s, {ev['paper']['normals_mean']:.2f} / {ev['paper']['normals_p95']:.2f} deg, "
      f"held-out {ev['paper']['heldout']:.3f}")

# %% [markdown]
# The truth, the paper's algorithm and the defaults side by side: normals in the false colour of
# the paper's Fig. 5b (the key on the right: the colour of each normal direction seen from
# above) and their angular error against the truth, on one colour scale:

# %%
err_def = gtm.normal_errors(res, gt)
vmax_err = float(np.ceil(np.percentile(err_paper, 99)))
fig = plt.figure(figsize=(13, 7.6), layout="constrained")
gs = fig.add_gridspec(2, 4, width_ratios=[1, 1, 1, 0.55])
for j, (title, n_map) in enumerate((("truth", gt.normals), ("the paper's algorithm",
                                                            res_paper.normals),
                                    ("the defaults", res.normals))):
    a = fig.add_subplot(gs[0, j])
    a.imshow(normals_to_rgb(n_map), extent=ext, interpolation="nearest")
    a.set_title(f"normals: {title}", fontsize=9)
    a.set_xlabel("x (mm)")
    a.set_ylabel("y (mm)")
a = fig.add_subplot(gs[0, 3])
a.imshow(normal_key(), extent=[-1, 1, -1, 1])
a.set_title("colour key", fontsize=9)
a.set_xlabel("normal, x component")
a.set_ylabel("normal, y component")
a = fig.add_subplot(gs[1, 0])
a.imshow(gt.labels, cmap="tab10", vmin=-0.5, vmax=9.5, extent=ext, interpolation="nearest")
a.set_title("true materials (as in Sec. 1)", fontsize=9)
a.set_xlabel("x (mm)")
for j, (title, e_map) in enumerate((("the paper's algorithm", err_paper),
                                    ("the defaults", err_def)), start=1):
    a = fig.add_subplot(gs[1, j])
    im = a.imshow(e_map, vmin=0, vmax=vmax_err, cmap="magma", extent=ext,
                  interpolation="nearest")
    a.set_title(f"normal error: {title}\nmean {e_map.mean():.2f}, 95th percentile "
                f"{np.percentile(e_map, 95):.2f} deg", fontsize=9)
    a.set_xlabel("x (mm)")
fig.colorbar(im, ax=fig.axes[-2:], fraction=0.05, label="angular error (deg), one scale")
plt.show()
for title, e_map in (("paper", err_paper), ("defaults", err_def)):
    print(f"normal error, {title:8s}: mean {e_map.mean():.2f}, median {np.median(e_map):.2f}, "
          f"95th percentile {np.percentile(e_map, 95):.2f}, max {e_map.max():.1f} deg; above "
          f"{vmax_err:.0f} deg (the top of the scale): {np.mean(e_map > vmax_err):.1%} of pixels")

# %% [markdown]
# ## 4. What the result looks like
#
# Normals, their error, the abundance maps of the first exemplars, the $\theta_h$ coverage
# (the smallest $\theta_h$ each pixel saw: where it is large the BRDF's peak was never observed
# and is extrapolated from the dictionary) and the normal uncertainty $\sigma_n$ (Laplace
# approximation from the curvature of the data cost):

# %%
err = gtm.normal_errors(res, gt)
k_show = min(4, res.n_exemplars)
fig, ax = plt.subplots(2, 4, figsize=(12, 5.8))
ax = ax.ravel()
ax[0].imshow(normals_to_rgb(res.normals), extent=ext)
ax[0].set_title("estimated normals")
im = ax[1].imshow(err, vmin=0, vmax=3, cmap="magma", extent=ext)
ax[1].set_title("normal error")
fig.colorbar(im, ax=ax[1], fraction=0.046, label="deg")
for k in range(k_show):
    im = ax[2 + k].imshow(res.abundances[..., k, :].mean(-1), cmap="viridis", extent=ext)
    ax[2 + k].set_title(f"abundance: {res.exemplar_names[k].removeprefix('synth-')}", fontsize=8)
    fig.colorbar(im, ax=ax[2 + k], fraction=0.046, label="abundance (mean of R, G, B)")
im = ax[6].imshow(np.degrees(res.theta_h_min()), cmap="cividis", extent=ext)
ax[6].set_title(r"smallest $\theta_h$ seen")
fig.colorbar(im, ax=ax[6], fraction=0.046, label="deg")
im = ax[7].imshow(np.degrees(res.normal_uncertainty), vmax=1, cmap="magma", extent=ext)
ax[7].set_title(r"normal uncertainty $\sigma_n$")
fig.colorbar(im, ax=ax[7], fraction=0.046, label="deg")
for a in ax:
    a.set_xticks([]), a.set_yticks([])
fig.tight_layout()

# %% [markdown]
# ### 4.1 The speckled abundances
#
# Two of the abundance maps above are speckled over one material's region, pixel by pixel,
# while the normals there are smooth. The cell below finds that region (the true material whose
# pure pixels split most between two exemplars) and compares the two exemplars' univariate
# slices, which is all the photos sample, with and without the specular peak at small
# $\theta_h$, against what each pixel saw (its smallest $\theta_h$, the map of Sec. 4):

# %%
ab = res.abundances.mean(-1)                                   # (H, W, K), mean of R, G, B
split = {}
for lab, mat in enumerate(gt.material_names):
    px = gt.abundances[..., lab] > 0.99
    k1, k2 = np.argsort(ab[px].mean(0))[::-1][:2]
    pair = ab[px][:, [k1, k2]]
    share = pair[:, 0] / np.maximum(pair.sum(1), 1e-12)
    split[mat] = (float(share.std()), int(k1), int(k2), px)
sp_mat = max(split, key=lambda m: split[m][0])
sp_std, k1, k2, sp_px = split[sp_mat]
n1, n2 = (res.exemplar_names[k].removeprefix("synth-") for k in (k1, k2))
T1, T2 = (res.exemplar_table[k].astype(np.float64) for k in (k1, k2))
uni = res.grid.univariate_indices()
th_u = np.degrees(res.grid.theta_h_nodes())
cov_bins = np.flatnonzero(res.coverage[sp_px].sum(0) > 0)     # theta_h bins the photos saw
th_top = np.degrees(res.coverage_edges)[cov_bins[-1] + 1]
g1 = T1[uni, 1]
th_peak = float(th_u[np.argmax(g1 < 2 * np.interp(30.0, th_u, g1))])  # sharp lobe's half-width


def rel_diff(a, b):
    """Largest over R, G, B of the relative L2 difference of a from b after the best scale of b
    per channel (the freedom the pixel's RGB gain gives)."""
    return max(float(np.linalg.norm(a[:, c] - (a[:, c] @ b[:, c]) / (b[:, c] @ b[:, c])
                                    * b[:, c]) / np.linalg.norm(a[:, c])) for c in range(3))


with_peak = th_u <= th_top
off_peak = (th_u >= th_peak) & with_peak
d_peak = rel_diff(T1[uni][with_peak], T2[uni][with_peak])
d_off = rel_diff(T1[uni][off_peak], T2[uni][off_peak])
th_min = np.degrees(res.theta_h_min())
missed = sp_px & (th_min >= th_peak)
share_map = ab[..., k1] / np.maximum(ab[..., k1] + ab[..., k2], 1e-12)
fig, ax = plt.subplots(1, 3, figsize=(12, 3.0), gridspec_kw={"width_ratios": [1, 1, 1.3]})
im = ax[0].imshow(share_map, cmap="coolwarm", vmin=0, vmax=1, extent=ext,
                  interpolation="nearest")
ax[0].set_title(f"share of {n1} in {n1} + {n2}", fontsize=8)
fig.colorbar(im, ax=ax[0], fraction=0.046, label="share (0-1)")
im = ax[1].imshow(np.where(gt.abundances[..., gt.material_names.index(sp_mat)] > 0.99,
                           th_min >= th_peak, np.nan), cmap="cividis", vmin=0, vmax=1,
                  extent=ext, interpolation="nearest")
ax[1].set_title(f"pixels that never saw the peak\n(smallest theta_h >= {th_peak:.1f} deg)",
                fontsize=8)
fig.colorbar(im, ax=ax[1], fraction=0.046, ticks=[0, 1], label="1: peak missed")
for a in ax[:2]:
    a.set_xlabel("x (mm)")
scale = (T1[uni][off_peak, 1] @ T2[uni][off_peak, 1]) / (T2[uni][off_peak, 1] ** 2).sum()
ax[2].semilogy(th_u, g1, "C0", label=n1)
ax[2].semilogy(th_u, T2[uni, 1] * scale, "C1--", label=f"{n2} x {scale:.2g}")
ax[2].axvspan(0, th_peak, color="0.92", label=f"the peak (theta_h < {th_peak:.1f} deg)")
ax[2].set_xlim(0, th_top)
ax[2].set_xlabel(r"$\theta_h$ (deg), $\theta_d = 0$, up to the largest seen")
ax[2].set_ylabel(r"green $\rho$ (1/sr)")
ax[2].set_title("the two exemplars' univariate slices", fontsize=8)
ax[2].legend(fontsize=7)
fig.tight_layout()
plt.show()
say(f"""
    The speckled region is the true {sp_mat.removeprefix('synth-')}, whose pure pixels split
    between the exemplars {n1} and {n2} (standard deviation of {n1}'s share {sp_std:.2f}). Their
    univariate slices differ by {d_peak:.0%} (relative L2 after the best scale per colour
    channel, worst channel) when the specular peak below {th_peak:.1f} deg is included, and by
    {d_off:.0%} without it: away from the peak both are nearly flat in $\\theta_h$.
    {missed.sum() / sp_px.sum():.0%} of the region's pixels never saw the peak (their smallest
    $\\theta_h$ is larger), and for those the photos cannot tell one exemplar from a scaled
    other: the split is decided by the noise, and the abundance maps speckle while the fitted
    slices, the normals and the collocated re-renderings stay smooth. What differs is what the
    photos did not see, the peak and the behaviour away from the slice, so the per-pixel BRDF
    inherits the split (its whole-table error is printed per material in Sec. 6).
    """)

# %% [markdown]
# $\sigma_n$ holds the abundances fixed, so it is optimistic: it *ranks* the pixels (where it
# is large the error tends to be large) but does not calibrate them:

# %%
from scipy.stats import spearmanr  # noqa: E402

z = err / np.degrees(res.normal_uncertainty)
rank_corr = spearmanr(err.ravel(), res.normal_uncertainty.ravel())[0]
print(f"normal error / sigma_n: median {np.median(z):.1f}, 90th percentile "
      f"{np.percentile(z, 90):.1f}; rank correlation of error and sigma_n {rank_corr:.2f}")

# %% [markdown]
# Per-pixel BRDFs: the measured intensities divided by the shading
# ($E_q a_q/r^2\,\mathbf n\cdot\mathbf l$ at the estimated normal) against $\theta_h$, and the
# fitted univariate slice $\hat D\hat{\mathbf c}_p$ (`uvbrdf.apply.explore.pixel_observations`),
# at a pure pixel of each material:

# %%
fig, ax = plt.subplots(1, 4, figsize=(12, 2.8))
for a, lab in zip(ax, range(4), strict=True):
    pure = np.argwhere(gt.abundances[..., lab] > 0.99)
    obs = pixel_observations(stack, res, *pure[len(pure) // 2])
    ok = obs["valid"]
    for c, col in enumerate("rgb"):
        a.semilogy(np.degrees(obs["theta_h"][ok]), obs["rho"][ok, c], ".", color=col, ms=3)
        a.semilogy(np.degrees(obs["fit_theta_h"]), obs["fit_rho"][:, c], "-", color=col, lw=1)
    a.set_title(gt.material_names[lab].removeprefix("synth-"), fontsize=8)
    a.set_xlabel(r"$\theta_h$ (deg)")
ax[0].set_ylabel(r"$\rho$ (1/sr)")
fig.tight_layout()

# %% [markdown]
# ## 5. Novel lighting: what the error measures
#
# Under a light away from the camera a flat sample shows no highlight in the 40 mm window, so
# these images' energy sits in the glints of a few tilted pixels. The linear relative RMSE then
# measures where a handful of highlights fall: a normal a fraction of a degree off moves a sharp
# highlight off its pixel. Two references make the number readable:
#
# * the **oracle floor**: the true BRDFs rendered at the true normals, each tilted by the
#   estimate's own error at that pixel in a random direction
#   (`uvbrdf.svbrdf.ground_truth.oracle_floor`), which no BRDF estimate can beat at this normal
#   accuracy;
# * the **tone-mapped error**, after the exposure and sRGB curve a viewer sees, which weighs a
#   moved glint by the few pixels it covers.

# %%
floor_lin, floor_tm = e_all["floor_linear"], e_all["floor_tonemapped"]
print("novel image:              " + "  ".join(f"{i:6d}" for i in range(len(floor_lin))))
print("linear RMSE, estimate:    " + "  ".join(f"{v:6.3f}" for v in e_all["novel_linear"]))
print("linear RMSE, oracle floor:" + "  ".join(f"{v:6.3f}" for v in floor_lin))
print("tone-mapped, estimate:    " + "  ".join(f"{v:6.3f}" for v in e_all["novel_tonemapped"]))
print("tone-mapped, oracle floor:" + "  ".join(f"{v:6.3f}" for v in floor_tm))
ratio_lin = np.array(e_all["novel_linear"]) / np.array(floor_lin)
print(f"estimate / floor, linear: {np.round(ratio_lin, 2)}")

# %%
i = int(np.argmax(e_all["novel_linear"]))
img_r = res.render(gt.novel_camera_positions[i], gt.novel_light_positions[i],
                   gt.novel_light_intensities[i])
top = np.percentile(gt.novel_images[i], 99.5)
fig, ax = plt.subplots(1, 3, figsize=(11, 3.2))
ax[0].imshow(np.clip(gt.novel_images[i] / top, 0, 1) ** (1 / 2.2), extent=ext)
ax[0].set_title(f"novel light {i}: truth")
ax[1].imshow(np.clip(img_r / top, 0, 1) ** (1 / 2.2), extent=ext)
ax[1].set_title("re-rendered reconstruction")
im = ax[2].imshow(np.abs(img_r - gt.novel_images[i]).sum(-1) / top, vmax=1, extent=ext)
ax[2].set_title("|difference|")
fig.colorbar(im, ax=ax[2], fraction=0.046, label="fraction of the 99.5th-percentile intensity")
for a in ax:
    a.set_xlabel("x (mm)")
fig.tight_layout()

# %% [markdown]
# How accurate would the normals have to be for a few per cent of linear error? The true BRDFs
# at the true normals, all tilted by the same angle $\delta$ (five draws each):

# %%
oracle = gtm.oracle_reconstruction(res, gt, lib)
deltas = [0.0, 0.02, 0.05, 0.1, 0.2, 0.5]
sens = np.array([np.mean([gtm.novel_light_errors(dataclasses.replace(
    oracle, normals=perturb_normals(gt.normals, np.radians(d), seed=s)), gt)["linear"]
    for s in range(5)], axis=0) for d in deltas])
fig, ax = plt.subplots(figsize=(5.5, 3.2))
for j in range(sens.shape[1]):
    ax.plot(deltas[1:], sens[1:, j], "o-", label=f"novel image {j}")
ax.axvline(err.mean(), color="gray", ls=":", lw=1, label="the estimate's mean error")
ax.set_xscale("log")
ax.set_xlabel(r"normal error $\delta$ (deg), true BRDFs")
ax.set_ylabel("linear relative RMSE")
ax.legend(fontsize=7)
fig.tight_layout()
print("true BRDFs, normals tilted by delta: worst novel image "
      + ", ".join(f"{d} deg {v:.3f}" for d, v in zip(deltas, sens.max(axis=1), strict=True)))

# %% [markdown]
# At the estimate's normal accuracy the true BRDFs themselves miss by about as much as the
# reconstruction (the oracle floor), so what is left of the linear error is the normals, not
# the BRDFs; after the tone curve the re-renderings are close to the truth.
#
# ## 6. Outside the dictionary
#
# The method's real use is on materials its dictionary does not contain. Leave the four true
# materials out and reconstruct the same photos again, with the paper's algorithm and with the
# defaults:

# %%
lib_out = lib.without(list(gt.material_names))
res_out_paper = reconstruct(stack, lib_out, paper_options())
res_out = reconstruct(stack, lib_out)
ev_out = {"paper": gtm.evaluate(res_out_paper, gt, stack_all, HELD),
          "all (the defaults)": gtm.evaluate(res_out, gt, stack_all, HELD)}
true_rows = [lib.names.index(n) for n in gt.material_names]
brdf_err = {}
for name, r in (("in", res), ("out", res_out)):
    for lab, mat in enumerate(gt.material_names):
        px = np.argwhere(gt.abundances[..., lab] > 0.99)[::40][:4]
        brdf_err[(name, mat)] = float(np.median(brdf_relative_error(r, lib.table[true_rows],
                                                                    gt.abundances, px)))
print(f"{'':24s} normals (deg)   held-out  novel     novel, tone-mapped")
for name in ev_out:
    e = ev_out[name]
    print(f"{name:24s} {e['normals_mean']:5.2f} / {e['normals_p95']:5.2f}   {e['heldout']:6.3f}"
          f"   {max(e['novel_linear']):6.3f}   {max(e['novel_tonemapped']):6.3f}")
print("exemplars:", ", ".join(n.removeprefix("synth-") for n in res_out.exemplar_names[:6]), "...")
print("per-pixel BRDF relative error (whole 3-D table), in / out of the dictionary: "
      + ", ".join(f"{m.removeprefix('synth-')} {brdf_err[('in', m)]:.3f} / "
                  f"{brdf_err[('out', m)]:.3f}" for m in gt.material_names))

# %% [markdown]
# What fails, and why: the exemplars reproduce each material's univariate slice, which is all
# the photos show, but not its behaviour away from it. The worst material's recovered BRDF
# against the truth on the slice ($\theta_d = 0$, what the photos sampled) and at larger
# difference angles (what a light away from the camera sees):

# %%
worst = max(gt.material_names, key=lambda m: brdf_err[("out", m)])
lab_w = gt.material_names.index(worst)
pure_w = np.argwhere(gt.abundances[..., lab_w] > 0.99)
rw, cw = pure_w[len(pure_w) // 2]
est, true = res_out.brdf_at(rw, cw), lib.brdf(worst)
thh = np.radians(np.linspace(0, 60, 121))
fig, ax = plt.subplots(1, 3, figsize=(12, 3.0), sharey=True)
for a, td in zip(ax, (0.0, 40.0, 70.0), strict=True):
    for b, style, lab_ in ((true, "-", "truth"), (est, "--", "out-of-dictionary estimate")):
        v = b.eval_angles(thh, np.radians(td), np.pi / 2, "trilinear")
        a.semilogy(np.degrees(thh), v[:, 1], style, color="C2", label=f"{lab_} (green)")
    a.set_title(rf"{worst.removeprefix('synth-')}, $\theta_d$ = {td:.0f} deg", fontsize=8)
    a.set_xlabel(r"$\theta_h$ (deg)")
ax[0].set_ylabel(r"$\rho$ (1/sr)")
ax[0].legend(fontsize=7)
fig.tight_layout()

# %%
from uvbrdf.capture.image_formation import difference_angle  # noqa: E402

td_flash = np.degrees(difference_angle(stack.world_points, stack_all.camera_positions,
                                       stack_all.light_positions))
td_novel = np.degrees(difference_angle(stack.world_points, gt.novel_camera_positions,
                                       gt.novel_light_positions))
say(f"""
    On the slice the estimate follows the truth; at larger $\\theta_d$ the mixture of other
    materials' BRDFs drifts away from it (its Fresnel rise and lobe shape are those of the
    exemplars). The novel lights see the sample at $\\theta_d$ from {td_novel.min():.1f} to
    {td_novel.max():.1f} deg, the flash photos at most at {td_flash.max():.2f} deg: the novel
    lights see the drift and the collocated photos cannot. What holds: the normals stay within a
    few degrees, and the held-out photos (collocated, like the training ones) stay close and
    beat the flat-normal baseline (Sec. 7).
    """)
#
# ### 6.1 Four captures, in and out of the dictionary
#
# One capture can flatter or wrong a method. `benchmarks/ablation.py` runs every row of the
# table of Sec. 3 on four simulated captures (this chapter's, a second draw of the same sample,
# an embossed and a bumpy sample, with two to four materials of the library each
# (`abl["captures"][name]["materials"]`)), once with the full
# dictionary and once with the capture's true materials left out
# (`uvbrdf.svbrdf.ablation.run_configuration`, the same scores as above). Means over the four
# captures, in / out of the dictionary:

# %%
def beats_paper(cap, row="all (the defaults)"):
    """Whether ``row`` is below the paper's algorithm on every score, in and out."""
    r = caps[cap]["rows"]
    return all(r[row][d][c] < r["paper"][d][c] for d in ("in", "out") for c in COLS)


table = ["| row | " + " | ".join(f"{v}, in / out" for v in COLS.values()) + " |",
         "|---|" + "---|" * len(COLS)]
for name in abl["rows"]:
    sm = abl["summary"][name]
    table.append(f"| {name} | " + " | ".join(f"{sm['in'][c]['mean']:.3f} / "
                                             f"{sm['out'][c]['mean']:.3f}" for c in COLS) + " |")
display(Markdown("\n".join(table)))
wins = sum(beats_paper(c) for c in caps)
print(f"scores (of {len(caps)} captures x 2 dictionaries x {len(COLS)}) on which a change alone "
      "is worse than the paper's algorithm: "
      + ", ".join(f"{name} {n}" for name, n in worse.items()))
print(f"\ncaptures: {', '.join(caps)} ({abl['capture_settings']['resolution']} px, "
      f"{abl['capture_settings']['n_photos']} photos + {abl['capture_settings']['n_heldout']} "
      f"held out); the defaults beat the paper's algorithm on every score, in and out of the "
      f"dictionary, on {wins} of {len(caps)} captures")

fig, ax = plt.subplots(1, 2, figsize=(11, 3.2))
xc = np.arange(len(caps))
for a, key, lab_ in ((ax[0], "normals_mean", "mean normal error (deg)"),
                     (ax[1], "heldout", "held-out photos, relative RMSE")):
    for k, (row_, d, col, hatch) in enumerate((("paper", "in", "0.6", ""),
                                               ("paper", "out", "0.6", "//"),
                                               ("all (the defaults)", "in", "C3", ""),
                                               ("all (the defaults)", "out", "C3", "//"))):
        a.bar(xc + 0.2 * (k - 1.5), [caps[c]["rows"][row_][d][key] for c in caps], 0.2,
              color=col, hatch=hatch, edgecolor="k", lw=0.4,
              label=f"{'paper' if row_ == 'paper' else 'defaults'}, {d} of the dictionary")
    a.set_xticks(xc, list(caps), fontsize=8)
    a.set_xlabel("simulated capture")
    a.set_ylabel(lab_)
ax[0].legend(fontsize=7)
fig.tight_layout()

# %%
D = "all (the defaults)"
for d in ("in", "out"):
    for c in COLS:
        best_single = min(abl["summary"][r][d][c]["mean"] for r in ADDITIONS)
        assert abl["summary"][D][d][c]["mean"] < abl["summary"]["paper"][d][c]["mean"], (d, c)
        assert abl["summary"][D][d][c]["mean"] < best_single, (d, c)     # more than any one change
        assert abl["summary"][D][d][c]["n"] == len(caps) == 4
assert wins == len(caps), [c for c in caps if not beats_paper(c)]
assert sum(n > 0 for n in worse.values()) >= len(ADDITIONS) - 1, worse
# the benchmark's first capture is this chapter's: its scores are the ones computed above
for c in ("normals_mean", "normals_p95", "heldout"):
    for row_, d, live in ((D, "in", ev), ("paper", "in", ev), (D, "out", ev_out),
                          ("paper", "out", ev_out)):
        assert np.isclose(this_capture[row_][d][c], live[row_][c], rtol=0.05), (row_, d, c)

# %% [markdown]
# Where the paper's in and out bars are equal (the embossed sample) its exemplar rule had kept
# none of the true materials, so leaving them out of the dictionary changed nothing. Most
# changes alone leave some score of some capture worse than the paper's (the counts printed
# above; the exemplar reselection alone even breaks the normals' tail), and the one that never
# does, the refinement, leaves most of the paper's error alone; together they are below the
# paper's algorithm on every score of every capture, in and out of the dictionary, and below
# the best single change on every mean. Out of the dictionary the gap narrows for the novel
# lights, which see the exemplars away from the slice (above).
#
# ## 7. Few photos
#
# With 9 photos the per-pixel model has about as many unknowns as observations per pixel. The
# comparison: held-out photos of a 9-photo capture against a baseline with flat normals,
# per-pixel Lambert albedo and one global specular lobe (`uvbrdf.svbrdf.baseline`). The
# defaults then choose the prior strength and how many exemplars to keep by leave-one-photo-out
# cross-validation among regularised models (the one-standard-error rule); the unregularised
# ten-exemplar fit is shown for comparison, with and without the guards of Sec. 3.5.

# %%
base100 = fit_baseline(stack)
ho_base100 = gtm.heldout_error(base100, stack_all, HELD)
scene9 = make_scene("default", lib, size_mm=40, resolution=24, seed=2)
stack9_all, gt9 = simulate_rectified_stack(lib, scene9, n_photos=15, noise=0.01, seed=2)
ho9_idx = np.arange(9, 15)
stack9 = photo_subset(stack9_all, np.arange(9))
res9 = reconstruct(stack9, lib, cv_crop=24)   # the whole 24 x 24 sample
ho9 = gtm.heldout_error(res9, stack9_all, ho9_idx)
base9 = fit_baseline(stack9)
ho9_base = gtm.heldout_error(base9, stack9_all, ho9_idx)
res9_raw = reconstruct(stack9, lib, regularization=0.0)
ho9_raw = gtm.heldout_error(res9_raw, stack9_all, ho9_idx)
res9_bare = reconstruct(stack9, lib, regularization=0.0, polish_levels=0, unseen_rise=0.0)
ho9_bare = gtm.heldout_error(res9_bare, stack9_all, ho9_idx)
cv9 = res9.meta["cv"]
print(f"100 photos: held-out {e_all['heldout']:.3f}, out of the dictionary "
      f"{ev_out['all (the defaults)']['heldout']:.3f}; baseline {ho_base100:.3f}")
print(f"9 photos, held-out: defaults (CV chose K' = {cv9['chosen'][0]}, s = {cv9['chosen'][1]}) "
      f"{ho9:.3f}, unregularised K = 10 {ho9_raw:.3f}, the same without the guards "
      f"{ho9_bare:.3f}, baseline {ho9_base:.3f}")

# %%
fig, ax = plt.subplots(figsize=(5.5, 3.0))
cv_labels = [f"K={k}, s={s:g}" for k, s in cv9["models"]]
ax.plot(cv9["heldout_error"], "o-", label="left-out photo (CV)")
ax.plot(cv9["train_error"], "s--", label="in-sample")
ax.set_xticks(range(len(cv_labels)), cv_labels, rotation=45, ha="right")
ax.set_ylabel("relative RMSE")
ax.legend()
ax.set_title("leave-one-photo-out cross-validation, 9 photos", fontsize=9)
fig.tight_layout()

# %% [markdown]
# ## 8. Graceful degradation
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
    e_ = gtm.normal_errors(r, g_)
    return float(e_.mean()), float(np.percentile(e_, 95))


curves = {
    "photos": ([10, 25, 50, 100], lambda v: run(n_photos=v)),
    "noise (%)": ([0.1, 1, 5], lambda v: run(noise=v / 100)),
    "K": ([1, 3, 10], lambda v: run(k=v)),
    "flash offset (cm)": ([0.5, 1, 3], lambda v: run(offset=v / 100)),
    "sRGB-8 gain": ([1, 4], lambda v: run(degrade=lambda s: degrade_srgb8(s, gain=v))),
    "misregistration (px)": ([0, 2], lambda v: run(degrade=lambda s: misregister(s, v))),
}
curve_res = {name: (xs, [f(x) for x in xs]) for name, (xs, f) in curves.items()}
fig, ax = plt.subplots(1, 6, figsize=(15, 2.6), sharey=True)
for a, (name, (xs, ys)) in zip(ax, curve_res.items(), strict=True):
    a.plot(xs, [y_[0] for y_ in ys], "o-", label="mean")
    a.plot(xs, [y_[1] for y_ in ys], "s--", label="95th pct")
    a.set_xlabel(name)
ax[0].set_ylabel("normal error (deg)")
ax[0].legend()
fig.tight_layout()

# %% [markdown]
# ## 9. On the stack chapter 03 aligned
#
# Every capture above was rendered straight onto the sample plane, as perfect alignment would
# deliver it. Chapter 03 aligned a simulated capture from its raw photos (12 photos, boards
# detected, poses estimated, photos rectified at 0.5 mm) and saved the stack in
# `outputs/03_capture_and_alignment/stack.npz`; when that file is missing (chapter 03 not run)
# the same two calls rebuild it. The method runs on it unchanged, here on the central
# 48 x 48 px (24 mm) of the window:

# %%
ch03 = Path("outputs") / "03_capture_and_alignment"
if not (ch03 / "stack.npz").is_file():
    from uvbrdf.capture.alignment.align import align_capture
    from uvbrdf.capture.simulator.simulate import simulate_capture

    shutil.rmtree(ch03, ignore_errors=True)
    simulate_capture(ch03 / "capture", load_library("synthetic", "coarse", progress=False),
                     n_photos=12, supersample=2, scene_resolution=100, n_novel=1, seed=3)
    align_capture(ch03 / "capture", pixel_size_m=0.5e-3, progress=False,
                  verbose=False).save(ch03 / "stack.npz")
stack03 = AlignedStack.load(ch03 / "stack.npz")
h3, w3 = stack03.shape
win = (slice(h3 // 2 - 24, h3 // 2 + 24), slice(w3 // 2 - 24, w3 // 2 + 24))
sub03 = crop_stack(stack03, *win)
res03 = reconstruct(sub03, lib, progress=False)
gt03 = GroundTruth.load(ch03 / "capture" / "gt.npz")
err03 = np.degrees(angular_error(res03.normals, truth_normals_at(gt03, sub03.world_points)))
print(f"chapter 03's stack: {sub03.n_photos} photos, {sub03.shape[0]} x {sub03.shape[1]} px; "
      f"normals {err03.mean():.2f} / {np.percentile(err03, 95):.2f} deg (mean / 95th "
      f"percentile); in-sample {res03.meta['in_sample_error']:.3f}")

# %% [markdown]
# With twelve photos the cross-validated priors carry the fit, and alignment's sub-pixel
# registration error adds to the noise; the normals are still within a few degrees.
#
# ## 10. Few photos on realistic captures
#
# Real hand-held captures of near-planar samples often have only nine photos, 8-bit gamma-encoded,
# with clipped highlights, sub-pixel misregistration, vignetting, an unknown flash power and
# materials in no dictionary. They also get the geometry wrong in ways a simulator does not unless
# told to: the flash sits 5-15 mm from the lens while the capture records camera = light, camera
# positions estimated from markers are off by millimetres to centimetres, the exposure drifts from
# photo to photo, and the flash is not isotropic. `uvbrdf.capture.simulator.fewphoto_scenes`
# simulates such samples (a printed card with metallic ink, an embossed plastic lid, a glossy tile
# with rough grout; `realism="real"` adds those flaws and a black-level clamp; and two harder
# ones: `grazing`, a close glossy tile seen at grazing angles where many pixels are valid in at
# most one photo (the share is printed below), and `relief`, a plaque with normals tilted by tens
# of degrees).
#
# For this regime `uvbrdf.svbrdf.few_photo.fit_few_photo` fits a **nested family**: level 0 is
# the flat-normal Lambert + global-lobe baseline; level 1 shares a GGX lobe within each of a few
# spatially coherent segments; level 2 adds per-pixel normals under a prior to the plane and a
# smoothness prior to the neighbours; level 3 a per-pixel lobe and albedo under smoothness
# priors. Clipped pixels enter as lower bounds. Before that it **refines the capture**: an extra
# flash fall-off, the flash's offset from the lens (one 2-D vector in the camera frame), a gain
# per photo and a small translation per photo, each estimated against the photos a fit sees and
# **kept only when leaving each photo out shows a significant gain** (the paired per-fold gain
# at Holm's family-wise levels over the candidates, and at least 2 %). The flash offset is the
# exception: every phone's flash sits 5-15 mm from its lens, so the question is only whether its
# estimate predicts the left-out photos better, and it is kept when its paired gain exceeds one
# standard error (the one-standard-error rule). Every photo is then left out once, each level is
# fitted to the others and re-renders it (relative RMSE after one global scale, with the
# refinements as estimated without that photo). The tests are **gatekept**: first whether any
# level beats the baseline on the whole sample; only when that is shown, each segment at the
# full level again (a richer level only after the simpler one has shown its gain there). A
# segment with a significant gain of its own uses that level; one without keeps the whole
# sample's level where its own left-out photos re-render better with it, and the baseline
# otherwise; a level that predicts no better than nothing is never chosen, and among the
# admissible ones the one-standard-error rule picks the simplest.

# %%
from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
from uvbrdf.common.metrics import heldout_scaled_error
from uvbrdf.svbrdf.few_photo import fit_few_photo
from uvbrdf.svbrdf.few_photo_levels import LEVELS, MIN_OBSERVATIONS
from uvbrdf.svbrdf.selection import choose_nested

t_fp = time.time()
st_fp, gt_fp = fewphoto_scene("card", realism="real", resolution=48, seed=0)
fp_model = fit_few_photo(st_fp)
cv_fp = fp_model.meta["cv"]
fp_mean, fp_se = np.array(cv_fp["heldout_mean"]), np.array(cv_fp["heldout_se"])
for lv, mu, se in zip(LEVELS, fp_mean, fp_se, strict=True):
    print(f"{lv:9s} left-out photo error {mu:.3f} +- {se:.3f} ({cv_fp['folds']} folds)")
print("levels per region:", [(r["level"], round(r["share"], 2)) for r in fp_model.meta["regions"]])
ref_fp = fp_model.meta["refinement"]
for name, row in ref_fp["leave_one_photo_out"].items():
    print(f"refinement {name:12s} held-out gain {100 * row['gain']:+5.1f} +- "
          f"{100 * row['gain_se']:.1f} %  kept: {row['kept']}")
off_est = 1e3 * np.array(ref_fp["flash_offset_m"])
print(f"flash offset (camera frame, mm): estimated {np.round(off_est, 1)}, true "
      f"{np.round(1e3 * gt_fp.flash_offset_camera[:2], 1)}")

# %%
fig, ax = plt.subplots(1, 3, figsize=(12, 3.4))
ib = int(np.argmin(fp_mean))
ax[0].errorbar(range(len(LEVELS)), fp_mean, yerr=fp_se, fmt="o-", capsize=4)
ax[0].axhline(fp_mean[ib] + fp_se[ib], color="C3", ls="--", label="best + 1 SE")
ax[0].set_xticks(range(len(LEVELS)), LEVELS)
ax[0].set_xlabel("level of the nested family")
ax[0].set_ylabel("left-out photo error (relative RMSE)")
ax[0].legend(fontsize=8)
ax[0].set_title("leave-one-photo-out, card with real flaws", fontsize=9)
cmap_lv = plt.get_cmap("viridis", len(LEVELS))
im = ax[1].imshow(fp_model.level, cmap=cmap_lv, vmin=-0.5, vmax=len(LEVELS) - 0.5)
cb = fig.colorbar(im, ax=ax[1], ticks=range(len(LEVELS)))
cb.ax.set_yticklabels(LEVELS)
cb.set_label("level used")
ax[1].set_title("level chosen per region", fontsize=9)
im2 = ax[2].imshow(fp_model.labels, cmap=plt.get_cmap("tab10", int(fp_model.labels.max()) + 1))
fig.colorbar(im2, ax=ax[2], ticks=range(int(fp_model.labels.max()) + 1)).set_label("segment")
ax[2].set_title("segments (shared GGX lobes)", fontsize=9)
for a in ax[1:]:
    a.set_xlabel("x (pixels)")
    a.set_ylabel("y (pixels)")
fig.tight_layout()

# %% [markdown]
# **Failure modes and their guards.** The close grazing tile shows what breaks a few-photo fit.
# Many pixels are seen validly by one photo or none (clipped in the highlights, black in the
# corners the flash barely reaches). A pixel seen once can explain that one value by any
# albedo or lobe strength, and an unbounded fit gives it an absurd one; the held-out photos are
# then dominated by those pixels, the global scale of the metric goes to zero, and a level that
# predicts almost nothing scores an error near 1 -- which a plain one-standard-error rule can
# pick over a baseline whose own error is inflated by the same pixels. The guards: albedo and
# lobe strength bounded relative to the capture's scale; a pixel seen validly by fewer than two
# photos takes its segment's (or its neighbours') values and takes no part in any shared
# estimate; a level no better than predicting nothing is never chosen; and a warning says how
# many such pixels there are and where.

# %%
st_gz, gt_gz = fewphoto_scene("grazing", realism="real", resolution=48, seed=0)
with warnings.catch_warnings(record=True) as caught_gz:
    warnings.simplefilter("always")
    gz_model = fit_few_photo(st_gz)
under_gz = gz_model.under_observed
bounds_gz = gz_model.meta["bounds"]
print(f"grazing: {100 * under_gz.mean():.0f} % of the pixels seen validly by fewer than "
      f"{MIN_OBSERVATIONS} photos")
print("warning:", [str(w.message) for w in caught_gz if "fewer than" in str(w.message)][0])
print(f"albedo max {gz_model.albedo.max():.3f} (bound {bounds_gz['albedo']:.3f}), lobe strength "
      f"max {gz_model.ks.max():.3f} (bound {bounds_gz['ks']:.3f})")
# the selection guard on the tile's failure: a baseline inflated by such pixels (5.4 on average,
# one fold far off) against a level that predicts almost nothing (error ~1 in every fold)
broken_base = [0.9, 1.1, 30.0, 0.8, 1.0, 4.0, 2.5, 3.0, 5.3]
nothing = [0.998, 0.999, 0.997, 0.998, 1.0, 0.999, 0.998, 0.997, 0.999]
pick_gz, ok_gz = choose_nested(np.array([broken_base, nothing]))
print(f"guarded rule on (baseline {np.mean(broken_base):.1f}, predict-nothing "
      f"{np.mean(nothing):.3f}): chooses {LEVELS[pick_gz]}, admissible {ok_gz.tolist()}")

fig, ax = plt.subplots(1, 2, figsize=(8.5, 3.4))
im = ax[0].imshow(gz_model.n_valid, cmap="magma", vmin=0, vmax=st_gz.n_photos)
fig.colorbar(im, ax=ax[0]).set_label("photos seeing the pixel validly")
ax[0].contour(under_gz, levels=[0.5], colors="c", linewidths=0.8)
ax[0].set_title("grazing tile: valid observations (cyan: < 2)", fontsize=9)
im = ax[1].imshow(gz_model.albedo.max(-1), cmap="gray", vmin=0, vmax=bounds_gz["albedo"])
fig.colorbar(im, ax=ax[1]).set_label("albedo, largest channel (capture units)")
ax[1].set_title("albedo, under-observed pixels filled", fontsize=9)
for a in ax:
    a.set_xlabel("x (pixels)")
    a.set_ylabel("y (pixels)")
fig.tight_layout()

# %% [markdown]
# The choice above is made inside the fit. To judge the fit itself, photos it never saw are
# left out *outside* it: the model (with its refinements and choice re-run on the remaining
# eight) and the baseline are fitted without the photo and re-render it at its recorded camera
# (the model adds the flash offset it estimated from the other photos).

# %%
clip_fp = ~st_fp.valid & np.any(st_fp.intensities >= 0.98, -1)
ho_fp = {"baseline": [], "nested model": []}
for hq in (1, 4, 7):
    sub_fp = photo_subset(st_fp, np.setdiff1d(np.arange(st_fp.n_photos), [hq]))
    cp, lp = st_fp.camera_positions[hq], st_fp.light_positions[hq]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m_fp = fit_few_photo(sub_fp)
    for key, pred in (("baseline", fit_baseline(sub_fp).render(cp, lp)),
                      ("nested model", m_fp.render_photo(st_fp, hq))):
        ho_fp[key].append(heldout_scaled_error(pred, st_fp.intensities[hq], st_fp.valid[hq],
                                               clip_fp[hq])[0])
for key, v in ho_fp.items():
    print(f"{key:12s} left-out photos 1, 4, 7: {np.round(v, 3)}, mean {np.mean(v):.3f}")
below = np.mean(ho_fp["nested model"]) < np.mean(ho_fp["baseline"])
print(f"nested model {'below' if below else 'not below'} the baseline on these three photos")
print(f"live section: {time.time() - t_fp:.0f} s")

# %% [markdown]
# Three left-out photos of one small scene are a small sample: a photo whose highlight no other
# photo saw can go either way, which is why the choice itself is made only on significant gains.
# **On the whole suite** (`benchmarks/few_photo.py`: all nine photos left out in turn, the
# model's refinements and choice re-run inside every fold; in-sample on all nine; novel lights
# against the true sample; normals against the true ones), the first suite as built and then
# with the real flaws and the two harder scenes:

# %%
fp_bench = json.loads(Path("../benchmarks/results/few_photo.json").read_text())
fp_rows = fp_bench["rows"] + fp_bench["rows_real"]
print(f"{fp_rows[0]['resolution']} px; held-out error (relative RMSE), baseline / model")
print(f"{'scene':14s} {'baseline':>9s} {'model':>7s} {'gain':>6s} {'worse':>6s} "
      f"{'in-sample':>10s} {'normals b/m (deg)':>18s}  refinements")
for r in fp_rows:
    print(f"{r['scene'] + '/' + r['realism']:14s} {r['loo_baseline']:9.3f} {r['loo_model']:7.3f} "
          f"{100 * r['loo_gain']:5.0f}% {r['loo_folds_model_worse']:4d}/{r['folds']} "
          f"{r['in_sample_model']:10.3f} {r['normals_baseline_deg']:8.2f}/"
          f"{r['normals_model_deg']:5.2f}      {r['refinement_all_photos']['used']}")
fp_gain_all = fp_bench["summary_all"]["mean_loo_gain"]
print(f"mean gain over the baseline on left-out photos, all rows: {100 * fp_gain_all:.1f} %")
print("rows above the baseline on their mean:", fp_bench["summary_all"]["above_baseline"]
      or "none")
run_fp = json.loads(Path("../benchmarks/results/run_fewphoto.json").read_text())
t256 = run_fp["fit_with_choice"]["model_with_choice"]
print(f"256 x 256 x 9 photos with the refinements and the choice: {t256['seconds']:.1f} s "
      f"({t256['cpu_seconds']:.1f} s CPU); `uvbrdf run` end to end on 1024 x 1024 x 9: "
      f"{run_fp['few_photo_model']['wall_s']:.0f} s ({run_fp['few_photo_model']['cpu_s']:.0f} s "
      "CPU; benchmarks/run_fewphoto.py)")

# %% [markdown]
# **How much is there to gain?** The suite judges a fit by a photo it did not see, re-rendered
# at that photo's *recorded* camera and light. Scoring the *true* sample the same way
# (`render_photo_truth`: the true maps with the simulator's vignetting, flash profile and
# exposure, and nothing of its shift, noise or 8-bit coding) measures what a perfect material
# estimate would reach: at the true pose; with the photo's own sub-pixel shift as well (only
# noise and coding left); at the recorded camera with the true flash offset (what a fit that
# learns the offset exactly re-renders); and that truth blurred by the expected misregistration,
# the best per-pixel prediction of a photo whose shift is unknown. The *headroom* is one minus
# the recorded-camera truth's error over the baseline's:

# %%
print(f"{'scene':14s} {'baseline':>9s} {'model':>7s} {'truth':>6s} {'+shift':>7s} "
      f"{'recorded':>9s} {'blurred':>8s} {'headroom':>9s} {'gain':>6s}")
for r in fp_rows:
    print(f"{r['scene'] + '/' + r['realism']:14s} {r['loo_baseline']:9.3f} {r['loo_model']:7.3f} "
          f"{r['oracle_true']:6.3f} {r['oracle_true_shifted']:7.3f} "
          f"{r['oracle_recorded_offset']:9.3f} {r['oracle_recorded_offset_blurred']:8.3f} "
          f"{100 * r['headroom']:8.0f}% {100 * r['loo_gain']:5.0f}%")
fp_sum = fp_bench["summary_all"]
print(f"mean headroom {100 * fp_sum['mean_headroom']:.0f} % "
      f"({100 * fp_sum['mean_headroom_blurred']:.0f} % blurred), the model's mean gain "
      f"{100 * fp_sum['mean_loo_gain']:.0f} %")

# %% [markdown]
# The true sample re-renders its own photos at the true pose only as well as the held-out
# photo's 0.5-1 px misregistration allows; with that shift applied, what is left is noise and
# coding (the `+shift` column). Where the poses are recorded exactly (the ideal rows) the model
# takes most of the card's headroom, about half of the lid's and almost none of the tile's: what
# is missing there is the estimate's, the tilted flanks and bevels that flat or strongly shrunk
# normals do not follow. Where the poses are recorded with millimetre to centimetre errors the
# headroom shrinks with them: a glossy tile's highlights move with the pose, so even its true sample
# gains almost nothing, and on the close grazing capture the true sample re-renders the
# held-out photos *worse* than the blurry baseline (negative headroom): there the baseline is
# the right answer, and no material estimate could show a gain.
#
# %% [markdown]
# No scene is broken, and the guards hold the grazing tile below its baseline. Where the whole
# sample cannot show a significant gain every segment keeps the baseline, and a segment that
# re-renders worse with the sample's level keeps it too, so the model gives back part of what a
# permissive rule wins on the ideal scenes; the rows above the baseline on their mean are
# listed under the table (a region whose per-pixel normals won inside the fit's own folds can
# still lose on a photo none of its folds saw).
#
# **Which dictionary for a real capture?** The dictionary fit of this chapter
# (`uvbrdf.reconstruct` with its defaults) with the `synthetic` and `merl-nbrdf` libraries and
# their union, on the same scenes (`benchmarks/fewphoto_dictionary.py`, which also offers the
# analytic GGX atoms; each fit takes minutes, so a small size and one left-out photo per
# scene; a dash marks a scene not measured, and the choice uses only dictionaries measured on
# every scene):

# %%
fd = json.loads(Path("../benchmarks/results/fewphoto_dictionary.json").read_text())
print(f"{fd['resolution']} px, left-out photo(s) {fd['folds']}; error (relative RMSE):")
print(f"{'':32s}" + "".join(f"{s:>8s}" for s in fd["mean"]["baseline"]))
for cand, row in fd["mean"].items():
    print(f"{cand:32s}" + "".join(f"{row[s]:8.3f}" if s in row else f"{'-':>8s}"
                                  for s in fd["mean"]["baseline"]))
print("choice:", fd["choice"]["model"], "--", fd["choice"]["reason"])

# %% [markdown]
# Every dictionary re-renders the left-out photos worse than the flat baseline on at least one
# scene -- the exemplars imitate materials they are not, and nine photos cannot constrain a
# ten-exemplar mixture per pixel. For a real few-photo capture the default is therefore the
# nested model (`uvbrdf reconstruct --model auto`), which contains the baseline and falls back
# to it where the photos support nothing more; `uvbrdf.svbrdf.few_photo.REAL_CAPTURE_MODEL`
# records this choice.

# %%
from uvbrdf.svbrdf.few_photo import REAL_CAPTURE_MODEL

assert fd["choice"]["model"] == REAL_CAPTURE_MODEL == "few-photo", fd["choice"]
# no scene of the suite is broken, and the grazing tile is below its baseline
assert not any(r["broken_model"] for r in fp_rows), fp_rows
assert all(r["loo_model"] < 0.95 for r in fp_rows)
gz_row = [r for r in fp_rows if r["scene"] == "grazing"][0]
assert gz_row["loo_model"] < gz_row["loo_baseline"], gz_row
# the headroom: a perfect estimate at the recorded camera re-renders the grazing tile worse than
# the baseline; noise and coding alone leave little; no ideal row beats its true sample
assert gz_row["headroom"] < 0 and gz_row["oracle_recorded_offset"] > gz_row["loo_baseline"]
assert all(r["oracle_true_shifted"] < 0.05 for r in fp_rows)
assert all(r["loo_model"] > r["oracle_true_shifted"] for r in fp_rows)
assert all(r["loo_model"] >= r["oracle_recorded_offset_blurred"] for r in fp_rows
           if r["realism"] == "ideal"), [(r["scene"], r["loo_model"]) for r in fp_rows]
fp_ideal = {r["scene"]: r for r in fp_bench["rows"]}
assert fp_ideal["card"]["loo_gain"] > 0.75 * fp_ideal["card"]["headroom"], fp_ideal["card"]
assert all(fp_ideal[k]["loo_gain"] < 0.6 * fp_ideal[k]["headroom"] for k in ("lid", "tile"))
tile_real = [r for r in fp_rows if r["scene"] == "tile" and r["realism"] == "real"][0]
assert tile_real["headroom"] < 0.05 < tile_real["headroom_true"], tile_real
# the guards: under-observed pixels are many on the grazing tile, and warned about; the maps
# stay within the capture's bounds; the rule never picks a level that predicts nothing
assert under_gz.mean() > 0.05 and any("fewer than" in str(w.message) for w in caught_gz)
assert gz_model.albedo.max() <= bounds_gz["albedo"] + 1e-6
assert gz_model.ks.max() <= bounds_gz["ks"] + 1e-6
assert pick_gz == 0 and not ok_gz[1]
# the model records the levels it applies
for r in fp_model.meta["regions"]:
    assert np.all(fp_model.level[fp_model.labels == r["region"]] == LEVELS.index(r["level"]))

# %% [markdown]
# ## 11. What the numbers say
#
# * The paper's algorithm recovers the normals of the flat and gently sloped parts; the changes
#   of Sec. 3 together take the mean normal error well below a degree (the table of Sec. 3.7).
# * The remaining novel-lighting error is the normals at a few glint pixels: it is of the order
#   of the oracle floor (true BRDFs at normals as wrong as the estimate's), and small after the
#   tone curve a viewer sees.
# * Outside the dictionary the normals and the collocated held-out photos degrade gracefully;
#   novel lights, which see the BRDFs away from the univariate slice, expose that the exemplars
#   only imitate the true materials there.
# * With 9 photos the cross-validated priors keep the fit below the flat-normal baseline on
#   held-out photos; without the guards the unregularised fit overfits.
# * On realistic nine-photo captures (Sec. 10) the guarded few-photo model is broken on no
#   scene, including a close grazing capture where many pixels are seen validly by fewer than
#   two photos (the share printed in Sec. 10); its per-capture refinements (flash offset,
#   exposure, pose) are kept only where leaving photos out supports them; no dictionary does
#   better than the baseline on every scene, so a real few-photo capture uses the nested model.

# %%
print(f"notebook run time {time.time() - T0:.0f} s")
e_p = ev["paper"]
assert e_all["normals_mean"] <= 1.0 and e_all["normals_p95"] <= 3.0, e_all
assert e_all["normals_mean"] < 0.5 * e_p["normals_mean"], (e_all, e_p)       # Sec. 3 pays off
assert e_all["heldout"] < e_p["heldout"], (e_all, e_p)
assert e_all["heldout"] < ho_base100 and ho9 < ho9_base, (e_all, ho_base100, ho9, ho9_base)
assert ho9_bare > ho9 and ho9_bare > ho9_raw, (ho9_bare, ho9, ho9_raw)       # what overfit costs
# the linear novel-light error is within a small factor of the oracle floor, and small after
# the tone curve
assert np.all(ratio_lin < 3.0), ratio_lin
assert max(e_all["novel_tonemapped"]) < 0.1, e_all["novel_tonemapped"]
assert sens[deltas.index(0.5)].max() > sens[deltas.index(0.05)].max() > sens[0].max()
# the refinement below the grid (noise-free, true dictionary)
assert e0["with refinement"][sharp].mean() < 0.3 * e0["grid search only"][sharp].mean()
# out of the dictionary: what holds
e_o = ev_out["all (the defaults)"]
assert e_o["normals_mean"] < 2.0 and e_o["heldout"] < ho_base100, (e_o, ho_base100)
assert max(e_o["novel_tonemapped"]) > max(e_all["novel_tonemapped"])         # and what does not
assert np.median(z) > 1 and rank_corr > 0.3                                  # sigma_n ranks
ph = curve_res["photos"][1]
assert ph[-1][0] < ph[0][0]                                                  # 100 photos beat 10
assert np.median(err03) < 5.0, np.median(err03)                             # chapter 03's stack
