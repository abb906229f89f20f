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
# # 01 — Identifiability of analytic BRDFs from univariate samples
#
# *Hui et al., "Reflectance Capture using Univariate Sampling of BRDFs", ICCV 2017 — Sec. 3.1
# (the Proposition, Eqs. (1) and (2), footnote 1), the supplement's models, and the claim of
# Sec. 1 / 3.2 that a budget of samples is best spent on the specular slice.*
#
# A phone's flash sits next to its lens, so every pixel of a flash photo samples the same
# one-dimensional slice $\rho(\theta_h)$ of the BRDF. Can the parameters of an analytic model be
# recovered from that slice alone? This chapter proves that they can for Cook-Torrance (the
# paper's Proposition) and for Blinn-Phong, isotropic Ward and Ashikhmin-Shirley (the derivations
# the paper defers to its supplement), shows exact recovery from noiseless samples, a
# counter-example of two different BRDFs with the same slice, how the recovery degrades with
# noise, sample count and the $\theta_h$ range a phone actually sees, and finally tests the
# paper's claim with Cramer-Rao bounds: is a fixed budget of samples better spent on the
# univariate slice than over the bivariate or the full isotropic domain?

# %%
# %matplotlib inline
import time

import matplotlib.pyplot as plt
import numpy as np

from uvbrdf.brdf import models
from uvbrdf.common.prose import say
from uvbrdf.sampling import crb, identify, identify_line, identify_slices

plt.rcParams.update({"figure.dpi": 80, "font.size": 9})
T0 = time.time()
rng = np.random.default_rng(2017)

# %% [markdown]
# ## 1. The statement and its proof
#
# **Univariate sampling.** With light and view collocated, $\omega_i = \omega_o = \mathbf h$,
# so $\theta_d = \phi_d = 0$ and $\mathbf n^\top\mathbf l = \mathbf n^\top\mathbf v =
# \cos\theta_h$. With a small *fixed* flash/lens offset, $\theta_d$ is a known constant and the
# half vector tilts perpendicular to the offset ($\phi_d = \pi/2$); then still
# $\cos\theta_i = \cos\theta_o = \cos\theta_h\cos\theta_d$.
#
# **Proposition (Sec. 3.1).** *The parameters of the Cook-Torrance model are identifiable from
# noiseless univariate measurements.*
#
# *Proof.* Under univariate sampling the model is
#
# $$\rho(\theta_h) = \rho_d + \frac{(1-\rho_d)\,D\,G\,F}{\pi(\mathbf n^\top\mathbf l)
#   (\mathbf n^\top\mathbf v)} = \rho_d + \frac{(1-\rho_d)\,D\,G\,F_0}{\pi\cos^2\theta_h},
#   \qquad D = \frac{e^{-\tan^2\theta_h/m^2}}{m^2\cos^4\theta_h},\quad
#   G = \min(1, 2\cos^2\theta_h). \tag{1}$$
#
# $G$ depends on $\theta_h$ only, and the Fresnel term is the constant $F_0$ for a collocated
# setup. First, $D \to 0$ faster than any power of $\cos\theta_h$ as $\theta_h\to\pi/2$, so
# $\rho_d = \rho(\pi/2)$ (footnote 1: $\pi/2$ itself cannot be observed, so $\rho_d$ is
# extrapolated from samples near it). Second, rearranging (1),
#
# $$\log\frac{\pi\,(\rho(\theta_h)-\rho_d)\cos^6\theta_h}{(1-\rho_d)\,G}
#   = \log\frac{F_0}{m^2} - \frac{\tan^2\theta_h}{m^2}. \tag{2}$$
#
# The left-hand side is known from the samples, so plotted against $\tan^2\theta_h$ it is a
# straight line of slope $-1/m^2$ and intercept $\log(F_0/m^2)$: two distinct lines differ at
# all but one abscissa, so two different $(F_0, m)$ cannot produce the same samples (at two or
# more distinct $\theta_h$ inside the lobe), and $m = (-\text{slope})^{-1/2}$,
# $F_0 = m^2 e^{\text{intercept}}$. $\square$

# %% [markdown]
# **The fixed offset.** At $(\theta_h, \theta_d, \pi/2)$, $G = \min(1, 2\cos\theta_h
# \cos\theta_o/\cos\theta_d) = \min(1, 2\cos^2\theta_h)$ again, the denominator gains the known
# factor $\cos^2\theta_d$, and $F = F(\theta_d; F_0)$ is a known, strictly increasing function of
# $F_0$ (constant, Schlick's $F_0 + (1-F_0)(1-\cos\theta_d)^5$, or the exact dielectric Fresnel
# with $\eta = (1+\sqrt{F_0})/(1-\sqrt{F_0})$). Eq. (2) becomes
# $\log\frac{\pi(\rho-\rho_d)\cos^6\theta_h\cos^2\theta_d}{(1-\rho_d)G} = \log\frac{F(\theta_d;
# F_0)}{m^2} - \frac{\tan^2\theta_h}{m^2}$, and $F_0$ follows by inverting $F$.

