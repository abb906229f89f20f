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
# # 00 — A tour of the materials
#
# *Hui et al., "Reflectance Capture using Univariate Sampling of BRDFs", ICCV 2017 — Sec. 3 and
# Fig. 2 (the half/difference parameterisation), Sec. 3.2 (the MERL dictionary), Sec. 5.2 (the
# material traits).*
#
# The paper represents an unknown isotropic BRDF as a non-negative combination of measured
# BRDFs (the MERL database) and observes only its **univariate slice**: with the flash next to
# the lens, light and view coincide, so only $\rho(\theta_h, \theta_d{=}0, \phi_d{=}0)$ is seen.
# This chapter introduces the coordinates, the material libraries the project uses in place of
# MERL (an analytic *synthetic* library, always available, and the Neural-BRDF fits of the 100
# MERL materials when their file is present), what univariate slices look like, and the trait
# labels of Sec. 5.2.

# %%
# %matplotlib inline
import os
import tempfile

import matplotlib.pyplot as plt
import numpy as np

from uvbrdf.brdf import coords
from uvbrdf.brdf.render import render_sphere, sphere_normals
from uvbrdf.common.colour import tonemap
from uvbrdf.library.core import load_library
from uvbrdf.library.data import find_local_file
from uvbrdf.library.synthetic import TRAITS
from uvbrdf.library.tabulate import MERL_TRAITS

plt.rcParams.update({"figure.dpi": 80, "font.size": 9})

# %% [markdown]
# ## 1. Half and difference vectors (Rusinkiewicz 1998; Fig. 2 of the paper)
#
# For light $\omega_i$ and view $\omega_o$ in the local frame ($z$ = normal),
#
# $$\mathbf h = \frac{\omega_i + \omega_o}{\lVert \omega_i + \omega_o \rVert}, \qquad
#   \mathbf d = R_y(-\theta_h)\,R_z(-\phi_h)\,\omega_i ,$$
#
# where $(\theta_h, \phi_h)$ and $(\theta_d, \phi_d)$ are the polar angles of $\mathbf{h}$ and
# $\mathbf d$. An isotropic BRDF depends on $(\theta_h, \theta_d, \phi_d)$ only. A collocated
# light and camera ($\omega_i = \omega_o$) gives $\mathbf h = \omega_i$, $\theta_d = 0$: every
# pixel of a flash photograph samples the same one-dimensional slice, at the angle
# $\theta_h$ between its normal and the flash direction.

# %%
wi = coords.spherical_to_vector(np.radians(50.0), np.radians(20.0))
wo = coords.spherical_to_vector(np.radians(35.0), np.radians(160.0))
th, ph, td, pd = coords.dirs_to_half_diff(wi, wo)
h = coords.spherical_to_vector(th, ph)
d = coords.spherical_to_vector(td, pd)

fig = plt.figure(figsize=(4.6, 3.6))
ax = fig.add_subplot(1, 1, 1, projection="3d")
u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 25), np.linspace(0, np.pi / 2, 9))
ax.plot_wireframe(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v), color="0.85", lw=0.5)
# a legend names the vectors (labels at the tips would overlap where h, d and n are close)
for vec, name, col in ((np.array([0, 0, 1.0]), r"normal $\mathbf{n}$", "k"),
                       (wi, r"light $\omega_i$", "tab:orange"),
                       (wo, r"view $\omega_o$", "tab:blue"),
                       (h, r"half vector $\mathbf{h}$", "tab:red"),
                       (d, r"difference $\mathbf{d}$ (in $\mathbf{h}$'s frame)", "tab:green")):
    ax.quiver(0, 0, 0, *vec, color=col, lw=2, arrow_length_ratio=0.08, label=name)
ax.set_box_aspect((1, 1, 0.5))
ax.set_axis_off()
ax.legend(loc="upper left", bbox_to_anchor=(-0.1, 1.0), fontsize=7, frameon=False)
ax.set_title(rf"$\theta_h$={np.degrees(th):.1f}°, $\theta_d$={np.degrees(td):.1f}°, "
             rf"$\phi_d$={np.degrees(pd):.1f}°")

# %% [markdown]
# The same angles for a whole plane of directions: a $(\theta_h, \theta_d)$ slice of one
# material of the synthetic library (`load_library("synthetic", "medium")`) at $\phi_d = 90°$.

# %%
lib = load_library("synthetic", "medium", progress=False)
TH, TD = np.meshgrid(np.radians(np.linspace(0, 89, 120)), np.radians(np.linspace(0, 89, 120)),
                     indexing="xy")
