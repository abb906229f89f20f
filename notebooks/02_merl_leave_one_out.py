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
# over the 100 MERL materials, with the baselines of the paper, asks how much the answer
# depends on the error metric, the penalty $\lambda$ and the estimator, and finally (§8) how
# well the recovery transfers to materials from *another* database than the dictionary's.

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

from uvbrdf.brdf.render import render_sphere  # noqa: E402
from uvbrdf.brdf.tabulated import TabulatedBRDF  # noqa: E402
from uvbrdf.common.colour import tonemap  # noqa: E402
from uvbrdf.library.core import load_library  # noqa: E402
from uvbrdf.library.data import find_local_file  # noqa: E402
from uvbrdf.sampling import analytic_fits as baselines  # noqa: E402
from uvbrdf.sampling import loo, loo_errors, loo_result, optimal_design, recover, samples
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
setup = loo_errors.prepare(lib.table, lib.grid, lib.names)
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
        S = optimal_design.optimal(lib.table, lib.grid, 20, rng=0, valid=valid, atoms=atoms,
                                   weights=setup.bin_weights("cosine"))
    else:
        S = sampling.sample(meth, lib.grid, 20, rng=0, valid=valid)
    sc = ax.scatter(np.degrees(S.theta_h), np.degrees(S.theta_d), s=10, c=np.degrees(S.phi_d),
                    cmap="viridis", vmin=0, vmax=180)
    ax.set_title(meth, fontsize=8)
    ax.set_xlabel(r"$\theta_h$ (deg)")
    ax.set_xlim(-2, 92)
axes[0].set_ylabel(r"$\theta_d$ (deg)")
fig.colorbar(sc, ax=axes, label=r"$\phi_d$ (deg)", fraction=0.02, pad=0.01)
fig.suptitle("20 samples per strategy", fontsize=9, y=1.04)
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

# %% [markdown]
# **Fig. 3 as the paper draws it.** The paper's baseline for Cook-Torrance is the parameters
# Ngan et al. (2005) published, fitted to the real MERL files: $f_r = \rho_d/\pi + \rho_s
# F_S(F_0) D G / (4\cos\theta_i\cos\theta_o)$ with Beckmann $D$
# (`uvbrdf.library.published_fits`; read from `$UVBRDF_DATA_DIR/merl_fits/
# ngan2005_cook_torrance.csv`, only the rows flagged `ok`, the others being placeholder copies
# in the source; the table is not part of the project, and without it the figure shows the
# refit instead and says so). Below, every material in **one order** (by the univariate plain
# error), the **plain** error the paper reports on the left and the cosine-weighted one beside
# it, on a log axis. Each mark is one method; the bivariate *model* of Romeiro et al. 2008 (the
# whole table averaged over $\phi_d$: no sampling) is its own series.

# %%
from uvbrdf.library.published_fits import find_published_fits, read_published_fits  # noqa: E402

ngan_csv = find_published_fits()
NGAN = None
if ngan_csv is not None and MERL_LIKE:
    pub = read_published_fits(ngan_csv)
    idx_ngan = [lib.index(n) for n in pub.names if n in lib.names]
    keep = [i for i, n in enumerate(pub.names) if n in lib.names]
    ct_pub = baselines.CookTorranceFit(pub.rho_d[keep], pub.rho_s[keep],
                                       np.repeat(pub.F0[keep, None], 3, 1), pub.m[keep],
                                       np.zeros(len(keep)))
    one_ct = ct_pub.evaluator(lib.grid, rows=setup.rows)
    ev = []
    for j, i in enumerate(idx_ngan):
        est = np.zeros((lib.grid.size, 3), np.float32)
        est[setup.rows] = one_ct(j)
        ev.append(loo_errors.relative_errors(setup, est, i))
    NGAN = {"index": np.array(idx_ngan), "published": np.array(ev),
            "refit": np.stack([[res.per_material("cook-torrance", k)[i] for k in res.metrics]
                               for i in idx_ngan])}
    print(f"Ngan et al.'s published Cook-Torrance fits: {len(idx_ngan)} of {len(lib)} "
          f"materials have a valid fit ({ngan_csv.name})")
else:
    print("Ngan et al.'s published Cook-Torrance fits not found (needs "
          "$UVBRDF_DATA_DIR/merl_fits/ngan2005_cook_torrance.csv and a MERL-like library): "
          "the figure shows the refit to this library instead")

order = np.argsort(res.per_material("univariate", "plain"))
ct_err = {k: np.full(len(lib), np.nan) for k in res.metrics}
if NGAN is not None:
    for j, k in enumerate(res.metrics):
        ct_err[k][NGAN["index"]] = NGAN["published"][:, j]
    ct_label = f"Cook-Torrance, Ngan et al.'s published fit ({len(NGAN['index'])} materials)"
else:
    ct_err = {k: res.per_material("cook-torrance", k) for k in res.metrics}
    ct_label = "Cook-Torrance, refit to this library"
SERIES = [("bivariate", "bivariate sampling", "o"),
          ("isotropic", "isotropic sampling (Hui et al. 2016)", "s"),
          ("optimal", "optimal sampling", "D"),
          ("bivariate-model", "bivariate model (Romeiro et al. 2008)", "^")]
ypos = np.arange(len(lib))
fig, axes = plt.subplots(1, 2, figsize=(12, 17), sharey=True, layout="constrained")
for ax, k in zip(axes, ("plain", "cosine"), strict=True):
    uni = res.per_material("univariate", k)[order]
    ax.barh(ypos, uni, color=loo_result.STYLE["univariate"][0], height=0.7, alpha=0.55,
            label="univariate sampling (20 samples, this work)")
    ax.plot(res.per_material("dictionary-floor", k)[order], ypos, "|", color="k", ms=7,
            label="dictionary floor (whole table)")
    for m, lab_, mk in SERIES:
        ax.plot(res.per_material(m, k)[order], ypos, mk, ms=3.5, mfc="none",
                color=loo_result.STYLE[m][0], label=lab_)
    ax.plot(ct_err[k][order], ypos, "*", ms=6, color=loo_result.STYLE["cook-torrance"][0],
            label=ct_label)
    ax.axvline(1.0, color="0.4", lw=0.8, ls="--", label="predicting zero (error 1)")
    ax.set_xscale("log")
    ax.set_xlim(0.01, 30)
    ax.set_xlabel(f"relative BRDF error, {k}" + (" (the paper's metric)" if k == "plain"
                                                 else "-weighted"))
    ax.grid(axis="x", which="major", color="0.85", lw=0.6)
    ax.set_title(f"{k} error: median univariate {np.median(uni):.3f}", fontsize=9)
axes[0].set_yticks(ypos, [lib.names[i] for i in order], fontsize=7)
axes[0].set_ylim(len(lib) - 0.5, -0.5)
axes[0].set_ylabel("material (sorted by the univariate plain error)")
handles, labels_ = axes[1].get_legend_handles_labels()
fig.legend(handles, labels_, loc="outside lower center", ncol=4, fontsize=8)
fig.suptitle("Fig. 3: leave-one-out over the library, 5 trials per sampled method (errors "
             "above 30 drawn at the edge)", fontsize=10)
for ax in axes:
    for line in ax.lines:
        x = line.get_xdata()
        if len(x) == len(lib):
            line.set_xdata(np.clip(np.asarray(x, float), 0.011, 29))