# %% [markdown]
# ### The other models (the paper's supplement)
#
# Every model below has the form $\rho = a\,g_0(\theta_h) + b\,g_1(\theta_h; s)$ with known
# $g_0, g_1$; the argument is the same: the floor $a$ from the limit, then a straight line.
#
# **Blinn-Phong** (Ngan et al. 2005 normalisation), independent of $\theta_d$:
# $\rho = \frac{\rho_d}{\pi} + \rho_s\frac{n+2}{2\pi}\cos^n\theta_h$. Since $\cos^n\theta_h \to
# 0$, $\rho_d = \pi\rho(\pi/2)$, and
# $$\log\big(2\pi(\rho - \rho_d/\pi)\big) = \log\big(\rho_s(n+2)\big) + n\log\cos\theta_h,$$
# a straight line in $\log\cos\theta_h$ of slope $n$; then $\rho_s = e^{\text{intercept}}/(n+2)$.

# %% [markdown]
# **Isotropic Ward** (1992): with $\sqrt{\cos\theta_i\cos\theta_o} = \cos\theta_h\cos\theta_d$
# on the slice, $\rho = \frac{\rho_d}{\pi} + \rho_s\frac{e^{-\tan^2\theta_h/\alpha^2}}
# {4\pi\alpha^2\cos\theta_h\cos\theta_d}$; $\rho_d = \pi\rho(\pi/2)$ and
# $$\log\big(4\pi(\rho - \rho_d/\pi)\cos\theta_h\cos\theta_d\big) = \log\frac{\rho_s}{\alpha^2}
#   - \frac{\tan^2\theta_h}{\alpha^2},$$
# Eq. (2) with slope $-1/\alpha^2$.

# %% [markdown]
# **Ashikhmin-Shirley** (2000), with its coupled diffuse term: on the slice
# $\max(\cos\theta_i, \cos\theta_o) = \cos\theta_h\cos\theta_d$ and
# $$\rho = R_d(1-R_s)\,q(\cos\theta_h\cos\theta_d) + \frac{(n+1)\cos^{n-1}\theta_h}
#   {8\pi\cos^2\theta_d}F(\theta_d),\quad q(c) = \tfrac{28}{23\pi}\big(1-(1-\tfrac c2)^5\big)^2,
#   \quad F = R_s + (1-R_s)(1-\cos\theta_d)^5 .$$
# Here the floor is *not* constant: $q(c)\sim\frac{25}{4}\cdot\frac{28}{23\pi}c^2 \to 0$ at
# grazing, so $\rho(\pi/2) = 0$ says nothing. But for $n > 3$ the lobe vanishes faster than $q$,
# so $A = R_d(1-R_s) = \lim_{\theta_h\to\pi/2}\rho/q$, and
# $$\log\big(8\pi\cos^2\theta_d\,(\rho - A\,q)\big)
#   = \log\big((n+1)F\big) + (n-1)\log\cos\theta_h,$$
# a straight line of slope $n-1$; $F$ from the intercept, $R_s = (F - x)/(1-x)$ with
# $x = (1-\cos\theta_d)^5$, and $R_d = A/(1-R_s)$. (For $n \le 3$ identifiability still holds:
# $q$ is a polynomial with the monomials $c^2, \dots, c^{10}$, not a single power, so $q$ and
# $c^{n-1}$ are linearly independent on any interval.)

# %% [markdown]
# **Beyond the limit.** A phone rarely sees $\theta_h > 40°$, so footnote 1's extrapolation is
# impossible. The models are analytic in $\theta_h$ (piecewise, for $G$), so the slice on an
# interval still determines all three parameters *in exact arithmetic* — but how well under noise
# is a quantitative question: Sections 4 and 5. The estimator
# `identify.fit_univariate` therefore (i) runs the paper's two steps where it can, (ii) refines
# all three parameters by non-linear least squares on relative residuals (Levenberg-Marquardt,
# vectorised), and (iii) reports each parameter's predicted standard error, flagging
# *not identifiable from these samples* instead of returning a silent number.

# %% [markdown]
# ## 2. The straight line of Eq. (2), and exact recovery
#
# Slices of four Cook-Torrance materials (left) and the left-hand side of Eq. (2) against
# $\tan^2\theta_h$ (right), with $\rho_d$ taken from the limit (`identify_line.floor_limit`) and the
# straight line fitted by `identify_line.line_fit` (samples where the lobe is still above 5 % of the
# value). The slopes are $-1/m^2$, the intercepts $\log(F_0/m^2)$.

# %%
th = np.radians(np.linspace(0.0, 85.0, 120))
fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
line_errors = []
for (f0, m), col in zip([(0.9, 0.08), (0.5, 0.15), (0.5, 0.3), (0.1, 0.5)],
                        ["C0", "C1", "C2", "C3"], strict=True):
    ct = models.CookTorrance(rho_d=0.1, F0=f0, m=m)
    y = ct.univariate(th)[:, 0]
    rd = identify_line.floor_limit("cook-torrance", th, y)
    x, lhs = identify_line.linearize("cook-torrance", th, y, rd)
    p = identify_line.line_fit("cook-torrance", th, y, rd)
    line_errors.append(max(abs(p["F0"] / f0 - 1), abs(p["m"] / m - 1), abs(rd / 0.1 - 1)))
    ax[0].semilogy(np.degrees(th), y, color=col, label=f"$F_0$={f0}, m={m}")
    keep = np.isfinite(lhs) & (lhs > -30)
    ax[1].plot(x[keep], lhs[keep], ".", color=col, ms=3)
    xx = np.linspace(0, x[keep].max(), 2)
    ax[1].plot(xx, np.log(p["F0"] / p["m"] ** 2) - xx / p["m"] ** 2, "-", color=col, lw=0.8,
               label=f"slope {-1 / p['m'] ** 2:.4g}")
