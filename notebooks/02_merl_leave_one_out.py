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
# # 02 — Dictionary recovery from univariate samples: leave-one-out over MERL
#
# *Hui et al., "Reflectance Capture using Univariate Sampling of BRDFs", ICCV 2017 — Sec. 3.2
# (Eq. 3, the evaluation, the Remark) and Fig. 3.*
#
# Sec. 3.1 showed that analytic models are identifiable from the univariate slice. Sec. 3.2 asks
# the data-driven question: with a budget of 20 samples of an unknown measured material, and the
# other materials of the database as a dictionary, how well is the *whole* BRDF recovered when
# the samples are univariate (collocated light and camera) rather than spread over the bivariate
# or the full isotropic domain? This chapter reproduces the leave-one-out experiment of Fig. 3
# over the 100 MERL materials, with the baselines of the paper, and asks how much the answer
# depends on the error metric, the penalty $\lambda$ and the estimator.

# %%
# %matplotlib inline
import os
import time

# the work here is many small batched linear-algebra calls: on a shared 2-core machine OpenBLAS's
# threads oversubscribe the cores and make them 2-15x slower, so use one (set before numpy loads)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from IPython.display import Markdown, display  # noqa: E402

from uvbrdf.brdf.render import render_sphere, tonemap  # noqa: E402
from uvbrdf.brdf.tabulated import TabulatedBRDF  # noqa: E402
from uvbrdf.library.core import load_library  # noqa: E402
from uvbrdf.library.data import find_local_file  # noqa: E402
from uvbrdf.sampling import analytic_fits as baselines  # noqa: E402
from uvbrdf.sampling import loo, recover
from uvbrdf.sampling import operators as sampling

plt.rcParams.update({"figure.dpi": 80, "font.size": 9})
T0 = time.time()

# the library: real MERL files if $UVBRDF_MERL_DIR is set (full resolution), else the
# Neural-BRDF MERL networks when merl_nbrdf.zip is found ($UVBRDF_DATA_DIR / fetch cache),
# else the project's synthetic library
if os.environ.get("UVBRDF_MERL_DIR"):
    LIB, RES = "merl", "merl"
elif find_local_file("merl-nbrdf", "merl_nbrdf.zip") is not None:
    LIB, RES = "merl-nbrdf", "medium"
else:
    LIB, RES = "synthetic", "medium"
lib = load_library(LIB, RES, progress=False)
setup = loo.prepare(lib.table, lib.grid, lib.names)
MERL_LIKE = LIB in ("merl", "merl-nbrdf")
print(f"library: {LIB}, {len(lib)} materials on grid {lib.grid.shape}; "
      f"{setup.rows.size} bins measured in every material")

# %% [markdown]
# ## 1. Dictionary recovery, Eq. (3)
#
# A BRDF is a non-negative combination of the dictionary's materials,
# $\rho = D\mathbf c,\ \mathbf c \ge 0$, with $D = [\rho_1,\ldots,\rho_M]$ the tabulated
# materials. A sampling operator $S_i$ reads the table (one cell with MERL's `floor` rule, or
# eight with trilinear interpolation), so $y_i = S_i\rho + \eta_i$ and
#
# $$\widehat{\mathbf c} = \operatorname*{arg\,min}_{\mathbf c\ge0}\ \sum_i
#   \omega_i^2\,\lVert y_i - S_i D\mathbf c\rVert_2^2 + \lambda\lVert\mathbf c\rVert_1,
#   \qquad \hat\rho = D\widehat{\mathbf c}. \tag{3}$$
#
# With $\mathbf c \ge 0$ the $\ell_1$ term is linear, $\lambda\mathbf 1^\top\mathbf c$: Eq. (3)
# is a convex QP on $(A^\top A, A^\top y - \lambda/2)$, $A = SD$, solved **exactly** by a
# batched Lawson-Hanson active-set method (`recover.nnls_l1`; tested against SciPy's NNLS and
# a bound-constrained QP), per RGB channel. The paper's Eq. (3) has $\omega_i = 1$ ("plain").
# The penalty follows the scale-free rule $\lambda = \alpha\,\lVert y\rVert\,\bar a$
# ($\bar a$ = RMS column norm of $A$) and $\alpha$ is **cross-validated without the held-out
# material**: the materials are split into 5 groups, and group $g$ uses the $\alpha$ that
# minimises the median error of a leave-one-out over the other groups, whose dictionaries
# exclude all of group $g$.
#
# The strategies of Fig. 3, 20 samples each (one draw shown for one material):
# *univariate* (random $\theta_h$ bins at $\theta_d=\phi_d=0$), *bivariate* (random
# $(\theta_h,\theta_d)$ bins at $\phi_d=\pi/2$), *isotropic* as in Hui et al. 2016 (normal at the
# pole, light and view uniform over the hemisphere), and *optimal*: bins chosen greedily from the
# training dictionary to minimise the condition number of its sampled principal components
# (after Nielsen et al. 2015; Xu et al. 2016's 20 entries are not public). Two variants test
# what matters: *univariate-stratified* (one sample per stratum of the $\theta_h$ axis, as a
# photo sweeping $\theta_h$ gives) and *isotropic-grid* (uniform over the table's bins: the
# paper's "randomly sample the isotropic BRDF space", read literally).