plt.show()

# %% [markdown]
# The numbers behind the figure, on the materials with a valid published fit (medians, and the
# share of those materials on which univariate recovery from 20 samples has the smaller error
# than the published Cook-Torrance fit to the *whole* table):

# %%
sub = NGAN["index"] if NGAN is not None else np.arange(len(lib))
fig3 = {}
for k in ("plain", "cosine"):
    u_k = res.per_material("univariate", k)[sub]
    fig3[k] = {"univariate": float(np.median(u_k)),
               "cook-torrance": float(np.nanmedian(ct_err[k][sub])),
               "univariate < cook-torrance": float(np.mean(u_k < ct_err[k][sub]))}
    for m, _, _ in SERIES:
        fig3[k][m] = float(np.median(res.per_material(m, k)[sub]))
    print(f"{k:6s} medians on {len(sub)} materials: " + ", ".join(
        f"{m} {v:.3f}" for m, v in fig3[k].items() if m != "univariate < cook-torrance")
        + f"; univariate below Cook-Torrance on {fig3[k]['univariate < cook-torrance']:.0%}")

# %% [markdown]
# The same errors, each method sorted on its own (the curves the paper's Fig. 3 summarises by
# their means), in the headline and the plain metric:

# %%
fig, axes = plt.subplots(1, 2, figsize=(12, 4))
loo_result.figure_errors(res, "cosine", ax=axes[0])
loo_result.figure_errors(res, "plain", ax=axes[1])
axes[1].get_legend().remove()
plt.tight_layout()
plt.show()

# %%
display(Markdown(res.markdown()))
med = {m: {k: float(np.median(res.per_material(m, k))) for k in res.metrics} for m in res.methods}
alphas = {m: sorted({float(a) for a in res.alphas[m]}) for m in res.alphas}
print("cross-validated alpha per method:", alphas)

# %% [markdown]
# ### Cook-Torrance: Ngan et al.'s published fits beside the refit
#
# The published fits were made on the real MERL files with Ngan et al.'s own objective, the
# tables here are those of this library; §3's Cook-Torrance row is our refit of each table with
# the cosine-weighted objective (never worse than the published parameters in that objective,
# `tests/test_baselines.py`). Per material, on the materials with a valid published fit:

# %%
if NGAN is None:
    print("Ngan et al.'s published Cook-Torrance fits not found: panel skipped")
else:
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for ax, k in zip(axes, ("cosine", "plain"), strict=True):
        j = res.metrics.index(k)
        ax.scatter(NGAN["refit"][:, j], NGAN["published"][:, j], s=9, color="C5",
                   label="one material")
        lim = [min(NGAN["refit"][:, j].min(), NGAN["published"][:, j].min()) * 0.8,
               max(NGAN["refit"][:, j].max(), NGAN["published"][:, j].max()) * 1.2]
        ax.plot(lim, lim, color="0.5", lw=0.8, label="equal errors")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"refit to this library ({k} error)")
        ax.set_ylabel(f"Ngan et al. published ({k} error)")
        ax.set_title(f"{len(NGAN['index'])} materials with valid published fits", fontsize=8)
    axes[0].legend(fontsize=7)
    plt.tight_layout()
    plt.show()
    print("median errors, published / refit: " + ", ".join(
        f"{k} {np.median(NGAN['published'][:, j]):.3f} / {np.median(NGAN['refit'][:, j]):.3f}"
        for j, k in enumerate(res.metrics)))

# %% [markdown]
# ## 4. What made the difference: penalty, norm, sampling
#
# A straightforward implementation is the reference: Eq. (3) in plain space, nearest-bin
# sampling, $\alpha = 10^{-3}$ fixed. The table changes one thing at a time (5 trials,
# univariate and bivariate; the log row is the run of §3; isotropic for the reference only).
# The last column is the share of single trials that are worse than predicting zero (headline
# error > 1): the per-material error is the mean over trials, as in the paper, and these
# failures dominate it.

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

# %%
from uvbrdf.common.prose import say  # noqa: E402

amed = {label: {(m, k): float(np.median(r.per_material(m, k))) for m in r.methods
                for k in ("plain", "cosine")} for label, r in abl.items()}
REF, CV, COS, LOG = ("plain, alpha=1e-3 (reference)", "plain, alpha CV", "cosine, alpha CV",
                     "log, alpha CV (this chapter)")
afail = {label: float((r.errors["univariate"][:, :, r.metrics.index("cosine")] > 1).mean())
         for label, r in abl.items()}