ax[0].set(xlabel=r"$\theta_h$ (deg)", ylabel=r"$\rho(\theta_h)$ (1/sr)",
          title="univariate slices (Eq. 1)")
ax[0].legend(fontsize=7)
ax[1].set(xlabel=r"$\tan^2\theta_h$ (dimensionless)", ylabel="left-hand side of Eq. (2)",
          xlim=(0, 6), ylim=(-30, 6),
          title="Eq. (2): straight lines")
ax[1].legend(fontsize=7)
plt.tight_layout()
print("paper's two-step estimate (floor by extrapolation, then Eq. 2), max relative error: "
      + ", ".join(f"m={m}: {e:.1e}" for m, e in zip([0.08, 0.15, 0.3, 0.5], line_errors,
                                                     strict=True)))

# %% [markdown]
# The two steps of the paper are exact up to the extrapolation of footnote 1: the floor is
# extrapolated from the samples with $\theta_h \ge 60°$ by a straight line in
# $\cos^2\theta_h$, which is exact once the lobe has decayed there, and off by a few $10^{-5}$
# for the roughest lobe ($m = 0.5$), whose tail still reaches 60°. The non-linear refinement
# removes that last error:
#
# **Exact recovery from noiseless samples.** A random batch of 200 parameter sets per model,
# spanning shiny to rough (Cook-Torrance $m \in [0.03, 0.6]$, Ward $\alpha \in [0.03, 0.6]$,
# Blinn-Phong $n \in [5, 3000]$, Ashikhmin-Shirley $n \in [10, 3000]$, log-uniform; floors and
# lobe weights uniform), sampled at 40 angles in $[0°, 85°]$ (denser near the peak, like
# MERL's $\theta_h$ axis), collocated and with a 5° offset (Cook-Torrance with Schlick's
# Fresnel there, so that $F(\theta_d) \ne F_0$). `identify.fit_batch` fits them all at once.

# %%
TH = np.radians(85.0 * (np.arange(40) / 39.0) ** 2)
B = 200


def draw(model, n):
    u = rng.uniform

    def logu(lo, hi):
        return np.exp(u(np.log(lo), np.log(hi), n))

    return {
        "cook-torrance": {"rho_d": u(0.01, 0.5, n), "F0": u(0.02, 0.95, n),
                          "m": logu(0.03, 0.6)},
        "blinn-phong": {"rho_d": u(0.02, 0.9, n), "rho_s": u(0.01, 0.9, n),
                        "n": logu(5.0, 3000.0)},
        "ward": {"rho_d": u(0.02, 0.9, n), "rho_s": u(0.01, 0.5, n), "alpha": logu(0.03, 0.6)},
        "ashikhmin-shirley": {"R_d": u(0.05, 0.9, n), "R_s": u(0.02, 0.9, n),
                              "n": logu(10.0, 3000.0)},
    }[model]


# %%
exact = {}
for model in identify_slices.MODEL_NAMES:
    for td_deg in (0.0, 5.0):
        td = np.radians(td_deg)
        p = draw(model, B)
        kw = {"fresnel": "schlick"} if model == "cook-torrance" and td_deg > 0 else {}
        y = np.stack([models.MODELS[model](**{k: v[i] for k, v in p.items()}, **kw)
                      .univariate(TH, td)[:, 0] for i in range(B)])
        fit = identify.fit_batch(model, TH, y, td, **kw)
        err = max(float(np.max(np.abs(fit.params[k] / p[k] - 1))) for k in p)
        exact[(model, td_deg)] = (err, float(np.mean(fit.identifiable)))
for (model, td_deg), (err, ident) in exact.items():
    print(f"{model:18s} theta_d={td_deg:3.0f} deg: max rel. error {err:.1e}  "
          f"(identifiable at 1% noise: {100 * ident:.0f}%)")

# %% [markdown]
# The recovery is exact to rounding ($\sim 10^{-13}$) for every model, collocated or with the
# offset. The last column is the estimator's own verdict of whether these 40 samples would still
# pin every parameter to 20 % at 1 % noise: a few very shiny or very weak lobes would not.
#
# ## 3. A counter-example: the same slice, different BRDFs
#
# The Proposition needs the *model*. Cook-Torrance with a constant Fresnel term and with
# Schlick's Fresnel term, with the same $(\rho_d, F_0, m)$, agree exactly on the collocated slice
# ($F(0) = F_0$) but differ by up to an order of magnitude at grazing $\theta_d$: no univariate
# measurement can tell them apart, and a small offset does not help either
# ($(1-\cos 5°)^5 \approx 10^{-12}$). Any factor $k(\theta_d, \phi_d)$ with $k(0,0) = 1$ makes
# another such pair. What the BRDF does away from the slice comes from the model (or, in Sec. 3.2
# of the paper, from a dictionary prior), never from the samples.

# %%
rho_a = models.CookTorrance(rho_d=0.05, F0=0.04, m=0.15, fresnel="constant")
rho_b = models.CookTorrance(rho_d=0.05, F0=0.04, m=0.15, fresnel="schlick")
th1 = np.radians(np.linspace(0.0, 89.0, 200))
slice_diff = float(np.max(np.abs(rho_a.univariate(th1) - rho_b.univariate(th1))))
off5 = float(np.max(np.abs(rho_a.univariate(th1, np.radians(5.0))
                           / rho_b.univariate(th1, np.radians(5.0)) - 1)))