plane = lib.brdf("synth-red-phenolic").eval_angles(TH, TD, np.pi / 2, "trilinear")[..., 0]
fig, ax2 = plt.subplots(figsize=(5.4, 3.6))
im = ax2.imshow(np.log10(np.maximum(plane, 1e-4)), origin="lower", extent=(0, 89, 0, 89),
                cmap="magma", aspect="auto")
ax2.axhline(0.5, color="c", lw=3, label=r"univariate slice $\theta_d=0$")
ax2.set_xlabel(r"$\theta_h$ (deg)")
ax2.set_ylabel(r"$\theta_d$ (deg)")
ax2.set_title(r"synth-red-phenolic, $\log_{10}\rho$ (red) at $\phi_d=90°$")
ax2.legend(loc="upper right", fontsize=8)
fig.colorbar(im, ax=ax2, shrink=0.8, label=r"$\log_{10}\rho$ ($\rho$ in 1/sr)")
fig.tight_layout()

# %% [markdown]
# The specular lobe is a band at small $\theta_h$; Fresnel reflection brightens it as
# $\theta_d \to 90°$. The univariate slice is the bottom row only, so $\theta_d$ effects like
# this one are invisible to it. (Black, top right: grazing directions at which the table holds
# zero, below the colour scale.)
#
# ## 2. The synthetic library
#
# `load_library("synthetic")` tabulates ~100 analytic materials on a MERL-style grid:
# GGX/Beckmann lobes with conductor Fresnel (metals), diffuse + flake + clear coat (metallic
# paints), diffuse bodies under dielectric lobes (acrylics, plastics, phenolics), Oren-Nayar
# with sheen and retro-reflection (fabrics), and so on. The table is float32
# $(M, n_{\theta_h} n_{\theta_d} n_{\phi_d}, 3)$ with $-1$ below the horizon, as in MERL files.

# %%
print(lib, "|", {t: len(i) for t, i in lib.trait_groups().items()})
show = ["synth-gold-sharp", "synth-copper-broad", "synth-blue-metallic-paint",
        "synth-red-phenolic", "synth-white-acrylic", "synth-red-velvet", "synth-white-paint",
        "synth-pine-lacquered"]
nbrdf_zip = find_local_file("merl-nbrdf", "merl_nbrdf.zip")
merl = load_library("merl-nbrdf", "coarse", progress=False) if nbrdf_zip else None
merl_show = ["gold-metallic-paint", "red-phenolic", "pink-felt", "white-paint"]

# %% [markdown]
# ## 3. Univariate slices $\rho(\theta_h, 0, 0)$
#
# The paper's measurement: one value per $\theta_h$ (Sec. 3). Metals are sharp and high
# (tens of 1/sr at $\theta_h = 0$ for these, the peak values are printed below the plot;
# mirror-like MERL metals reach thousands), plastics have a sharp lobe on a diffuse floor,
# fabrics are flat or rise at grazing angles (sheen, retro-reflection).
# When `merl_nbrdf.zip` is available (`uvbrdf fetch merl-nbrdf`, or `UVBRDF_DATA_DIR`), the
# right panel shows MERL materials from the Neural-BRDF library for comparison.

# %%
fig, axes = plt.subplots(1, 2 if merl else 1, figsize=(9 if merl else 5.5, 3.4), squeeze=False)
thd = np.degrees(lib.grid.theta_h_nodes())
uni = lib.univariate()
for name in show:
    axes[0, 0].semilogy(thd, uni[lib.index(name), :, 1], label=name)
axes[0, 0].set_title("synthetic (green channel)")
if merl:
    um = merl.univariate()
    for name in merl_show:
        axes[0, 1].semilogy(np.degrees(merl.grid.theta_h_nodes()), um[merl.index(name), :, 1],
                            label=name)
    axes[0, 1].set_title("merl-nbrdf (green channel)")
for a in axes[0]:
    a.set_xlabel(r"$\theta_h$ (deg)")
    a.set_ylabel(r"$\rho(\theta_h,0,0)$ (1/sr)")
    a.set_ylim(1e-3, 2e3)
    a.grid(True, alpha=0.3)
    a.legend(fontsize=6.5, ncol=2)
fig.tight_layout()
plt.show()
peaks = {n.removeprefix("synth-"): float(uni[lib.index(n), 0, 1]) for n in show}
print("green-channel value at theta_h = 0 (1/sr):",
      ", ".join(f"{n} {v:.3g}" for n, v in peaks.items()))