say(rf"""
    Reading the table ({LIB}):

    * **The reference** gives median plain errors {amed[REF]['univariate', 'plain']:.3f} /
      {amed[REF]['bivariate', 'plain']:.3f} / {amed[REF]['isotropic', 'plain']:.3f}
      (univariate / bivariate / isotropic) and cosine-weighted
      {amed[REF]['univariate', 'cosine']:.3f} / {amed[REF]['bivariate', 'cosine']:.3f} /
      {amed[REF]['isotropic', 'cosine']:.3f}.
    * **The penalty** is the largest single change for univariate samples. Cross-validation
      picks $\alpha$ = {', '.join(f'{a:g}' for a in alphas['univariate'])} for univariate and
      {', '.join(f'{a:g}' for a in alphas['bivariate'])} for bivariate samples (plain NNLS:
      non-negativity alone already selects at most 20 atoms), which takes the univariate cosine
      error from {amed[REF]['univariate', 'cosine']:.3f} to {amed[CV]['univariate', 'cosine']:.3f}
      ({1 - amed[CV]['univariate', 'cosine'] / amed[REF]['univariate', 'cosine']:.0%} less). For
      hemisphere-isotropic samples it picks $\alpha$ =
      {', '.join(f'{a:g}' for a in alphas['isotropic'])} (§3), i.e. it shrinks towards zero:
      those samples rarely see the specular peak.
    * **The norm of the data term** matters little for univariate samples (all their weights
      are $\cos^2\theta_h$: cosine {amed[CV]['univariate', 'cosine']:.3f} in the plain norm,
      {amed[COS]['univariate', 'cosine']:.3f} in the cosine norm) but more for bivariate ones,
      where a few grazing samples with large values otherwise decide the fit: bivariate cosine
      {amed[CV]['bivariate', 'cosine']:.3f} -> {amed[COS]['bivariate', 'cosine']:.3f} (cosine
      norm) and {amed[LOG]['bivariate', 'cosine']:.3f} (log norm), and the plain errors drop
      (univariate {amed[CV]['univariate', 'plain']:.3f} -> {amed[LOG]['univariate', 'plain']:.3f},
      bivariate {amed[CV]['bivariate', 'plain']:.3f} -> {amed[LOG]['bivariate', 'plain']:.3f}).
      The log row is below the reference on every metric of both methods (asserted in §9).
    * **Trilinear reads** do not help (univariate cosine
      {amed['log, alpha CV, trilinear']['univariate', 'cosine']:.3f} against
      {amed[LOG]['univariate', 'cosine']:.3f}: interpolating a steep lobe between nodes blurs
      the samples that matter most); **unit-norm atoms** (an $\ell_1$ weighted by each atom's
      whole-table norm) leave the median about where it was
      ({amed['log, alpha CV, unit-norm atoms']['univariate', 'cosine']:.3f}) but cut the share
      of failed univariate trials from {afail[LOG]:.0%} to
      {afail['log, alpha CV, unit-norm atoms']:.0%}.

    What remains is a heavy tail: {afail[LOG]:.0%} of the univariate trials of §3 are worse than
    predicting zero, typically a shiny atom whose *unsampled* peak rides on a small coefficient
    fitted to the samples elsewhere. The per-material mean over trials, the paper's statistic,
    inherits these failures, which is why the means in §3 sit far above the medians.
    """)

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
ci, co = samples.bin_cosines(lib.grid)
light_off = [np.sin(np.radians(60)), 0.0, np.cos(np.radians(60))]
fig, axes = plt.subplots(len(show), 8, figsize=(10, 1.35 * len(show) + 0.4))
for r_i, name in enumerate(show):
    m = lib.index(name)
    allowed = np.arange(len(lib)) != m
    tabs = {"truth": lib.table[m]}
    for meth in ("univariate", "isotropic-grid"):
        S = sampling.sample(meth, lib.grid, 20, rng=1, valid=valid)
        fit = recover.recover(S, samples.measure(lib.table[m], S), lib.table, alpha=0.0,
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
SWEEP = ("univariate", "bivariate", "isotropic-grid")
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
    col, ls = loo_result.STYLE[m]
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
# Relative Gaussian noise $y_i(1+\sigma\varepsilon_i)$ on every sample (20 samples, **5 trials
# as in §3**, $\alpha$ cross-validated at each noise level). The noise-free point *is* the run
# of §3 (same draws, same seeds). The number of trials matters: the per-material error is the
# **mean over trials** (the paper's statistic), and whether a material's few trials include one
# of the rare failed trials (error > 1) moves its mean a lot, so medians over 2 and over 5
# trials differ, in either direction. The cell below
# measures that effect on §3's own trials, then draws the curve with the same 5 trials
# throughout.

# %%
trial_med = {}
for m in ("univariate", "bivariate"):
    e = res.errors[m][:, :, res.metrics.index("cosine")]
    trial_med[m] = (float(np.median(e[:, :2].mean(1))), float(np.median(e.mean(1))),
                    float(np.median(e)))
say("\n".join(
    f"* {m}: median over materials of the mean over the first 2 trials {v[0]:.3f}, over all 5 "
    f"{v[1]:.3f} ({'higher' if v[1] > v[0] else 'lower'} with 5 trials); median of single "
    f"trials {v[2]:.3f}" for m, v in trial_med.items()))

# %%
SIGMAS = (0.0, 0.05, 0.2)
NOISY = ("univariate", "bivariate")
noise = {0.0: res}
for sig in SIGMAS[1:]:
    noise[sig] = loo.leave_one_out(setup, methods=NOISY, trials=5, cv_trials=1, noise=sig,
                                   fit_space="log", baselines=False,
                                   metrics=("plain", "cosine"), progress=False)
ncurve = {m: np.array([np.median(noise[sig].per_material(m, "cosine")) for sig in SIGMAS])
          for m in NOISY}
fig, ax = plt.subplots(figsize=(5, 3))
for m in NOISY:
    col, ls = loo_result.STYLE[m]
    ax.plot(SIGMAS, ncurve[m], marker="o", color=col, ls=ls, label=m)
ax.set_xlabel(r"relative noise $\sigma$")
ax.set_ylabel("median cosine error")
ax.legend(fontsize=7)
plt.show()
print({m: [f"{v:.3f}" for v in ncurve[m]] for m in NOISY})

# %% [markdown]
# ## 8. Transfer: materials the dictionary never saw
#
# Everything above is measured inside one database: the held-out material's neighbours share
# its measurement set-up and, above all, its behaviour at grazing $\theta_d$, which univariate
# samples never see. The method's real use is on materials that are not in the dictionary's
# database. The **cross-library** evaluation (`uvbrdf.sampling.transfer.cross_library`,
# `uvbrdf loo --library A --targets B`) fixes a dictionary (one library) and recovers every
# material of another one from the same 20 samples per trial, 5 trials, log-space fit; the
# same code run as a leave-one-out over the dictionary itself (`in_database`) gives the
# in-database number beside it. Both directions between the MERL networks and the synthetic
# library are run.
#
# Two databases differ most where the samples do not look: an atom that matches the target's
# collocated slice can carry any grazing lobe. The recovery options of
# `uvbrdf.sampling.priors` control that extrapolation (each is `recover(..., prior=...)`; Eq. 3
# as written, `"none"`, stays the default reference):
#
# * `analytic` — only physically based atoms: a Lambertian term and GGX microfacet lobes
#   (Walter et al. 2007) at 10 roughnesses, each with Schlick's Fresnel at $F_0 = 1$ and at
#   $F_0 = 0$ (Schlick is linear in $F_0$, so the two span every $F_0$);
# * `hybrid` — dictionary and analytic atoms together;
# * `unseen-energy` — Eq. (3) with an $\ell_1$ weight per atom that grows with the share of its
#   cosine-weighted energy lying off the $\theta_h$ lines the samples lie on,
#   $w_j = \min\{(r_j/\tilde r)^p, w_{\max}\}$, $r_j = \lVert W D_j\rVert/\lVert W P D_j\rVert$:
#   the penalty charges energy put where nothing was measured;
# * `robust` — `hybrid` with those weights;
# * `gated` — Eq. (3), unless its recovered energy exceeds a gate times `robust`'s; then
#   `robust`;
# * `fit` — what Sec. 3.1 suggests: the univariate slice identifies an analytic model, so fit
#   one and let physics extrapolate. A Lambertian term plus one or two GGX lobes (Smith
#   shadowing) with Schlick's Fresnel, $f = k_d/\pi + \sum_l F_l(\theta_d) D_{\alpha_l} G_1 G_1 /
#   (4\cos\theta_i\cos\theta_o)$, where at $\theta_d = 0$ the lobe amplitude is $F_0$ (the
#   paper's Eq. 1 reduction), fitted by Gauss-Newton steps on
#   $\sum_i(\ln(1+\kappa_i y_i) - \ln(1+\kappa_i f_i))^2$ with an exhaustive search of the
#   roughnesses; one lobe or two is decided per material by a 5-fold held-out error on its own
#   samples, and the grazing rise $F_l = a_l[1 + \gamma(1/F_0 - 1)(1-\cos\theta_d)^5]$
#   ($\gamma = 0$: $F = F_0$ everywhere; $\gamma = 1$: Schlick with unit coverage) is a parameter;
# * `select` — an ensemble: per material and trial, whichever of Eq. (3), `robust` and `fit`
#   has the smallest 5-fold held-out log error on the samples themselves.
#
# **How the parameters are chosen.** The options' parameters (the weighted penalty and the
# weights' exponent, the gate, $\gamma$ and the lobe count) are never tuned on the runs they
# are reported on: `transfer.choose_parameters` scores a small grid per option on a *declared
# half* of each direction's targets (even positions of the target list; draws of their own
# seed), keeps the best median, and the tables below report the other half and all targets.
#
# The 2 directions x 6 methods x 8 options x 5 trials (plus the in-database runs) take minutes,
# so this section reads them from `benchmarks/results/transfer.json`, which
# `benchmarks/transfer.py` writes (re-run it to regenerate; the cell prints the file's own
# configuration). `fit` and `select` (several refits each) run on the two univariate methods.

# %%
import json  # noqa: E402
from pathlib import Path  # noqa: E402

from uvbrdf.sampling import priors  # noqa: E402
from uvbrdf.sampling.transfer import transfer_table  # noqa: E402

TRANSFER_JSON = next((p for p in (Path("../benchmarks/results/transfer.json"),
                                  Path("benchmarks/results/transfer.json")) if p.is_file()), None)
assert TRANSFER_JSON is not None, "no benchmarks/results/transfer.json: run benchmarks/transfer.py"
tr = json.loads(TRANSFER_JSON.read_text())


def _result(d, rows=None):
    idx = slice(None) if rows is None else np.asarray(rows)
    return loo_result.LooResult(tuple(np.asarray(d["names"])[idx]), tuple(d["metrics"]),
                                {k: np.asarray(v)[idx] for k, v in d["errors"].items()}, {},
                                d["config"], d["timings"])


DIRS = list(tr["runs"])
XR = {k: _result(v["cross"]) for k, v in tr["runs"].items()}
IN = {k: _result(v["in_db"]) for k, v in tr["runs"].items()}
XR_REPORT = {k: _result(v["cross"], v["split"]["report"]) for k, v in tr["runs"].items()}
XR_CHOOSE = {k: _result(v["cross"], v["split"]["choose"]) for k, v in tr["runs"].items()}
print(f"{TRANSFER_JSON.name}: grid {tr['grid']}, {tr['samples']} samples, {tr['trials']} "
      f"trials, {tr['fit_space']} fit, alpha {tr['alpha']}; directions {DIRS}")
print(f"whole benchmark {tr['whole_benchmark']['cpu_seconds']:.0f} s CPU, "
      f"{tr['whole_benchmark']['seconds']:.0f} s wall (1-min load {tr['load_average_1min']}); "
      f"the univariate leave-one-out timed in the same run: "
      f"{tr['reference_loo_univariate']['cpu_seconds']} s CPU")
for k in DIRS:
    ch = tr["runs"][k]["choice"]
    chosen = {kk: v for kk, v in ch["params"].items() if kk not in ("members", "folds", "cap")}
    print(f"{k}: parameters chosen on {ch['on']} ({len(ch['materials'])} of "
          f"{len(XR[k].names)} targets, seed {ch['seed']}): {chosen}")

# %% [markdown]
# The choice itself, per option: each candidate's median cosine error on the choice half.

# %%
for k in DIRS:
    for st in tr["runs"][k]["choice"]["stages"]:
        cells = ", ".join(f"{c} {s:.3f}" for c, s in zip(st["candidates"], st["scores"],
                                                          strict=True))
        print(f"{k} / {st['option']}: {cells} -> {st['chosen']}")

# %% [markdown]
# **Per method**, Eq. (3) in-database against cross-library (median cosine error over
# targets; in brackets the share of single trials worse than predicting zero). The harness
# uses one fixed penalty, $\alpha = 0$ (what cross-validation picks for every method but
# hemisphere-isotropic sampling, §3): the *isotropic* row is therefore not §3's number — its
# samples rarely see the peak and need the large cross-validated $\alpha$. The two floors are
# the best whole-table fits of each target by the dictionary's atoms, and by the dictionary's
# atoms together with the analytic atoms: no recovery over those atoms can do better.

# %%
FLOORS = ["dictionary-floor", "dictionary+analytic-floor"]
cols = {}
for k in DIRS:
    dname = IN[k].config["dictionary"]
    cols[f"in-db {dname}"] = IN[k]
    cols[k] = XR[k]
display(Markdown(transfer_table(cols, rows=list(FIG3) + FLOORS + ["cook-torrance"])))

# %% [markdown]
# **Per option**, univariate samples (the same statistic): in-database, cross-library on all
# targets, and on the *report half* alone (the targets the parameters were not chosen on);
# plain-metric medians below.

# %%
OPTS = [f"univariate+{p}" if p != "none" else "univariate" for p in tr["priors"]]
cols_h = {}
for k in DIRS:
    cols_h[f"in-db {IN[k].config['dictionary']}"] = IN[k]
    cols_h[k] = XR[k]
    cols_h[f"{k} (report half)"] = XR_REPORT[k]
display(Markdown(transfer_table(cols_h, rows=OPTS + FLOORS)))
display(Markdown(transfer_table(cols, "plain", rows=OPTS)))
tmed = {(c, m): float(np.median(r.per_material(m, "cosine"))) for c, r in cols_h.items()
        for m in OPTS + FLOORS if m in r.errors}
tfail = {(c, m): float((r.errors[m][:, :, r.metrics.index("cosine")] > 1).mean())
         for c, r in cols_h.items() for m in OPTS if m in r.errors}

# %% [markdown]
# **The ceiling.** The target for the synthetic dictionary is 1.3 x its in-database Eq. (3)
# median. Whatever a recovery does with 20 samples, its estimate is a non-negative
# combination of the dictionary's atoms (and, for the hybrid options, of the analytic atoms);
# the floors above are the best such combinations fitted to the *whole* target table. If the
# floor on the MERL targets already exceeds the target, no recovery over that dictionary can
# meet it:

# %%
k_sm = next((k for k in DIRS if k.startswith("synthetic")), None)
if k_sm is not None:
    c_in_sm = f"in-db {IN[k_sm].config['dictionary']}"
    target_sm = 1.3 * tmed[(c_in_sm, "univariate")]
    fl_d, fl_da = tmed[(k_sm, "dictionary-floor")], tmed[(k_sm, "dictionary+analytic-floor")]
    best_opt = min(OPTS, key=lambda m: tmed[(k_sm, m)])
    print(f"{k_sm}: target 1.3 x {tmed[(c_in_sm, 'univariate')]:.3f} = {target_sm:.3f}; "
          f"floor of the dictionary {fl_d:.3f}, of dictionary + analytic atoms {fl_da:.3f}; "
          f"best option {best_opt} {tmed[(k_sm, best_opt)]:.3f}")

# %% [markdown]
# **Where it breaks.** The worst targets of Eq. (3) in each direction: the target's collocated
# slice with the recovery from one trial (Eq. 3, `robust` and `fit` with the parameters
# chosen above), and the grazing corner ($\theta_d$ profile at the specular peak,
# $\theta_h = 0$) where the recovered combination departs from the target. The priors are not
# free: on the slice itself `robust` fits the samples less closely, because its penalty
# charges every atom whose energy lies off the measured slice, and `fit` can only follow what
# one or two microfacet lobes can draw.

# %%
if LIB != "merl-nbrdf":
    print("the pictures need the merl-nbrdf library (merl_nbrdf.zip): skipped")
else:
    syn = load_library("synthetic", RES, progress=False)
    libs = {"merl-nbrdf": lib, "synthetic": syn}
    fig, axes = plt.subplots(2 * len(DIRS), 3, figsize=(11, 5.0 * len(DIRS)))
    th_n = np.degrees(lib.grid.theta_h_nodes())
    td_n = np.degrees(lib.grid.theta_d_nodes())
    uni_i = lib.grid.univariate_indices()
    peak = lib.grid.flat_index(0, np.arange(lib.grid.n_theta_d), 0)
    STYLE = {"none": ("C3", "Eq. (3)"), "robust": ("C2", "robust"), "fit": ("C0", "fit")}
    for d, k in enumerate(DIRS):
        dlib = libs[IN[k].config["dictionary"]]
        tlib = libs[XR[k].config["targets"]]
        pp = priors.PriorParams(**{**tr["runs"][k]["choice"]["params"],
                                   "members": tuple(tr["runs"][k]["choice"]["params"]
                                                    ["members"])})
        worst = np.argsort(XR[k].per_material("univariate", "cosine"))[::-1][:3]
        for j, ti in enumerate(worst):
            name = XR[k].names[ti]
            truth = tlib.table[tlib.index(name)]
            S = sampling.univariate(lib.grid, 20, rng=np.random.default_rng(3), valid=valid)
            yv = samples.measure(truth, S)
            ests = {p: recover.recover(S, yv, dlib.table, alpha=0.0, space="log", prior=p,
                                       params=pp) for p in STYLE}
            ests = {p: (r.table(dlib.table) if r.atoms is not None
                        else recover.reconstruct(r.coef, dlib.table)) for p, r in ests.items()}
            ax = axes[2 * d, j]
            ax.semilogy(th_n, np.maximum(truth[uni_i, 1], 1e-4), "k", lw=1.5, label="target")
            for p, (col, lab) in STYLE.items():
                ax.semilogy(th_n, np.maximum(ests[p][uni_i, 1], 1e-4), color=col, lw=1,
                            label=lab)
            ax.plot(np.degrees(S.theta_h), yv[:, 1], "o", ms=3, color="k")
            ax.set_title(f"{k}\n{name}: collocated slice", fontsize=8)
            ax.set_xlabel(r"$\theta_h$ (deg)")
            ax.set_ylabel("green BRDF (1/sr)")
            ax = axes[2 * d + 1, j]
            ax.semilogy(td_n, np.maximum(truth[peak, 1], 1e-4), "k", lw=1.5, label="target")
            for p, (col, lab) in STYLE.items():
                ax.semilogy(td_n, np.maximum(ests[p][peak, 1], 1e-4), color=col, lw=1,
                            label=lab)
            ax.axvspan(70, 90, color="0.9")
            ax.set_title(r"grazing corner: $\theta_h = 0$, $\phi_d = 0$", fontsize=8)
            ax.set_xlabel(r"$\theta_d$ (deg; grey: $\geq 70$)")
            ax.set_ylabel("green BRDF (1/sr)")
        axes[2 * d, 0].legend(fontsize=7)
    plt.tight_layout()
    plt.show()

# %% [markdown]
# **Which option to use.** The same declared split decides between the options: per direction,
# the option with the lowest median on the choice half (`transfer.recommend`), reported on the
# report half it never saw, beside Eq. (3) there and beside the in-database numbers.

# %%
from uvbrdf.sampling.transfer import recommend  # noqa: E402

REC = {}
for k in DIRS:
    best, s_choose = recommend(XR[k], tr["runs"][k]["split"]["choose"])
    key = "univariate" if best == "none" else f"univariate+{best}"
    REC[k] = key
    c_in = f"in-db {IN[k].config['dictionary']}"
    rep = f"{k} (report half)"
    print(f"{k}: chosen {best!r} (choice half {s_choose:.3f}); report half {tmed[(rep, key)]:.3f}"
          f" vs Eq. (3) {tmed[(rep, 'univariate')]:.3f}; all targets {tmed[(k, key)]:.3f} "
          f"({100 * tfail[(k, key)]:.1f} % of trials worse than zero); in-database "
          f"{tmed[(c_in, key)]:.3f} vs Eq. (3) {tmed[(c_in, 'univariate')]:.3f}")

# %% [markdown]
# **Reading.** From the MERL dictionary to the synthetic materials, Eq. (3)'s univariate median
# rises well above its in-database value and many trials are worse than predicting zero,
# although the floors show that the atoms *can* represent the targets: the samples do not pick
# the right combination, and the pictures show why — the recovered combination follows the
# collocated slice and departs by orders of magnitude towards grazing $\theta_d$. In that
# direction the analytic fit of Sec. 3.1 is the clear winner: the synthetic materials are
# microfacet lobes with Schlick's Fresnel, and the choice half picks the full Schlick rise
# ($\gamma = 1$), which the samples alone could never reveal; on the report half it holds the
# same level. `robust` and `analytic` there remove every failed trial at a higher median.
#
# From the synthetic dictionary to the MERL networks no option comes near the in-database
# level, and none can: the dictionary's floor and even the floor of the dictionary with the
# analytic atoms are above 1.3 x the in-database median (the ceiling cell above), because the
# synthetic library is an unrealistically redundant set of analytic materials (its own floor is
# near zero) that does not span MERL's lobes. Nor does the choice between options carry over
# from one half of the MERL targets to the other: the option that is best on the choice half
# is no better than Eq. (3) on the report half (the cell above), where all options lie within
# a few hundredths of each other. The choice half there picks no Fresnel rise
# ($\gamma = 0$): MERL's measured grazing corner is nothing like a Schlick rise with unit
# coverage, which is also why the $\gamma = 1$ fit chosen for synthetic targets fails badly
# *inside* MERL. The grazing behaviour is a property of the database, not of the samples; a
# declared half of foreign materials is what decides it.
#
# In-database, Eq. (3) remains the best option on MERL (every prior costs accuracy there), so it
# stays the default; the options are for materials from elsewhere, chosen as above. They are
# made for univariate samples: with bivariate or isotropic samples Eq. (3) (with a
# cross-validated penalty, §3) remains the better choice. The plain-metric rows show the limit
# of any univariate method: synthetic atoms carry grazing values far below or above MERL's, and
# nothing measured at $\theta_d = 0$ says which.

# %% [markdown]
# **A harder stand-in for unseen materials: leave-one-cluster-out.** A leave-one-out inside
# MERL keeps each material's near twins in the dictionary (the same phenolic in another
# pigment, the same metallic paint in another colour), and they share its grazing behaviour.
# A material from another lab has no twin. Holding out a material's whole *family*
# (`transfer.leave_one_cluster_out`; MERL's families by name, `uvbrdf.sampling.clusters`:
# metals, metallic paints, phenolics and acrylics, plastics, fabrics, woods, paints, rubbers,
# and the stones and ceramics that fit none) makes the recovery extrapolate from other
# families, as it must for a material nobody put in the dictionary. The same run chooses,
# without looking at any target, the option to use: the one with the fewest trials worse than
# predicting zero and then the lowest median (`transfer.recommend_option`). The candidate
# `safe` is a weighted mean of Eq. (3), `fit` and `robust`, each with its recovered
# cosine-weighted energy capped at a gate times that of the least energetic of the three (a
# recovery that explodes at grazing $\theta_d$, where no sample constrains it, is pulled back
# to the most conservative member's energy). Each member's share is set per recovery by its
# 5-fold held-out error $h_m$ on the recovery's own samples (the check `select` uses):
# $w_m \propto \max(h_m, h_{\min})^{-\kappa}$, the forecast-combination weights of Stock and
# Watson (2004), equal thirds at $\kappa = 0$ and Bates and Granger's (1969) inverse squared
# errors at $\kappa = 1$ ($h_{\min}$: an RMS log residual of 1 %, below which a member fits its
# samples). A recovery whose dictionary span predicts its held-out samples keeps most of
# Eq. (3); one whose samples Eq. (3) does not fit moves to `fit` and `robust`. The gate and
# $\kappa$ are chosen by a declared rule
# (`transfer.choose_safe_candidate`: among the candidates with at most 0.5 % of
# leave-one-cluster-out trials worse than zero, the lowest in-database median), on draws of
# their own seed; the other parameters stay at their defaults.

# %%
UN = tr["unseen"]
UN_IN, UN_LO, UN_X = (_result(UN[k]) for k in ("in_db", "loco", "cross"))
UN_REC = UN["recommended"]
UN_KEY = "univariate" if UN_REC["option"] == "none" else f"univariate+{UN_REC['option']}"
UN_D = UN_IN.config["dictionary"]
UN_COLS = {f"in-db {UN_D}": UN_IN, f"leave-one-cluster-out {UN_D}": UN_LO,
           f"{UN_D} -> {UN_X.config['targets']}": UN_X}
print(f"clusters: {len(set(UN_LO.config['clusters']))} ({UN_LO.config['clustering']}); safe's "
      f"parameters chosen on {UN['choice']['on']} (seed {UN['choice']['seed']}): "
      f"{UN['choice']['stages'][-1]['chosen']}")
UN_ST = UN["choice"]["stages"][-1]
UN_GATE = UN_ST["chosen"]["safe_gate"]
print(f"choice draws, gate {UN_GATE}: " + "; ".join(
    f"kappa {c['safe_power']:g}: leave-one-cluster-out {100 * f:.1f} % worse than zero, "
    f"in-database median {i:.3f}" for c, f, i in zip(UN_ST["candidates"],
                                                     UN_ST["worse_than_zero"],
                                                     UN_ST["in_database"], strict=True)
    if c["safe_gate"] == UN_GATE))
print(UN_REC["line"])
display(Markdown(transfer_table(UN_COLS, rows=[f"univariate+{p}" if p != "none" else
                                               "univariate" for p in UN_REC["scores"]]
                                + FLOORS)))
un_med = {(c, m): float(np.median(r.per_material(m, "cosine"))) for c, r in UN_COLS.items()
          for m in r.errors}
un_fail = {(c, m): float((r.errors[m][:, :, r.metrics.index("cosine")] > 1).mean())
           for c, r in UN_COLS.items() for m in r.errors}
UN_C_IN, UN_C_LO = list(UN_COLS)[:2]
un_eq3 = un_med[(UN_C_IN, "univariate")]
print(f"recommended {UN_REC['option']}: leave-one-cluster-out {un_med[(UN_C_LO, UN_KEY)]:.3f} "
      f"= {un_med[(UN_C_LO, UN_KEY)] / un_eq3:.2f} x the in-database Eq. (3) median {un_eq3:.3f}"
      f" ({100 * un_fail[(UN_C_LO, UN_KEY)]:.1f} % of trials worse than zero); in-database "
      f"{un_med[(UN_C_IN, UN_KEY)]:.3f} = {un_med[(UN_C_IN, UN_KEY)] / un_eq3:.2f} x Eq. (3) "
      f"({100 * un_fail[(UN_C_IN, UN_KEY)]:.1f} %)")

# %% [markdown]
# **Where the error lives.** Univariate samples all lie at $\theta_d \approx 0$, so
# everything else, the rise towards grazing $\theta_d$ included, comes from the prior. The
# cosine error splits over bands of $\theta_d$ as $e^2 = \sum_b e_b^2$ (`uvbrdf.sampling.
# bands`, from per-band Gram matrices): below, the median $e_b$ per band, in-database and
# leave-one-cluster-out, for Eq. (3), the analytic fit and the recommended option, the median
# error of the bands at $\theta_d \geq 60°$ together, $\sqrt{\sum_{b \geq 60°} e_b^2}$, and
# the median share of $e^2$ that lies there.

# %%
UN_EDGES = UN_LO.config["theta_d_bands"]["edges_deg"]
UN_BANDS = [f"{a:.0f}-{b:.0f}" for a, b in zip(UN_EDGES[:-1], UN_EDGES[1:], strict=True)]
UN_SHOW = list(dict.fromkeys(["univariate", "univariate+fit", UN_KEY]))
un_band, un_graze, un_hi = {}, {}, {}
for c, r in ((UN_C_IN, UN_IN), (UN_C_LO, UN_LO)):
    for m in UN_SHOW:
        e2 = (np.asarray(r.config["theta_d_bands"]["errors"][m]) ** 2).mean(axis=1)  # (M, B)
        un_band[(c, m)] = np.median(np.sqrt(e2), axis=0)
        hi = np.asarray(UN_EDGES[:-1]) >= 60
        un_graze[(c, m)] = float(np.median(e2[:, hi].sum(1) / np.maximum(e2.sum(1), 1e-300)))
        un_hi[(c, m)] = float(np.median(np.sqrt(e2[:, hi].sum(1))))
rows_b = ["| run | option | " + " | ".join(f"$\\theta_d$ {b}°" for b in UN_BANDS)
          + " | all of $\\geq 60°$ | share of $e^2$ there |", "|---" * (4 + len(UN_BANDS)) + "|"]
for (c, m), v in un_band.items():
    rows_b.append(f"| {c} | {m} | " + " | ".join(f"{x:.3f}" for x in v)
                  + f" | {un_hi[(c, m)]:.3f} | {100 * un_graze[(c, m)]:.0f} % |")
display(Markdown("\n".join(rows_b)))
fig, axes = plt.subplots(1, 2, figsize=(10, 3.0), sharey=True)
xb = np.arange(len(UN_BANDS))
for ax, c in zip(axes, (UN_C_IN, UN_C_LO), strict=True):
    for j, m in enumerate(UN_SHOW):
        ax.bar(xb + (j - 1) * 0.27, un_band[(c, m)], 0.27, label=m)
    ax.set_xticks(xb, UN_BANDS)
    ax.set_xlabel(r"$\theta_d$ band (deg)")
    ax.set_title(c, fontsize=9)
axes[0].set_ylabel(r"median band error $e_b$ (relative, cosine-weighted)")
axes[0].legend(fontsize=7)
plt.tight_layout()
plt.show()

# %% [markdown]
# **What the recommended option gives up at home.** In-database, on the materials where it is
# worse than Eq. (3) (mean over trials), the share of its excess squared error
# $\sum_b (e_b^2 - e_{b,\mathrm{Eq.3}}^2)$ that lies in each band; and, per band, the median
# over trials of the recovered energy over the material's, $\lVert W_b D\hat{\mathbf c}\rVert
# / \lVert W_b \rho\rVert$ (`bands.band_energy_ratios`; below 1: the band is drawn too low),
# for each member of the mean and for the mean itself:

# %%
un_e2 = {m: (np.asarray(UN_IN.config["theta_d_bands"]["errors"][m]) ** 2).mean(axis=1)
         for m in ("univariate", UN_KEY)}
un_worse = np.sqrt(un_e2[UN_KEY].sum(1)) > np.sqrt(un_e2["univariate"].sum(1))
un_excess = (un_e2[UN_KEY] - un_e2["univariate"])[un_worse].sum(0)
un_excess_share = un_excess / un_excess.sum()
un_excess_hi = float(un_excess_share[np.asarray(UN_EDGES[:-1]) >= 60].sum())
print(f"{UN_KEY} worse than Eq. (3) in-database on {un_worse.sum()} of {un_worse.size} "
      "materials; share of the excess squared error per band: "
      + ", ".join(f"{b}° {100 * x:.0f} %" for b, x in zip(UN_BANDS, un_excess_share,
                                                        strict=True))
      + f"; at theta_d >= 60°: {100 * un_excess_hi:.0f} %")
UN_MEMBERS = [m for m in ("univariate", "univariate+fit", "univariate+robust", UN_KEY)
              if m in UN_IN.config["theta_d_bands"]["energy_ratios"]]
un_ratio = {m: np.nanmedian(np.asarray(UN_IN.config["theta_d_bands"]["energy_ratios"][m]),
                            axis=(0, 1)) for m in UN_MEMBERS}
display(Markdown("\n".join(
    ["| in-database option | " + " | ".join(f"$\\theta_d$ {b}°" for b in UN_BANDS) + " |",
     "|---" * (1 + len(UN_BANDS)) + "|"]
    + [f"| {m} | " + " | ".join(f"{x:.2f}" for x in un_ratio[m]) + " |" for m in UN_MEMBERS])))

# %% [markdown]
# **Reading.** Holding out the family costs Eq. (3) what the cross-library runs cost it: its median
# rises and many more trials become worse than predicting zero, while the analytic fit, which does
# not use the dictionary, keeps its level exactly. The recommended option comes from this run alone;
# the cells above give its median relative to the in-database Eq. (3) and its share of failed
# trials, both in-database and out of family. The bands say why: at $\theta_d < 40°$ every option is
# within a few hundredths, and most of the squared error sits at $\theta_d \geq 60°$, where the
# samples say nothing. That is also where holding out the family hurts Eq. (3) most (its bands at
# $\theta_d \geq 60°$ grow, the others barely move): its out-of-family atoms extrapolate the grazing
# corner from other families. Capping each member's energy at the least energetic member's and
# averaging is what lowers those bands, in-database and out of family. It is also where the option
# loses against Eq. (3) at home (the cells above): in-database a material's near twins carry its
# grazing rise, which the analytic members (`fit`, and `robust` whose weights charge grazing energy)
# draw far too low (their energy ratios at $\theta_d \geq 60°$), so the mean and the cap pull the
# rise down. The held-out weights recover part of it: where Eq. (3)'s span predicts the held-out
# samples it keeps more of its share, and the larger gate this allows stays safe out of family (the
# choice line of the cluster run above: at the chosen gate, equal thirds leave more trials worse
# than zero). A cap per band does not help: in the grazing bands the least energetic member is an
# analytic one, below the measured rise, so a per-band reference caps Eq. (3) hardest exactly where
# its twins make it right. Putting the rise back into the fit itself does not help on MERL either:
# with the Schlick rise of the `fit` option ($\gamma > 0$) the fitted lobe amplitude is a poor $F_0$
# and the rise overshoots, and one per-$\theta_d$ gain learnt from the dictionary's fits in the
# other families cannot serve metals and dielectrics at once (it trades the median for failed
# trials).

# %% [markdown]
# ## 9. The claims, as measured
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
    "the noise-free point of §7 is §3's median (same trials)":
        all(ncurve[m][0] == med[m]["cosine"] for m in NOISY),
}
XDIR = {k: (f"in-db {IN[k].config['dictionary']}", k) for k in DIRS}
for k, (c_in, c_x) in XDIR.items():
    rep, rec = f"{k} (report half)", REC[k]
    claims[f"{k}: Eq. (3) degrades out of its database (cosine median)"] = (
        tmed[(c_x, "univariate")] > tmed[(c_in, "univariate")])
    claims[f"{k}: the option chosen on the choice half ({rec}) beats Eq. (3) on the report "
           "half"] = tmed[(rep, rec)] < tmed[(rep, "univariate")]
    claims[f"{k}: {rec} within 1.3x of the in-database Eq. (3) median"] = (
        tmed[(c_x, rec)] < 1.3 * tmed[(c_in, "univariate")])
    claims[f"{k}: {rec}, no trial worse than predicting zero"] = tfail[(c_x, rec)] == 0.0
    claims[f"{k}: in-database, Eq. (3) is the best of the options (cosine median)"] = (
        tmed[(c_in, "univariate")] <= min(tmed[(c_in, o)] for o in OPTS))
    claims[f"{k}: robust, no trial worse than predicting zero"] = (
        tfail[(c_x, "univariate+robust")] == 0.0)
    claims[f"{k}: robust beats Eq. (3) on the cross-library median"] = (
        tmed[(c_x, "univariate+robust")] < tmed[(c_x, "univariate")])
    claims[f"{k}: the dictionary + analytic floor is below 1.3x the in-database Eq. (3) "
           "median (the target is reachable at all)"] = (
        tmed[(c_x, "dictionary+analytic-floor")] < 1.3 * tmed[(c_in, "univariate")])
    claims[f"{k}: the options' parameters were chosen on the declared choice half"] = (
        tr["runs"][k]["choice"]["on"] == "split"
        and tr["runs"][k]["choice"]["materials"]
        == [XR[k].names[i] for i in tr["runs"][k]["split"]["choose"]])