gh, gd = np.meshgrid(np.radians(np.linspace(0, 89, 90)), np.radians(np.linspace(0, 89, 90)))
A = rho_a.eval_angles(gh, gd, np.full_like(gh, np.pi / 2))[..., 0]
Bm = rho_b.eval_angles(gh, gd, np.full_like(gh, np.pi / 2))[..., 0]
ratio_max = float(np.max(Bm / A))
fit_a = identify.fit_univariate("cook-torrance", th1, rho_a.univariate(th1))
fit_b = identify.fit_univariate("cook-torrance", th1, rho_b.univariate(th1), fresnel="schlick")
print(f"max |difference| on the collocated slice: {slice_diff:.1e}; with a 5 deg offset: "
      f"{off5:.1e} relative; off the slice the ratio reaches {ratio_max:.1f}")
print("both fits give F0 =", np.round(fit_a.params["F0"][0], 9), np.round(fit_b.params["F0"][0], 9))

# %%
fig, ax = plt.subplots(1, 3, figsize=(12, 3.3), layout="constrained")
ext = [0, 89, 0, 89]
for a_, img, t in ((ax[0], A, "constant F"), (ax[1], Bm, "Schlick F")):
    im = a_.imshow(np.log10(img), origin="lower", extent=ext, vmin=-1.5, vmax=1.5, cmap="magma")
    a_.set(title=rf"$\log_{{10}}\rho$, {t}", xlabel=r"$\theta_h$ (deg)",
           ylabel=r"$\theta_d$ (deg)")
    a_.axhline(0.5, color="c", lw=3, label=r"univariate slice $\theta_d = 0$")
    fig.colorbar(im, ax=a_, shrink=0.85, label=r"$\log_{10}\rho$ ($\rho$ in 1/sr)")
ax[0].legend(loc="upper right", fontsize=7)
im = ax[2].imshow(Bm / A, origin="lower", extent=ext, cmap="viridis")
ax[2].set(title="ratio Schlick / constant", xlabel=r"$\theta_h$ (deg)",
          ylabel=r"$\theta_d$ (deg)")
fig.colorbar(im, ax=ax[2], shrink=0.85, label=r"$\rho_{\rm Schlick}/\rho_{\rm constant}$")
plt.show()

# %% [markdown]
# The cyan row is the univariate slice, the only row a collocated camera sees.
#
# ## 4. Noise: level, number of samples, and the $\theta_h$ range actually covered
#
# Relative Gaussian noise $y = \rho(1 + \sigma\varepsilon)$ (`crb.simulate_univariate`), random
# sample angles uniform in $[0, \theta_{h,\max}]$, 200 trials per point, three Cook-Torrance
# materials ($\rho_d = 0.1$, $F_0 = 0.5$; shiny $m = 0.05$, medium $0.15$, rough $0.4$). Points
# are the median relative error, bars the inter-quartile range; the dashed lines in the first
# column are the paper's straight-line estimate without refinement. Defaults: $\sigma = 2\%$,
# $N = 20$, $\theta_{h,\max} = 85°$.

# %%
MATS = {"shiny": (0.1, 0.5, 0.05), "medium": (0.1, 0.5, 0.15), "rough": (0.1, 0.5, 0.4)}
T = 200
NAMES = ("rho_d", "F0", "m")


def study(params, sigma=0.02, n=20, th_max=85.0, refine=True):
    ct = models.CookTorrance(*params)
    thr = rng.uniform(0.0, np.radians(th_max), (T, n))
    y = crb.simulate_univariate(ct, thr, sigma=sigma, rng=rng, channel=0)
    fit = identify.fit_batch("cook-torrance", thr, y, refine=refine)
    err = np.stack([np.abs(fit.params[k] / v - 1) for k, v in zip(NAMES, params, strict=True)])
    return np.percentile(err, [25, 50, 75], axis=1), float(np.mean(fit.identifiable))


SIGMAS = [0.001, 0.003, 0.01, 0.03, 0.1]
NS = [5, 10, 20, 50, 100]
RANGES = [20.0, 30.0, 40.0, 60.0, 85.0]
res = {}
for mat, prm in MATS.items():
    res[(mat, "sigma")] = [study(prm, sigma=s) for s in SIGMAS]
    res[(mat, "line")] = [study(prm, sigma=s, refine=False) for s in SIGMAS]
    res[(mat, "n")] = [study(prm, n=n) for n in NS]
    res[(mat, "range")] = [study(prm, th_max=r) for r in RANGES]

# %%
PRETTY = {"rho_d": r"$\rho_d$", "F0": "$F_0$", "m": "$m$"}
fig, ax = plt.subplots(4, 3, figsize=(10, 9.5), sharex="col")
cols = {"shiny": "C0", "medium": "C1", "rough": "C3"}
for j, (key, xs, lab) in enumerate([("sigma", np.array(SIGMAS) * 100, "noise (%)"),
                                    ("n", NS, "number of samples N"),
                                    ("range", RANGES, r"$\theta_{h,\max}$ (deg)")]):
    for mat in MATS:
        q = np.array([r[0] for r in res[(mat, key)]])  # (points, 3 pct, 3 params)
        for i in range(3):
            err_bar = [q[:, 1, i] - q[:, 0, i], q[:, 2, i] - q[:, 1, i]]
            ax[i, j].errorbar(xs, q[:, 1, i], yerr=err_bar, color=cols[mat], marker="o", ms=3,
                              capsize=2, lw=1, label=mat)
            if key == "sigma":
                ql = np.array([r[0] for r in res[(mat, "line")]])
                ax[i, j].plot(xs, ql[:, 1, i], "--", color=cols[mat], lw=0.8,
                              label=f"{mat}, Eq. (2) line only")
            ax[i, j].set_yscale("log")
            ax[i, j].set_ylabel(f"relative error of {PRETTY[NAMES[i]]}")
        ax[3, j].plot(xs, [r[1] for r in res[(mat, key)]], "o-", color=cols[mat], ms=3)
    ax[3, j].set(xlabel=lab, ylabel="fraction identifiable", ylim=(-0.05, 1.05))
    if key in ("sigma", "n"):
        for a_ in ax[:, j]:
            a_.set_xscale("log")