# %%
FIG3 = ("univariate", "univariate-stratified", "bivariate", "isotropic", "isotropic-grid",
        "optimal")
m0 = lib.index("gold-metallic-paint") if "gold-metallic-paint" in lib.names else 0
valid = np.zeros(lib.grid.size, bool)
valid[setup.rows] = True
fig, axes = plt.subplots(1, len(FIG3), figsize=(11, 2.2), sharey=True)
for ax, meth in zip(axes, FIG3, strict=True):
    if meth == "optimal":
        atoms = np.delete(np.arange(len(lib)), m0)
        S = sampling.optimal(lib.table, lib.grid, 20, rng=0, valid=valid, atoms=atoms,
                             weights=setup.bin_weights("cosine"))
    else:
        S = sampling.sample(meth, lib.grid, 20, rng=0, valid=valid)
    ax.scatter(np.degrees(S.theta_h), np.degrees(S.theta_d), s=10, c=np.degrees(S.phi_d),
               cmap="viridis", vmin=0, vmax=180)
    ax.set_title(meth, fontsize=8)
    ax.set_xlabel(r"$\theta_h$ (deg)")
    ax.set_xlim(-2, 92)
axes[0].set_ylabel(r"$\theta_d$ (deg)")
fig.suptitle(r"20 samples per strategy (colour: $\phi_d$)", fontsize=9, y=1.04)
plt.show()

# %% [markdown]
# ## 2. Metrics: which error, and why it matters
#
# The paper reports the *relative BRDF error* $\lVert\hat\rho-\rho\rVert/\lVert\rho\rVert$ over
# the measured bins ("plain"; predicting zero scores 1). On MERL-like tables this norm is
# dominated by a corner no photograph sees well: at grazing $\theta_d$ the values are huge
# (Fresnel, and $1/\cos\theta_i\cos\theta_o$ factors) and, for the Neural-BRDF networks, least
# constrained by their training data. So we also report
#
# * **cosine** — the same on $\rho\cos\theta_i\cos\theta_o$: the error of reflected radiance
#   weighted by projected solid angle (the weighting Ngan et al. 2005 fitted with). **This is
#   the headline**: it measures what a capture or a rendering sees, and $\lambda$ is
#   cross-validated on it;
# * **log** — the same on $\ln(1+\rho\cos\theta_i\cos\theta_o)$: compresses specular peaks so
#   that the lobe's shape across the domain counts.

# %%
th, td, pd = (a[setup.rows] for a in lib.grid.angles())
grazing = td >= np.radians(70)
X = np.maximum(lib.table[:, setup.rows], 0).astype(np.float64)
e_plain = (X**2).sum(-1)
e_cos = e_plain * setup.cos_w**2
share_plain = e_plain[:, grazing].sum(1) / e_plain.sum(1)
share_cos = e_cos[:, grazing].sum(1) / e_cos.sum(1)
print(f"bins with theta_d >= 70 deg: {grazing.mean():.0%} of the measured bins; median share "
      f"of ||rho||^2: {np.median(share_plain):.0%} (plain), {np.median(share_cos):.1%} "
      "(cosine-weighted)")

# %% [markdown]
# ## 3. Leave-one-out over the whole library (Fig. 3)
#
# For every material, the dictionary is the other materials; 5 random trials per sampled method
# (the optimal set is deterministic per fold); errors averaged over trials per material, as in
# the paper. The whole-table baselines: the **dictionary floor** (the best $D\mathbf c$ fitted
# to the *whole* held-out table in each metric's own norm — a bound for every sampled method),
# **Cook-Torrance** fitted to the whole BRDF with Ngan et al.'s cosine-weighted objective (the
# paper used Ngan's published parameters; ours are never worse in that objective, see
# `tests/test_baselines.py`), and the **bivariate model** of Romeiro et al. 2008 (the BRDF
# averaged over $\phi_d$). Recovery here is in the linearised **log space**
# ($\omega_i = \kappa_i/(1+\kappa_i y_i)$, $\kappa_i = \cos\theta_i\cos\theta_o$; §4 shows
# why).