claims[f"leave-one-cluster-out {UN_D}: Eq. (3) degrades out of family"] = (
    un_med[(UN_C_LO, "univariate")] > un_eq3)
claims[f"leave-one-cluster-out {UN_D}: the recommended {UN_KEY} <= 1.3x the in-database Eq. (3) "
       "median"] = un_med[(UN_C_LO, UN_KEY)] <= 1.3 * un_eq3
claims[f"leave-one-cluster-out {UN_D}: {UN_KEY}, no trial worse than predicting zero"] = (
    un_fail[(UN_C_LO, UN_KEY)] == 0.0)
claims[f"in-database {UN_D}: {UN_KEY} within 10 % of Eq. (3)'s median"] = (
    un_med[(UN_C_IN, UN_KEY)] <= 1.1 * un_eq3)
claims[f"in-database {UN_D}: most of {UN_KEY}'s excess over Eq. (3) at theta_d >= 60 deg"] = (
    un_excess_hi > 0.5)
UN_HI = np.asarray(UN_EDGES[:-1]) >= 60
UN_LOW = f"in-database {UN_D}: fit and robust draw theta_d >= 60 deg too low, Eq. (3) does not"
claims[UN_LOW] = (
    all(un_ratio[m][UN_HI].max() < 0.7 for m in ("univariate+fit", "univariate+robust"))
    and bool(np.all(np.abs(un_ratio["univariate"][UN_HI] - 1) < 0.25)))