fig.legend(*ax[0, 0].get_legend_handles_labels(), loc="upper center", ncol=6, fontsize=7,
           frameon=False)
fig.tight_layout(rect=(0, 0, 1, 0.97))
plt.show()


# %%
def med(mat, key, idx, param):
    return float(res[(mat, key)][idx][0][1, NAMES.index(param)])


print("median rel. error of m at 1% noise, N=20, 85 deg: "
      + ", ".join(f"{k} {med(k, 'sigma', 2, 'm'):.2%}" for k in MATS))
print("fraction identifiable, theta_h <= 20 / 40 / 85 deg: "
      + ", ".join(f"{k} {res[(k, 'range')][0][1]:.2f}/{res[(k, 'range')][2][1]:.2f}/"
                  f"{res[(k, 'range')][4][1]:.2f}" for k in MATS))

# %%
def per_noise(mat, param):
    """Median over the noise levels of (median relative error of ``param``) / sigma."""
    return float(np.median([med(mat, "sigma", i, param) / s for i, s in enumerate(SIGMAS)]))


slope = {(k, p_): per_noise(k, p_) for k in ("medium", "rough") for p_ in ("F0", "m")}
rough20 = res[("rough", "range")][0]
say(f"""
    What the figure says:

    * **Noise level.** The refined errors grow linearly with $\\sigma$: at $N = 20$ the median
      error of $m$ is {min(slope[(k, 'm')] for k in ('medium', 'rough')):.2f} -
      {max(slope[(k, 'm')] for k in ('medium', 'rough')):.2f} x the noise level and that of
      $F_0$ {min(slope[(k, 'F0')] for k in ('medium', 'rough')):.2f} -
      {max(slope[(k, 'F0')] for k in ('medium', 'rough')):.2f} x for the medium and rough
      materials (medians over the noise levels). The shiny lobe (about 3° wide) is hit by only
      one or two of 20 random angles over 85°, so its errors are larger and widely spread —
      and {1 - res[('shiny', 'range')][-1][1]:.0%} of its draws are flagged (at the defaults).
      The paper's straight line alone (dashed) degrades faster with noise: it discards the
      samples where the lobe is below the noise and weights the rest only approximately.
    * **Number of samples.** Errors fall roughly as $N^{{-1/2}}$ once the lobe is hit by several
      samples; with $N = 5$ random angles a shiny lobe is usually missed, and the estimator says
      so (bottom row).
    * **The range a phone covers.** A shiny material needs only $\\theta_h \\lesssim 20°$ and is
      identified *better* from a narrow range (more of the same budget lands in the lobe). A
      rough lobe ($m = {MATS['rough'][2]}$) is still large at {RANGES[0]:.0f}° -
      {RANGES[1]:.0f}°, so $\\rho_d$ cannot be separated from it: at $\\theta_h \\le
      {RANGES[0]:.0f}°$ its median error is {rough20[0][1, 0]:.0%} and only
      {rough20[1]:.0%} of the fits are declared identifiable (bottom row), while $F_0$ and $m$
      stay within {rough20[0][1, 1]:.0%} and {rough20[0][1, 2]:.0%}. From {RANGES[2]:.0f}° on,
      the rough material is identified again ({res[('rough', 'range')][2][1]:.0%} of the fits).
      This is the practical limit of footnote 1.
    """)

# %% [markdown]
# The other models, at $\sigma = 2\%$, $N = 20$, full range and a phone's range (median relative
# error of each parameter, and the fraction identifiable):

# %%
OTHER = {"blinn-phong": models.BlinnPhong(0.3, 0.2, 150.0),
         "ward": models.Ward(0.3, 0.05, 0.15),
         "ashikhmin-shirley": models.AshikhminShirley(0.4, 0.1, 150.0),
         "cook-torrance": models.CookTorrance(*MATS["medium"])}
others = {}
for model, truth in OTHER.items():
    for th_max in (85.0, 40.0):
        thr = rng.uniform(0.0, np.radians(th_max), (T, 20))
        y = crb.simulate_univariate(truth, thr, sigma=0.02, rng=rng, channel=0)
        fit = identify.fit_batch(model, thr, y)
        e = {k: float(np.median(np.abs(fit.params[k] / np.asarray(getattr(truth, k)) - 1)))
             for k in identify_slices.PARAM_NAMES[model]}
        others[(model, th_max)] = (e, float(np.mean(fit.identifiable)))
        print(f"{model:18s} theta_h <= {th_max:2.0f}: "
              + "  ".join(f"{k} {v:6.2%}" for k, v in e.items())
              + f"   identifiable {others[(model, th_max)][1]:.2f}")