# %%
t = time.time()
res = loo.leave_one_out(setup, methods=FIG3, n_samples=20, trials=5, fit_space="log",
                        alpha="cv", cv_trials=1, progress=False)
print(f"leave-one-out: {len(lib)} materials x {len(FIG3)} methods x 5 trials + baselines in "
      f"{time.time() - t:.0f} s")
fig, axes = plt.subplots(1, 2, figsize=(12, 4))
loo.figure_errors(res, "cosine", ax=axes[0])
loo.figure_errors(res, "plain", ax=axes[1])
axes[1].get_legend().remove()
plt.tight_layout()
plt.show()

# %%
display(Markdown(res.markdown()))
med = {m: {k: float(np.median(res.per_material(m, k))) for k in res.metrics} for m in res.methods}
alphas = {m: sorted({float(a) for a in res.alphas[m]}) for m in res.alphas}
print("cross-validated alpha per method:", alphas)

# %% [markdown]
# ## 4. What made the difference: penalty, norm, sampling
#
# A straightforward implementation (Eq. 3 in plain space, nearest-bin sampling,
# $\alpha = 10^{-3}$ fixed) measured median plain errors 0.90 / 0.89 / 0.99 (univariate /
# bivariate / isotropic) and cosine-weighted 0.78 / 0.91 / 1.26. The table changes one thing at a
# time (5 trials, univariate and bivariate; the log row is the run of §3; isotropic for the
# reference only). The last column is
# the share of single trials that are worse than predicting zero (headline error > 1): the
# per-material error is the mean over trials, as in the paper, and these failures dominate it.

# %%
ABL = {
    "plain, alpha=1e-3 (reference)": dict(fit_space="plain", alpha=1e-3),
    "plain, alpha CV": dict(fit_space="plain", alpha="cv"),
    "cosine, alpha CV": dict(fit_space="cosine", alpha="cv"),
    "log, alpha CV (this chapter)": None,
    "log, alpha CV, trilinear": dict(fit_space="log", alpha="cv", interp="trilinear"),
    "log, alpha CV, unit-norm atoms": dict(fit_space="log", alpha="cv", atom_norm=True),
}
abl = {}
for label, kw in ABL.items():
    meths = ("univariate", "bivariate", "isotropic") if "reference" in label else (
        "univariate", "bivariate")
    abl[label] = res if kw is None else loo.leave_one_out(
        setup, methods=meths, trials=5, cv_trials=1, baselines=False,
        metrics=("plain", "cosine"), progress=False, **kw)
rows = ["| configuration | univ. plain | biv. plain | univ. cosine | biv. cosine | iso. plain | "
        "iso. cosine | univ. < biv. | trials > 1 (univ. / biv.) |", "|---" * 9 + "|"]
for label, r in abl.items():
    cells = [f"{np.median(r.per_material(m, k)):.3f}" for k in ("plain", "cosine")
             for m in ("univariate", "bivariate")]
    cells += [f"{np.median(r.per_material('isotropic', k)):.3f}" if "isotropic" in r.methods
              and "reference" in label
              else "" for k in ("plain", "cosine")]
    fails = [float((r.errors[m][:, :, r.metrics.index("cosine")] > 1).mean())
             for m in ("univariate", "bivariate")]
    rows.append(f"| {label} | " + " | ".join(cells)
                + f" | {r.win_rate('univariate', 'bivariate'):.0%} | {fails[0]:.0%} / "
                  f"{fails[1]:.0%} |")
display(Markdown("\n".join(rows)))