claims[f"leave-one-cluster-out {UN_D}: most of Eq. (3)'s squared error at theta_d >= 60 deg"] = (
    un_graze[(UN_C_LO, "univariate")] > 0.5)
claims[f"leave-one-cluster-out {UN_D}: {UN_KEY} lowers Eq. (3)'s error at theta_d >= 60 deg"] = (
    un_hi[(UN_C_LO, UN_KEY)] < un_hi[(UN_C_LO, "univariate")])
display(Markdown("\n".join(["| claim | holds |", "|---|---|"]
                           + [f"| {k} | {'yes' if v else 'NO'} |" for k, v in claims.items()])))
print(f"median cosine errors: univariate {u:.3f}, stratified {us:.3f}, bivariate {b:.3f}, "
      f"isotropic {iso:.3f}, isotropic-grid {isog:.3f}, optimal {opt:.3f}, "
      f"Cook-Torrance {ct_:.3f}, floor {fl:.3f}")

# %%
say(f"""
    Fig. 3's comparison on the {len(sub)} materials with a valid published Cook-Torrance fit
    ({'Ngan et al.' if NGAN is not None else 'refit'}): univariate median plain error
    {fig3['plain']['univariate']:.3f} against {fig3['plain']['cook-torrance']:.3f}, cosine
    {fig3['cosine']['univariate']:.3f} against {fig3['cosine']['cook-torrance']:.3f}; univariate
    is below the fit on {fig3['plain']['univariate < cook-torrance']:.0%} (plain) and
    {fig3['cosine']['univariate < cook-torrance']:.0%} (cosine) of them. Against the refit to
    this library (all {len(lib)} materials, cosine median {ct_:.3f}) univariate's
    {u:.3f} is {u / ct_:.2f}x. Share of materials on which univariate beats bivariate samples,
    per budget: {', '.join(f'{b_} samples {w_:.0%}' for b_, w_ in zip(BUDGETS, wins,
                                                                    strict=True))}.
    """)