# %% [markdown]
# ## 5. Beyond the paper: is the univariate slice the best place for a budget of samples?
#
# The paper argues (Sec. 1, and the remark of Sec. 3.2) that with few measurements,
# *concentrating* them on the specular slice identifies a BRDF better than spreading them over
# the bivariate $(\theta_h, \theta_d)$ or the full isotropic space. For analytic models this is a
# question about the **Cramer-Rao bound** (`uvbrdf.sampling.crb`): with relative Gaussian noise
# $y_k = \rho_k(1+\sigma\varepsilon_k)$ the Fisher information is exactly
#
# $$\mathcal I(\mathbf p) = \Big(\frac1{\sigma^2} + 2\Big) J_r^\top J_r, \qquad
#   (J_r)_{kj} = \frac{\partial\log\rho_k}{\partial p_j},$$
#
# and every unbiased estimator has $\operatorname{cov}\hat{\mathbf p} \succeq \mathcal I^{-1}$,
# with all of $(\rho_d, F_0, m)$ unknown. Budget $K = 20$ (the paper's), $\sigma = 1\%$,
# Cook-Torrance with Schlick's Fresnel (identical to the paper's on the collocated slice), 300
# random draws of each design: *univariate* $\theta_h \sim U[0°, 89°]$; the same restricted to
# a phone's $\theta_h \le 40°$; *bivariate* $(\theta_h, \theta_d) \sim U[0°, 89°]^2$ at
# $\phi_d = \pi/2$; *isotropic*: light and view uniform over the hemisphere. Bars: median bound
# on the relative standard deviation, with the inter-quartile range; draws whose information is
# singular (the budget missed the lobe) have an infinite bound, drawn at 10.

# %%
K, SIG, DRAWS = 20, 0.01, 300
CRB_MATS = {"shiny": (0.05, 0.5, 0.05), "rough": (0.2, 0.2, 0.4)}
DESIGNS = {"univariate": dict(kind="univariate"),
           "univariate <=40°": dict(kind="univariate", theta_h_max=np.radians(40.0)),
           "bivariate": dict(kind="bivariate"),
           "isotropic": dict(kind="isotropic")}
bounds = {}
for mat, prm in CRB_MATS.items():
    ct = models.CookTorrance(*prm, fresnel="schlick")
    for dname, kw in DESIGNS.items():
        kw = dict(kw)
        wi, wo = crb.design(kw.pop("kind"), K, rng, size=DRAWS, **kw)
        bounds[(mat, dname)] = crb.crb(ct, wi, wo, SIG)

# %%
fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
w = 0.2
for j, mat in enumerate(CRB_MATS):
    for i, dname in enumerate(DESIGNS):
        b = bounds[(mat, dname)]
        for k, par in enumerate(("F0", "m")):
            q = np.percentile(np.minimum(b[par], 10.0), [25, 50, 75])
            ax[j].bar(k + (i - 1.5) * w, q[1], w, color=f"C{i}", label=dname if k == 0 else None,
                      yerr=[[q[1] - q[0]], [q[2] - q[1]]], capsize=2)
    ax[j].set_xticks([0, 1], ["$F_0$", "$m$"])
    ax[j].set_yscale("log")
    ax[j].set(title=f"{mat}: m = {CRB_MATS[mat][2]}, K = {K}, $\\sigma$ = 1 %",
              ylabel="CRB of the relative std (dimensionless)")
fig.legend(*ax[0].get_legend_handles_labels(), loc="upper center", ncol=4, fontsize=8,
           frameon=False)
fig.tight_layout(rect=(0, 0, 1, 0.9))
plt.show()

# %%
crb_table = {(mat, d, par): float(np.median(bounds[(mat, d)][par]))
             for mat in CRB_MATS for d in DESIGNS for par in ("rho_d", "F0", "m")}
unident = {(mat, d): float(np.mean(~np.isfinite(bounds[(mat, d)]["m"])))
           for mat in CRB_MATS for d in DESIGNS}
for mat in CRB_MATS:
    print(mat + ": " + "; ".join(
        f"{d} F0 {crb_table[(mat, d, 'F0')]:.3g} m {crb_table[(mat, d, 'm')]:.3g}"
        + (f" ({100 * unident[(mat, d)]:.0f}% draws unidentifiable)" if unident[(mat, d)] else "")
        for d in DESIGNS))

# %% [markdown]
# The bound against the budget (median over draws), for the same designs:

# %%
BUDGETS = [10, 20, 50, 100]
fig, ax = plt.subplots(1, 2, figsize=(10, 3.0))
for j, mat in enumerate(CRB_MATS):
    ct = models.CookTorrance(*CRB_MATS[mat], fresnel="schlick")
    for i, (dname, kw) in enumerate(DESIGNS.items()):
        kw = dict(kw)
        kind = kw.pop("kind")
        meds = [np.median(crb.crb(ct, *crb.design(kind, k, rng, size=150, **kw), SIG)["m"])
                for k in BUDGETS]
        ax[j].loglog(BUDGETS, np.minimum(meds, 1.0), "o-", color=f"C{i}", ms=3, label=dname)
    ax[j].axhline(1.0, color="0.5", ls=":", lw=0.8)
    ax[j].set(title=f"{mat}: bound on m (clipped at 1 = not identifiable)",
              xlabel="budget K (samples)", ylabel="CRB of the relative std of m")
ax[0].legend(fontsize=7)
plt.tight_layout()

# %% [markdown]
# **Does the estimator reach the bound?** `crb.monte_carlo` fits 2000 noisy copies of a fixed
# univariate design (20 angles evenly in $[0°, 85°]$, and a phone's $[0°, 40°]$) and compares
# the spread of the estimates with the CRB of that design: efficiency
# $= \mathrm{CRB}/\widehat{\operatorname{var}}$ (1 = efficient; the Monte Carlo itself is
# accurate to about $\pm 3\%$).