# %% [markdown]
# Reading the table (numbers quoted for `merl-nbrdf`):
#
# * **The penalty** is the largest single change. Cross-validation picks $\alpha = 0$ for
#   univariate and bivariate samples — plain NNLS: non-negativity alone already selects at most
#   20 atoms — which removes about a third of the univariate cosine error of the fixed
#   $\alpha = 10^{-3}$ (0.73 → 0.50). For hemisphere-isotropic samples it picks a *large*
#   $\alpha$ (§3), i.e. it shrinks towards zero: those samples rarely see the specular peak.
# * **The norm of the data term** matters little for univariate samples (all their weights are
#   $\cos^2\theta_h$) but a lot for bivariate ones, where a few grazing samples with values up to
#   $10^3$ otherwise decide the fit: bivariate cosine 0.53 → 0.37 in the cosine or log norm, and
#   the plain errors of both drop (0.87 → 0.73, 0.64 → 0.53). This is what beats the reference
#   numbers on every metric.
# * **Trilinear reads** do not help (slightly worse: interpolating a steep lobe between nodes
#   blurs the samples that matter most); **unit-norm atoms** (an $\ell_1$ weighted by each atom's
#   whole-table norm) leave the median alone but cut the share of failed trials.
#
# What remains is a heavy tail: roughly one trial in eight is worse than predicting zero,
# typically a shiny atom whose *unsampled* peak rides on a small coefficient fitted to the
# samples elsewhere. The per-material mean over trials, the paper's statistic, inherits these
# failures, which is why the means in §3 sit far above the medians.

# %% [markdown]
# ## 5. Renderings: recovered vs true
#
# Spheres under a collocated light (what the phone sees; the univariate slice) and under a light
# 60° off the view (which needs $\theta_d > 0$, i.e. what the prior must extrapolate), for a few
# materials: the truth, the recovery from 20 univariate samples, from 20 isotropic-grid
# samples, and the Cook-Torrance fit. (The cosine-weighted L2 fit of Cook-Torrance is dominated
# by the specular peak of sharp metals; for nickel it fills the lobe's shoulders with a large
# $\rho_d$ — a property of that objective, not a bug: in it the fit beats Ngan et al.'s published
# parameters for all 68 materials with valid published fits, `tests/test_baselines.py`.)

# %%
show = [n for n in ("gold-metallic-paint", "red-plastic", "blue-fabric", "nickel",
                    "black-obsidian") if n in lib.names][:4] or list(lib.names[:4])