# %% [markdown]
# ## 4. Spheres under a collocated light
#
# `render_sphere` shades an orthographic sphere under a distant point light,
# $L = f_r(\omega_i,\omega_o)\,\max(0,\mathbf n\cdot\omega_i)$. With the light at the camera each
# pixel shows the univariate slice at $\theta_h = \angle(\mathbf n, \omega_o)$, i.e. the sphere
# *is* a picture of the slice. Exposure $\pi$ maps a white Lambertian surface facing the light
# to white, and highlights clip as in a photo.

# %%
fig, axes = plt.subplots(1, len(show), figsize=(1.15 * len(show), 1.6))
for a, name in zip(axes, show, strict=True):
    a.imshow(tonemap(render_sphere(lib.brdf(name), size=80), exposure=np.pi))
    a.set_title(name.removeprefix("synth-"), fontsize=6)
    a.set_axis_off()
fig.tight_layout()

# %% [markdown]
# ## 5. Material traits (Sec. 5.2)
#
# The paper labels every MERL material with one of three traits, *metal + metallic paint*,
# *fabric + diffuse paint* and *acrylic + plastic*, and sums the recovered abundances per trait.
# Materials outside those names get the closest group (`uvbrdf.library.core.MERL_TRAITS`):
# metallic minerals and effect paints go to metal; matte ceramics and foam go to
# fabric/diffuse; finished woods, phenolics, rubbers, polymers and polished stones (a coloured
# body under a dielectric gloss) go to acrylic + plastic.

# %%
for t in TRAITS:
    members = sorted(n for n, v in MERL_TRAITS.items() if v == t)
    print(f"{t} ({len(members)}): " + ", ".join(members[:12]) + ", ...")

# %% [markdown]
# ## Checks

# %%
from uvbrdf.brdf.grid import MERL_GRID  # noqa: E402
from uvbrdf.brdf.merl import read_merl, write_merl  # noqa: E402
from uvbrdf.brdf.models import Lambert  # noqa: E402
from uvbrdf.brdf.tabulated import TabulatedBRDF  # noqa: E402

rng = np.random.default_rng(0)
a = coords.normalize(rng.normal(size=(2000, 3)) * [1, 1, 0] + [0, 0, 1.2])
b = coords.normalize(rng.normal(size=(2000, 3)) * [1, 1, 0] + [0, 0, 1.2])
th_, ph_, td_, pd_ = coords.dirs_to_half_diff(a, b)
a2, b2 = coords.half_diff_to_dirs(th_, td_, pd_, ph_)
assert np.allclose(a2, a, atol=1e-9) and np.allclose(b2, b, atol=1e-9)   # coords round trip
w = coords.normalize(rng.normal(size=(50, 3)) * [1, 1, 0] + [0, 0, 1])
assert np.allclose(coords.dirs_to_half_diff(w, w)[2], 0.0)               # collocated: theta_d = 0

# a MERL .binary file written and read back through uvbrdf.brdf.merl
vals = np.full((MERL_GRID.size, 3), -1.0)
above = MERL_GRID.above_horizon()
vals[above] = [0.1, 0.2, 0.3]
with tempfile.TemporaryDirectory() as tmp:
    p = os.path.join(tmp, "test.binary")
    write_merl(p, TabulatedBRDF(MERL_GRID, vals, "test"))
    assert os.path.getsize(p) == 34_992_012
    back = read_merl(p)
    assert np.allclose(back.values[above], vals[above], rtol=1e-12)
    assert not back.measured[~above].any()

# %%
# library shapes, horizon convention, traits
assert lib.table.dtype == np.float32 and lib.table.shape == (len(lib), lib.grid.size, 3)
assert len(lib) >= 90 and set(lib.traits) == set(TRAITS)
assert np.all(lib.table[:, ~lib.grid.above_horizon()] == -1)
assert len(MERL_TRAITS) == 100 and set(MERL_TRAITS.values()) == set(TRAITS)
# the sphere of a Lambertian material follows the cosine law under a collocated light
n_, m_ = sphere_normals(64)
img = render_sphere(Lambert(albedo=0.5), size=64)
assert np.allclose(img[m_, 0], 0.5 / np.pi * n_[m_, 2], atol=1e-6)
# metals are far brighter at theta_h = 0 than diffuse paints; all slices positive
assert uni[lib.index("synth-gold-sharp"), 0, 1] > 100 * uni[lib.index("synth-white-paint"), 0, 1]
assert 10 < peaks["gold-sharp"] < 1000                    # "tens of 1/sr" in the text
assert np.all(uni > 0)
if merl:
    assert len(merl) == 100 and merl.traits == [MERL_TRAITS[n] for n in merl.names]
print("all checks passed")