# %%
eff = {}
for mat, prm in CRB_MATS.items():
    for th_max in (85.0, 40.0):
        for sig in (0.01, 0.05):
            mc = crb.monte_carlo(models.CookTorrance(*prm, fresnel="schlick"),
                                 np.radians(np.linspace(0.0, th_max, 20)), sigma=sig,
                                 n_trials=2000, rng=rng)
            eff[(mat, th_max, sig)] = mc
            print(f"{mat:5s} theta_h <= {th_max:2.0f}, sigma {sig:.0%}: efficiency "
                  + " ".join(f"{n} {e:.2f}" for n, e in zip(mc.names, mc.efficiency, strict=True))
                  + "  | bias/CRB " + " ".join(f"{b:+.2f}" for b in mc.bias))

# %%
mc = eff[("shiny", 85.0, 0.01)]
ct = models.CookTorrance(*CRB_MATS["shiny"], fresnel="schlick")
th20 = np.radians(np.linspace(0.0, 85.0, 20))
y = crb.simulate_univariate(ct, th20, sigma=0.01, n_trials=2000, rng=rng, channel=0)
est_m = identify.fit_batch("cook-torrance", th20, y, fresnel="schlick").params["m"]
fig, ax = plt.subplots(figsize=(4.5, 2.8))
ax.hist(est_m, bins=40, density=True, color="0.7")
xs = np.linspace(est_m.min(), est_m.max(), 200)
s_m = mc.crb_std[2]
ax.plot(xs, np.exp(-0.5 * ((xs - 0.05) / s_m) ** 2) / (s_m * np.sqrt(2 * np.pi)), "C3",
        label="CRB Gaussian")
ax.set(xlabel="estimated roughness m (truth 0.05)", ylabel="probability density",
       title="shiny, N = 20, 1 % noise")
ax.legend(fontsize=7)
plt.tight_layout()

# %% [markdown]
# ## Summary
#
# The numbers below are this run's (seed 2017); the asserts after them check the claims.

# %%
# the numbers of the summary, from this run
print("max rel. error, noiseless (collocated / 5 deg offset): " + ", ".join(
    f"{m} {exact[(m, 0.0)][0]:.0e}/{exact[(m, 5.0)][0]:.0e}" for m in identify_slices.MODEL_NAMES))
print("CRB rel. std at K=20, 1%: " + "; ".join(
    f"{mat} {d}: F0 {crb_table[(mat, d, 'F0')]:.2%} m {crb_table[(mat, d, 'm')]:.2%}"
    for mat in CRB_MATS for d in DESIGNS))
effs = np.concatenate([mc.efficiency for mc in eff.values()])
biases = np.concatenate([mc.bias for mc in eff.values()])
print(f"efficiency {effs.min():.2f} - {effs.max():.2f}, max |bias| {np.abs(biases).max():.2f} CRB")


def sci(x):
    """``x`` as $a\\times10^{b}$ (one significant digit), for the summary."""
    mant, expo = f"{x:.0e}".split("e")
    return f"${mant}\\times10^{{{int(expo)}}}$"


def pct(mat, d, par):
    """One cell of the CRB table: the bound in % (two significant digits), with the share of
    draws whose information is singular."""
    v = crb_table[(mat, d, par)]
    cell = "$\\infty$" if not np.isfinite(v) else f"{100 * v:#.2g}".rstrip(".") + " %"
    return cell + (f" ({unident[(mat, d)]:.0%} unidentifiable)" if par == "F0" and
                   unident[(mat, d)] else "")


PRETTY_MODEL = {"cook-torrance": "Cook-Torrance", "blinn-phong": "Blinn-Phong", "ward": "Ward",
                "ashikhmin-shirley": "Ashikhmin-Shirley"}
DESIGN_ROW = {"univariate": "univariate, $\\theta_h \\le 89°$",
              "univariate <=40°": "univariate, $\\theta_h \\le 40°$",
              "bivariate": "bivariate $(\\theta_h, \\theta_d)$", "isotropic": "isotropic"}
other_errs = [v for (e, _) in others.values() for v in e.values()]
tighter = [crb_table[(mat, "univariate", "m")] / crb_table[(mat, "bivariate", "m")]
           for mat in CRB_MATS]