ci, co = sampling.bin_cosines(lib.grid)
light_off = [np.sin(np.radians(60)), 0.0, np.cos(np.radians(60))]
fig, axes = plt.subplots(len(show), 8, figsize=(10, 1.35 * len(show) + 0.4))
for r_i, name in enumerate(show):
    m = lib.index(name)
    allowed = np.arange(len(lib)) != m
    tabs = {"truth": lib.table[m]}
    for meth in ("univariate", "isotropic-grid"):
        S = sampling.sample(meth, lib.grid, 20, rng=1, valid=valid)
        fit = recover.recover(S, sampling.measure(lib.table[m], S), lib.table, alpha=0.0,
                              space="log", allowed=allowed)
        tabs[meth] = recover.reconstruct(fit.coef, lib.table)
    ct = baselines.fit_cook_torrance(lib.table[m][None], lib.grid, weights=ci * co, valid=valid)
    tabs["cook-torrance"] = ct.evaluate(lib.grid, material=0)
    for c_i, (label, tab) in enumerate(tabs.items()):
        brdf = TabulatedBRDF(lib.grid, np.where(valid[:, None], tab, -1.0))
        for j, light in enumerate((None, light_off)):
            ax = axes[r_i, 2 * c_i + j]
            ax.imshow(tonemap(render_sphere(brdf, size=64, light_dir=light), exposure=np.pi))
            ax.set_xticks([])
            ax.set_yticks([])
            if r_i == 0:
                ax.set_title(f"{label}\n{'collocated' if light is None else '60 deg'}",
                             fontsize=7)
        if c_i == 0:
            axes[r_i, 0].set_ylabel(name, fontsize=7)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 6. The samples budget (the paper's Remark)
#
# "As we increase the number of measurements, univariate sampling has diminishing returns ...
# while competing methods ... continue to observe significant gains." Median headline error
# against the budget (2 trials, $\alpha$ cross-validated at each budget), with the dictionary
# floor and the **univariate limit**: the recovery from the complete, noise-free univariate
# slice (all 90 $\theta_h$ bins) — no budget of univariate samples can beat it.

# %%
BUDGETS = (5, 10, 20, 40, 80)
SWEEP = ("univariate", "univariate-stratified", "bivariate", "isotropic-grid")
t = time.time()
sweep = loo.budget_sweep(setup, BUDGETS, methods=SWEEP, trials=2, cv_trials=1,
                         fit_space="log", progress=False)
full = loo.leave_one_out(setup, methods=("univariate",), n_samples=lib.grid.n_theta_h,
                         trials=1, fit_space="log", baselines=False,
                         metrics=("plain", "cosine"), progress=False)
limit = float(np.median(full.per_material("univariate", "cosine")))
print(f"budget sweep in {time.time() - t:.0f} s")
curve = {m: np.array([np.median(sweep[k].per_material(m, "cosine")) for k in BUDGETS])
         for m in SWEEP}
wins = np.array([sweep[k].win_rate("univariate", "bivariate") for k in BUDGETS])
fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
for m in SWEEP:
    col, ls = loo.STYLE[m]
    axes[0].plot(BUDGETS, curve[m], marker="o", color=col, ls=ls, label=m)
axes[0].axhline(med["dictionary-floor"]["cosine"], color="k", ls=":", label="dictionary floor")
axes[0].axhline(limit, color="C3", ls=":", label="univariate limit (all 90 bins)")
axes[0].set_xscale("log")
axes[0].set_yscale("log")
axes[0].set_xticks(BUDGETS, [str(b) for b in BUDGETS])
axes[0].set_xlabel("samples per material")
axes[0].set_ylabel("median cosine error")
axes[0].legend(fontsize=7)
axes[1].plot(BUDGETS, wins, marker="o", color="C3")
axes[1].axhline(0.5, color="0.5", lw=0.8)
axes[1].set_xscale("log")
axes[1].set_xticks(BUDGETS, [str(b) for b in BUDGETS])
axes[1].set_ylim(0, 1)
axes[1].set_xlabel("samples per material")
axes[1].set_ylabel("share of materials: univariate < bivariate")
for ax in axes:
    ax.xaxis.set_minor_formatter(plt.NullFormatter())
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 7. Noise robustness
#
# Relative Gaussian noise $y_i(1+\sigma\varepsilon_i)$ on every sample (20 samples, 2 trials,
# $\alpha$ cross-validated at each noise level).

# %%
SIGMAS = (0.0, 0.05, 0.1, 0.2)
NOISY = ("univariate", "bivariate", "isotropic-grid")
noise = {s: loo.leave_one_out(setup, methods=NOISY, trials=2, cv_trials=1, noise=s,
                              fit_space="log", baselines=False, metrics=("plain", "cosine"),
                              progress=False) for s in SIGMAS}
ncurve = {m: np.array([np.median(noise[s].per_material(m, "cosine")) for s in SIGMAS])
          for m in NOISY}
fig, ax = plt.subplots(figsize=(5, 3))
for m in NOISY:
    col, ls = loo.STYLE[m]
    ax.plot(SIGMAS, ncurve[m], marker="o", color=col, ls=ls, label=m)
ax.set_xlabel(r"relative noise $\sigma$")
ax.set_ylabel("median cosine error")
ax.legend(fontsize=7)
plt.show()
print({m: [f"{v:.3f}" for v in ncurve[m]] for m in NOISY})

# %% [markdown]
# ## 8. The claims, as measured
#
# The assertions below encode what this chapter measured (they are re-checked on every run).
# Where the paper's claim does not reproduce, the assertion states the measured relation
# instead and the text says so.

# %%
u, us, b, iso, isog, opt = (med[m]["cosine"] for m in FIG3)
ct_, fl = med["cook-torrance"]["cosine"], med["dictionary-floor"]["cosine"]
claims = {
    "floor <= every sampled method, every material (plain and cosine)": all(
        np.all(res.per_material(m, k) >= res.per_material("dictionary-floor", k) * (1 - 1e-6))
        for m in FIG3 for k in ("plain", "cosine")),
    "univariate + prior beats Cook-Torrance on the median (log metric)":
        med["univariate"]["log"] < med["cook-torrance"]["log"],
    "univariate + prior beats Cook-Torrance on the median (plain metric)":
        med["univariate"]["plain"] < med["cook-torrance"]["plain"],
    "univariate within 1.25x of Cook-Torrance on the median (cosine)": u < 1.25 * ct_,
    "stratified univariate beats Cook-Torrance on the median (cosine)": us < ct_,
    "univariate within 2x of isotropic-grid sampling (cosine median)": u < 2.0 * isog,
    "univariate beats hemisphere-isotropic sampling (cosine median)": u < iso,
    "univariate: diminishing returns (80 vs 20 samples gains less than bivariate)":
        curve["univariate"][2] / curve["univariate"][4] < curve["bivariate"][2]
        / curve["bivariate"][4],
    "univariate at 80 samples within 10% of its limit":
        curve["univariate"][4] < 1.1 * limit,
    "bivariate and isotropic-grid keep gaining (80 vs 20: > 20%)":
        curve["bivariate"][4] < 0.8 * curve["bivariate"][2]
        and curve["isotropic-grid"][4] < 0.8 * curve["isotropic-grid"][2],
    "univariate's win rate over bivariate falls with the budget": wins[:2].max() > wins[-1],
    "univariate beats bivariate on the median at the smallest budget (5 samples)":
        curve["univariate"][0] < curve["bivariate"][0],
    "errors grow with noise (univariate, sigma 0.2 vs 0)":
        ncurve["univariate"][-1] > ncurve["univariate"][0],
}
display(Markdown("\n".join(["| claim | holds |", "|---|---|"]
                           + [f"| {k} | {'yes' if v else 'NO'} |" for k, v in claims.items()])))
print(f"median cosine errors: univariate {u:.3f}, stratified {us:.3f}, bivariate {b:.3f}, "
      f"isotropic {iso:.3f}, isotropic-grid {isog:.3f}, optimal {opt:.3f}, "
      f"Cook-Torrance {ct_:.3f}, floor {fl:.3f}")

# %% [markdown]
# **Reading.** On the headline metric, 20 random univariate samples with the dictionary prior
# recover the whole BRDF of a held-out MERL material to a median error well below predicting
# zero and far below hemisphere-isotropic sampling, but they do **not** beat the Cook-Torrance
# fit to the *entire* table on the cosine median (they come within the stated factor) — they do
# beat it in the plain and log metrics, and a stratified univariate draw (what a flash photo of
# a flat sample gives) beats it on the cosine metric too. At 20 samples bivariate samples are
# better than univariate ones for about two materials in three; univariate sampling wins on the
# median only at the smallest budget (5 samples) and on about half the materials at 5–10, and its
# gains saturate at the univariate limit as the Remark says, while bivariate and bin-uniform
# isotropic samples keep improving. The dictionary-optimised set is the best sampled method by a
# wide margin — its samples cluster at the specular peak across all $\theta_d$ (§1): where the
# samples go matters more than how many dimensions they span. The paper's "Hui et al. [13] is
# best on average" reproduces only with isotropic samples drawn uniformly over the table's bins,
# not over the hemisphere.
#
# This reading is for the MERL libraries. Without their data the chapter runs on the synthetic
# library, whose analytic materials are so redundant (dictionary floor < 0.01) that bivariate and
# bin-uniform isotropic samples recover them almost exactly and univariate sampling trails by a
# wider factor; the assertions specific to MERL are then skipped.

# %%
assert claims["floor <= every sampled method, every material (plain and cosine)"]
assert claims["univariate beats hemisphere-isotropic sampling (cosine median)"]
assert claims["univariate: diminishing returns (80 vs 20 samples gains less than bivariate)"]
assert claims["bivariate and isotropic-grid keep gaining (80 vs 20: > 20%)"]
assert claims["errors grow with noise (univariate, sigma 0.2 vs 0)"]
assert all(1e-3 < v < 1.2 for v in (u, us, b, isog, opt))       # between floor-ish and zero
if MERL_LIKE:
    assert claims["univariate within 2x of isotropic-grid sampling (cosine median)"]
    assert claims["univariate + prior beats Cook-Torrance on the median (log metric)"]
    assert claims["univariate + prior beats Cook-Torrance on the median (plain metric)"]
    assert claims["univariate within 1.25x of Cook-Torrance on the median (cosine)"]
    assert claims["stratified univariate beats Cook-Torrance on the median (cosine)"]
    assert claims["univariate at 80 samples within 10% of its limit"]
    assert claims["univariate's win rate over bivariate falls with the budget"]
    assert claims["univariate beats bivariate on the median at the smallest budget (5 samples)"]
    # better than the straightforward implementation's medians quoted in the issue
    assert med["univariate"]["plain"] < 0.90 and med["bivariate"]["plain"] < 0.89
    assert med["univariate"]["cosine"] < 0.78 and med["bivariate"]["cosine"] < 0.91
    assert med["isotropic"]["cosine"] < 1.26
    # the grazing corner dominates the plain norm (the issue: ~13 % of bins, ~95 % of ||rho||^2)
    # and much less the cosine-weighted one
    assert np.median(share_plain) > 0.8 and np.median(share_cos) < 0.5
    # the floor is the paper-independent bound: ~0.075 on the Neural-BRDF tables
    assert 0.05 < med["dictionary-floor"]["plain"] < 0.1
print(f"chapter ran in {time.time() - T0:.0f} s")