# %% [markdown]
# **Reading.** On the headline metric, 20 random univariate samples with the dictionary prior
# recover the whole BRDF of a held-out MERL material to a median error well below predicting zero
# and far below hemisphere-isotropic sampling, but they do **not** beat the Cook-Torrance fit to
# the *entire* table on the cosine median (they come within the stated factor) — they do beat it
# in the plain and log metrics, and a stratified univariate draw (what a flash photo of a flat
# sample gives) beats it on the cosine metric too. Against the paper's own baseline, Ngan et al.'s
# published fits, univariate recovery is better on the plain median (the numbers above). At 20
# samples bivariate samples are better than univariate ones for most materials; univariate
# sampling wins on the median only at the smallest budget (the shares per budget above), and its
# gains saturate at the univariate limit as the Remark says, while bivariate and bin-uniform
# isotropic samples keep improving. The dictionary-optimised set is the best sampled method by a
# wide margin — its samples cluster at the specular peak across all $\theta_d$ (§1): where the
# samples go matters more than how many dimensions they span. The paper's "Hui et al. [13] is best
# on average" reproduces only with isotropic samples drawn uniformly over the table's bins, not
# over the hemisphere.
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
    # better than a straightforward implementation of Eq. 3 (plain-space fit, fixed alpha):
    # the reference row of §4, measured in the same run
    assert all(med[m][k] < amed[REF][m, k] for m in ("univariate", "bivariate")
               for k in ("plain", "cosine")), (med, amed[REF])
    assert med["isotropic"]["cosine"] < amed[REF]["isotropic", "cosine"]
    # the grazing corner (a small share of the bins) dominates the plain norm and much less
    # the cosine-weighted one
    assert np.median(share_plain) > 0.8 and np.median(share_cos) < 0.5 and grazing.mean() < 0.2
    # Fig. 3 against the paper's baseline: univariate below Ngan et al.'s published fits on
    # the plain median, and on more than half of the materials with a valid fit
    if NGAN is not None:
        assert fig3["plain"]["univariate"] < fig3["plain"]["cook-torrance"], fig3
        assert fig3["plain"]["univariate < cook-torrance"] > 0.5, fig3