ident = {k: [res[(k, "range")][i][1] for i in (0, 2, 4)] for k in MATS}
say(f"""
    * **Exact recovery.** Over {B} random parameter sets per model (shiny to rough), collocated
      and with a 5° offset, the largest relative parameter error (collocated / offset;
      Cook-Torrance with Schlick's Fresnel) was """ + ", ".join(
    f"{sci(exact[(m, 0.0)][0])} / {sci(exact[(m, 5.0)][0])} ({PRETTY_MODEL[m]})"
    for m in identify_slices.MODEL_NAMES) + f""" — far below the required $10^{{-6}}$. The paper's
      two steps alone are exact to {sci(max(line_errors[:3]))} unless the lobe still reaches
      the extrapolation range ({sci(line_errors[3])} for $m = 0.5$).
    * **Noise** (Cook-Torrance, $N = 20$ random angles over $[0°, 85°]$, 1 % noise): median
      relative error of $m$ """ + ", ".join(
    f"{med(k, 'sigma', 2, 'm'):.2%} ({k})" for k in MATS) + """. Fraction of fits declared
      identifiable at $\\theta_{h,\\max}$ = 20° / 40° / 85°: """ + ", ".join(
    f"{k} " + " / ".join(f"{v:.2f}" for v in ident[k]) for k in MATS) + f""" (rough at 20°:
      $\\rho_d$ error {med('rough', 'range', 0, 'rho_d'):.0%}, flagged). The other models at
      2 % noise: median errors {min(other_errs):.1%} – {max(other_errs):.1%}.
    * **The paper's claim, quantitatively** (median CRB of the relative std, $K = {K}$,
      $\\sigma = 1\\%$):

    | design | shiny $F_0$ | shiny $m$ | rough $F_0$ | rough $m$ |
    | --- | --- | --- | --- | --- |
    """ + "\n    ".join(f"| {DESIGN_ROW[d]} | " + " | ".join(
        pct(mat, d, par) for mat in CRB_MATS for par in ("F0", "m")) + " |" for d in DESIGNS)
    + f"""

    Against the *isotropic* design the claim holds for the shiny material by a wide margin (most
    random isotropic budgets never see its lobe), and fails for the rough one, where isotropic
    sampling bounds $F_0$ and $m$ better than the slice. Against the *bivariate* design at
    $\\phi_d = \\pi/2$ the claim does **not** hold for Cook-Torrance: the bivariate budget bounds
    $m$ {min(tighter):.1f} – {max(tighter):.1f} x tighter, because moving along $\\theta_d$
    raises the lobe relative to the floor by the model's known factor
    $F(\\theta_d)/\\cos^2\\theta_d$ (the $1/(\\cos\\theta_i\\cos\\theta_o)$ of Eq. (1)) — a
    grazing-angle gain that real captures rarely deliver (foreshortening, and the Fresnel effect
    at grazing that the paper lists among its limitations). What the slice does buy is
    *concentration*: a phone's budget over $\\theta_h \\le 40°$ is the best of all designs for
    the shiny lobe ({crb_table[('shiny', 'univariate <=40°', 'm')]:.2%} on $m$), and it is the
    only design a hand-held phone realises.
    * **Efficiency.** The refined estimator reaches the bound: efficiency
      $\\mathrm{{CRB}}/\\widehat{{\\operatorname{{var}}}}$ between {effs.min():.2f} and
      {effs.max():.2f} for every parameter, both materials, both ranges, at 1 % and 5 % noise,
      with biases within {np.abs(biases).max():.2f} CRB standard deviations — the bound is the
      actual accuracy of univariate identification.
    """)

# %%
# the chapter's claims, checked numerically
assert len(identify_slices.MODEL_NAMES) == 4
for (model, td_deg), (err, _) in exact.items():
    assert err < 1e-6, (model, td_deg, err)            # exact recovery, every model, B >= 100
assert B >= 100
assert max(line_errors[:3]) < 1e-8 and line_errors[3] < 1e-4  # Eq. (2), noiseless slices
assert slice_diff < 1e-14 and off5 < 1e-9 and ratio_max > 5.0  # the counter-example
for mat in MATS:                                        # noise study
    m_err = [r[0][1, 2] for r in res[(mat, "sigma")]]
    assert all(np.diff(m_err) > 0), mat                 # error grows with noise
    assert m_err[2] < 0.02, mat                         # < 2 % at 1 % noise
    n_err = [r[0][1, 2] for r in res[(mat, "n")]]
    assert n_err[-1] < n_err[1] / 2, mat                # more samples, smaller error
assert res[("medium", "range")][-1][1] > 0.9 and res[("rough", "range")][-1][1] > 0.9
assert res[("shiny", "range")][0][1] > 0.9              # a shiny lobe: 20 deg suffice ...
assert res[("shiny", "range")][-1][1] < 0.9             # ... 20 random angles over 85 miss it
assert res[("rough", "range")][0][1] < 0.5              # rough at <= 20 deg: flagged
assert med("rough", "range", 0, "rho_d") > 5 * med("rough", "range", 4, "rho_d")

# %%
# the claims on the other models and on the Cramer-Rao bounds
for model in OTHER:
    assert others[(model, 85.0)][1] > 0.8 and max(others[(model, 85.0)][0].values()) < 0.05
    assert others[(model, 40.0)][1] > 0.95 and max(others[(model, 40.0)][0].values()) < 0.05
# CRB: univariate beats isotropic for the shiny material; the phone range is best for it
assert unident[("shiny", "isotropic")] > 0.2 and unident[("shiny", "univariate <=40°")] == 0
for par in ("F0", "m"):
    assert crb_table[("shiny", "univariate", par)] < crb_table[("shiny", "isotropic", par)]
    assert crb_table[("shiny", "univariate <=40°", par)] == min(
        crb_table[("shiny", d, par)] for d in DESIGNS)
# ... but the bivariate design bounds m at least as well as the slice (the finding above)
for mat in CRB_MATS:
    assert crb_table[(mat, "bivariate", "m")] < 1.05 * crb_table[(mat, "univariate", "m")]
assert crb_table[("rough", "bivariate", "m")] < 0.7 * crb_table[("rough", "univariate", "m")]
for mc in eff.values():                                 # the estimator reaches the bound
    assert np.all((mc.efficiency > 0.85) & (mc.efficiency < 1.15)), mc.efficiency
    assert np.all(np.abs(mc.bias) < 0.2)
print(f"all chapter assertions hold; run time {time.time() - T0:.0f} s")