# transfer (from the benchmark's results, both directions)
assert claims["the noise-free point of §7 is §3's median (same trials)"]
for k in DIRS:
    c_in, c_x = XDIR[k]
    assert claims[f"{k}: the options' parameters were chosen on the declared choice half"]
    assert claims[f"{k}: Eq. (3) degrades out of its database (cosine median)"]
    assert claims[f"{k}: robust beats Eq. (3) on the cross-library median"]
    # failed trials: none or nearly none with robust (Eq. 3: 5-20 %)
    assert tfail[(c_x, "univariate+robust")] < min(0.01, tfail[(c_x, "univariate")])
k_ms = next(k for k in DIRS if k.startswith("merl-nbrdf"))
assert claims[f"{k_ms}: the option chosen on the choice half ({REC[k_ms]}) beats Eq. (3) on "
              "the report half"]
assert claims[f"{k_ms}: {REC[k_ms]} within 1.3x of the in-database Eq. (3) median"]
assert claims[f"{k_ms}: robust, no trial worse than predicting zero"]
# synthetic -> MERL: out of reach for any recovery over these atoms, and this is why
assert not claims[f"{k_sm}: the dictionary + analytic floor is below 1.3x the in-database "
                  "Eq. (3) median (the target is reachable at all)"]
assert tmed[(k_sm, "dictionary+analytic-floor")] > 1.3 * tmed[(XDIR[k_sm][0], "univariate")]
# in-database the default stays the best: on MERL every prior costs Eq. (3) accuracy
assert claims[f"{k_ms}: in-database, Eq. (3) is the best of the options (cosine median)"]
# leave-one-cluster-out: the targets for the recommended option, and the bands
for _c in ("Eq. (3) degrades out of family", f"the recommended {UN_KEY} <= 1.3x the in-database "
           "Eq. (3) median", f"{UN_KEY}, no trial worse than predicting zero",
           "most of Eq. (3)'s squared error at theta_d >= 60 deg",
           f"{UN_KEY} lowers Eq. (3)'s error at theta_d >= 60 deg"):
    assert claims[f"leave-one-cluster-out {UN_D}: {_c}"], _c
assert UN_REC["worse_than_zero"] == un_fail[(UN_C_LO, UN_KEY)]
assert claims[f"in-database {UN_D}: {UN_KEY} within 10 % of Eq. (3)'s median"]
assert claims[f"in-database {UN_D}: most of {UN_KEY}'s excess over Eq. (3) at theta_d >= 60 deg"]
assert claims[UN_LOW]

# %% [markdown]
# ## Summary: transfer in both directions
#
# Median cosine error of univariate recovery (20 samples, 5 trials) per option, in-database,
# cross-library on all targets and on the report half (the targets the options' parameters were
# not chosen on), both directions, as measured by `benchmarks/transfer.py` (share of trials
# worse than predicting zero in brackets):

# %%
for k in DIRS:
    c_in, c_x = XDIR[k]
    rep = f"{k} (report half)"
    display(Markdown(f"**{k}** (chosen on the choice half: {REC[k]})\n\n" + transfer_table(
        {c_in: cols_h[c_in], c_x: cols_h[c_x], rep: cols_h[rep]}, rows=OPTS + FLOORS)))
display(Markdown(f"**leave-one-cluster-out over {UN_D}** (recommended there: "
                 f"{UN_REC['option']})\n\n" + transfer_table(
                     UN_COLS, rows=[f"univariate+{p}" if p != "none" else "univariate"
                                    for p in UN_REC["scores"]])))
print(f"chapter ran in {time.time() - T0:.0f} s")
