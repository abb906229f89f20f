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
# # 05 — Surface, relighting, material editing and material-trait maps
#
# *Hui et al., "Reflectance Capture using Univariate Sampling of BRDFs", ICCV 2017 — Sec. 5.1
# (3-D surface, relighting) and Sec. 5.2 (material editing, Fig. 6; material traits, Fig. 7).*
#
# Chapter 04 turned a stack of flash photos into per-pixel normals $\hat{\mathbf n}_p$ and
# SV-BRDFs $\hat\rho_p = \hat D\hat{\mathbf c}_p$ (abundances of $K$ library exemplars). This
# chapter uses that result the way the paper does: it integrates the normals into a 3-D surface,
# re-renders the sample under lights the capture never used, edits materials region by region
# and maps *material traits* (metal, fabric/diffuse paint, acrylic/plastic). Everything runs on a
# simulated capture, so each application is compared with the simulator's ground truth; a
# second, "oracle" reconstruction holding the true normals and abundances separates what the
# application code loses from what the reconstruction got wrong.

# %%
# %matplotlib inline
import os
import time
import warnings
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from uvbrdf.apply import (
    edit,  # noqa: E402
    explore,
    relight,
    traits,
)
from uvbrdf.capture.image_formation import difference_angle  # noqa: E402
from uvbrdf.capture.simulator.scene import make_scene  # noqa: E402
from uvbrdf.capture.simulator.simulate import simulate_rectified_stack  # noqa: E402
from uvbrdf.common.colour import linear_to_srgb8, percentile_exposure  # noqa: E402
from uvbrdf.common.metrics import angular_error, relative_rmse  # noqa: E402
from uvbrdf.common.prose import say  # noqa: E402
from uvbrdf.library.core import load_library  # noqa: E402
from uvbrdf.library.synthetic import TRAITS  # noqa: E402
from uvbrdf.surface import mesh as export
from uvbrdf.svbrdf.pipeline import reconstruct  # noqa: E402

plt.rcParams.update({"figure.dpi": 80, "font.size": 9})
warnings.filterwarnings("ignore", message="IProgress not found")  # tqdm without ipywidgets
T0 = time.time()
OUT = Path("outputs") / "05_surface_and_applications"   # next to this notebook
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## 0. A capture and its reconstruction
#
# A 40 mm sample on a 64 x 64 grid with the default relief — bumps, ridges, a dome and
# embossed "UV" letters (the cell prints the pixel size and the relief) — made of four library
# materials from all three trait groups; 40 hand-held flash photos with 1 % shot noise, as
# perfect alignment would give them (chapter 03 shows the alignment). The reconstruction uses
# the package's default options (K = 10 exemplars, coarse-to-fine normal search,
# cross-validated priors) with the whole synthetic library as dictionary, so the four true
# materials are among its atoms. That is the easy case: the method's real use is on materials
# its dictionary does not contain, so a second reconstruction of the same photos uses the
# library *without* the four true materials, and every application below is shown on both.

# %%
lib = load_library("synthetic", "coarse", progress=False)
scene = make_scene("default", lib, size_mm=40, resolution=64, seed=3)
stack, gt = simulate_rectified_stack(lib, scene, n_photos=40, noise=0.01, seed=1, n_novel=4)
t = time.time()
rec = reconstruct(stack, lib)
T_REC = time.time() - t
lib_out = lib.without(list(gt.material_names))     # the true materials left out
t = time.time()
rec_out = reconstruct(stack, lib_out)
T_REC_OUT = time.time() - t

# the oracle: the same geometry with the true (hence certain) normals and the true abundances
rows = [lib.index(n) for n in gt.material_names]
oracle = replace(rec, normals=gt.normals, normal_uncertainty=np.zeros(rec.shape, np.float32),
                 exemplar_names=list(gt.material_names),
                 exemplar_table=lib.table[rows],
                 abundances=np.repeat(gt.abundances[..., None], 3, axis=-1))
err_n = np.degrees(angular_error(rec.normals, gt.normals))
err_n_out = np.degrees(angular_error(rec_out.normals, gt.normals))
roles = scene.meta["roles"]
print(f"{rec.shape[0]} x {rec.shape[1]} px of {1e3 * stack.pixel_size:.3f} mm, relief "
      f"{1e3 * np.ptp(gt.height):.2f} mm from lowest to highest point")
print(f"reconstructed {rec.shape[0]}x{rec.shape[1]} px from {stack.n_photos} photos in "
      f"{T_REC:.0f} s; median normal error {np.median(err_n):.2f} deg "
      f"(true materials left out of the dictionary: {np.median(err_n_out):.2f} deg, "
      f"{T_REC_OUT:.0f} s)")
for role, name in roles.items():
    print(f"  {role:8s} {name:26s} {lib.traits[lib.index(name)]:22s} "
          f"{'an exemplar' if name in rec.exemplar_names else 'NOT an exemplar'}")
print("exemplars:", ", ".join(n.removeprefix("synth-") for n in rec.exemplar_names))
print("exemplars without the true materials:",
      ", ".join(n.removeprefix("synth-") for n in rec_out.exemplar_names))

# %% [markdown]
# ## 1. The 3-D surface (Sec. 5.1)
#
# "We integrate the estimated normals using Poisson reconstruction [1] to obtain the 3D
# surface." A normal gives the surface gradient $p = \partial_x h = -n_x/n_z$,
# $q = \partial_y h = -n_y/n_z$, and the height is the least-squares solution
#
# $$\hat h = \arg\min_h \sum_p w_p\,\lVert\nabla h(p) - (p_p, q_p)\rVert^2 ,$$
#
# for $w_p = 1$ the Neumann Poisson equation $\nabla^2 h = \partial_x p + \partial_y q$, solved
# exactly by a cosine transform (`uvbrdf.surface.integrate`). With confidence weights
# $w_p = \sigma_0^2/(\sigma_p^2 + \sigma_0^2)$ from each normal's standard deviation $\sigma_p$
# (a Laplace estimate stored with the reconstruction, $\sigma_0 = 0.5^\circ$), doubtful normals
# first borrow from their confident neighbours (normalised convolution) and then count less
# (weighted conjugate gradients): `export.surface_from_reconstruction`. The height is known up
# to a constant; both sides are compared with zero mean.

# %%
h_true = gt.height - gt.height.mean()
h_rec = export.surface_from_reconstruction(rec)                 # confidence weighted
h_plain = export.surface_from_reconstruction(rec, weights=None)  # plain Poisson
h_orc = export.surface_from_reconstruction(oracle)
h_out = export.surface_from_reconstruction(rec_out)
relief = float(np.ptp(gt.height))


def rms_um(h):
    return 1e6 * float(np.sqrt(np.mean((h - h_true) ** 2)))


surf = {"weighted": rms_um(h_rec), "plain": rms_um(h_plain), "oracle": rms_um(h_orc),
        "out of dictionary": rms_um(h_out), "flat plane": rms_um(np.zeros_like(h_true))}
print(f"relief {relief * 1e3:.2f} mm peak to peak; RMS height error (um): "
      + ", ".join(f"{k} {v:.0f}" for k, v in surf.items()))
print("as a share of the relief: " + ", ".join(f"{k} {v / (relief * 1e6):.1%}"
                                               for k, v in surf.items()))
mesh_file = export.save_mesh(export.surface_mesh(rec, h_rec), OUT / "surface.ply")
print(f"mesh: {mesh_file}, {mesh_file.stat().st_size // 1024} kB (open it in any mesh viewer)")

# %%
img_rec = export.surface_image(rec, h_rec, z_scale=8, window_size=(400, 300))
img_true = export.surface_image(oracle, h_true, z_scale=8, window_size=(400, 300))
row = int(np.argmax(np.ptp(gt.height, axis=1)))
x_mm = (rec.world_points[row, :, 0] - rec.world_points[row, 0, 0]) * 1e3
fig, ax = plt.subplots(1, 3, figsize=(12, 3.2), gridspec_kw={"width_ratios": [1, 1, 1.2]})
ax[0].imshow(img_rec[20:-20, 40:-40])
ax[0].set_title("reconstructed surface (8x relief)")
ax[1].imshow(img_true[20:-20, 40:-40])
ax[1].set_title("true surface (8x relief)")
for a in ax[:2]:
    a.axis("off")
ax[2].plot(x_mm, h_true[row] * 1e3, "k", label="truth")
ax[2].plot(x_mm, h_rec[row] * 1e3, label="reconstruction, weighted")
ax[2].plot(x_mm, h_plain[row] * 1e3, ":", label="reconstruction, plain")
ax[2].plot(x_mm, h_orc[row] * 1e3, "--", lw=0.8, label="oracle normals")
ax[2].plot(x_mm, h_out[row] * 1e3, "-.", lw=0.8, label="out of dictionary")
ax[2].set_xlabel("x (mm)")
ax[2].set_ylabel("height (mm)")
ax[2].legend(fontsize=7)
ax[2].set_title(f"profile along row {row}")
fig.tight_layout()
plt.show()

# %% [markdown]
# The reconstructed surface from four sides (the sample turned by 90 degrees between views,
# relief exaggerated 8 times, textured with the reconstruction's albedo):

# %%
fig = explore.surface_stills(rec, h_rec, z_scale=8)
plt.show()

# %% [markdown]
# Integration itself is accurate: the true normals come back to the true height within a small
# share of the relief (the oracle's RMS error, printed above in micrometres and as a share of the
# relief; what is left is the difference between the simulator's central differences and the
# solver's forward differences). The reconstructed
# surface keeps the shape — the dome, bumps and letters are where they should be — but its
# error is set by the normals: a bias of a degree or two over a region integrates into tens of
# micrometres, and any systematic flattening of the normals by the reconstruction's priors
# shows up directly as a shallower surface. Confidence weighting only helps where the
# reconstruction *knows* its normals are poor (a unit test requires it to remove at least 90 %
# of the damage done by scattered bad normals, `tests/test_apply.py`); it cannot undo a
# confident bias.
#
# ## 2. Relighting
#
# With $\hat{\mathbf n}_p$ and the full 3-D exemplar tables the sample renders for any camera
# $\mathbf C$ and point light $\mathbf L$,
# $I_p = E\,\hat\rho_p(\theta_h,\theta_d,\phi_d)\,(\hat{\mathbf n}_p\cdot\mathbf l)^+ /
# \lVert\mathbf L-\mathbf x_p\rVert^2$. The simulator kept four renderings of the true sample
# under lights 10-15 cm away from a camera 30 cm above the sample — views the capture never
# had (their difference angles $\theta_d$ beside the flash photos' are printed below), like the
# paper's Fig. 5e.

# %%
frames = relight.relight_sequence(rec, gt.novel_camera_positions, gt.novel_light_positions,
                                  gt.novel_light_intensities, progress=False)
frames_orc = relight.relight_sequence(oracle, gt.novel_camera_positions,
                                      gt.novel_light_positions, gt.novel_light_intensities,
                                      progress=False)
frames_out = relight.relight_sequence(rec_out, gt.novel_camera_positions,
                                      gt.novel_light_positions, gt.novel_light_intensities,
                                      progress=False)
rel = {name: [relative_rmse(f, g) for f, g in zip(fr, gt.novel_images, strict=True)]
       for name, fr in (("reconstruction", frames), ("out of dictionary", frames_out),
                        ("oracle", frames_orc))}
rel_err, rel_orc, rel_out = rel["reconstruction"], rel["oracle"], rel["out of dictionary"]
for name, errs in rel.items():
    print(f"relative RMS error per novel light, {name:18s}: "
          + ", ".join(f"{e:.3f}" for e in errs))
lab = gt.labels
per_material = {}
for role, name in roles.items():
    k = list(gt.material_names).index(name)
    per_material[role] = [np.mean([relative_rmse(f[lab == k], g[lab == k])
                                   for f, g in zip(fr, gt.novel_images, strict=True)])
                          for fr in (frames, frames_out)]
print("per material (mean over lights), in / out of dictionary: "
      + ", ".join(f"{r} {v[0]:.3f} / {v[1]:.3f}" for r, v in per_material.items()))
td_flash = np.degrees(difference_angle(stack.world_points, stack.camera_positions,
                                       stack.light_positions))
td_novel = np.degrees(difference_angle(stack.world_points, gt.novel_camera_positions,
                                       gt.novel_light_positions))
print(f"difference angle theta_d: novel lights {td_novel.min():.1f}-{td_novel.max():.1f} deg, "
      f"flash photos at most {td_flash.max():.2f} deg")
e = percentile_exposure(gt.novel_images)
rows_relit = (("truth", gt.novel_images, None), ("relit reconstruction", frames, rel_err),
              ("relit, out of the dictionary", frames_out, rel_out))
fig, ax = plt.subplots(3, len(frames), figsize=(12, 9.3), layout="constrained")
for r_i, (name, imgs, errs) in enumerate(rows_relit):
    for j, img in enumerate(imgs):
        a = ax[r_i, j]
        a.imshow(linear_to_srgb8(img * e), interpolation="nearest")
        a.set_xticks([]), a.set_yticks([])
        if errs is not None:
            a.text(0.03, 0.97, f"rel. RMSE {errs[j]:.3f}", transform=a.transAxes, va="top",
                   fontsize=9, color="w", bbox=dict(facecolor="k", alpha=0.6, lw=0))
        if r_i == 0:
            a.set_title(f"novel light {j}", fontsize=9)
    ax[r_i, 0].set_ylabel(name, fontsize=9)
fig.suptitle("novel lights, one exposure for all images (error: relative RMSE of the linear "
             "image against the truth)", fontsize=10)
plt.show()
orbit = relight.light_orbit(8, radius=0.08, height=0.25, camera_height=0.30)
orbit_frames = relight.relight_sequence(rec, orbit["camera_positions"],
                                        orbit["light_positions"], progress=False)
fig, ax = plt.subplots(figsize=(12, 6.4))
ax.imshow(relight.contact_sheet(orbit_frames, columns=4))
ax.set_title("a light orbit (8 cm radius, 25 cm high), common exposure")
ax.axis("off")
fig.tight_layout()
plt.show()
ratio_out = {r: v[1] / v[0] for r, v in per_material.items()}
glossy = max(per_material, key=lambda r: per_material[r][1])
say(f"""
    Out of the dictionary every material relights worse: its error grows by a factor of
    {min(ratio_out.values()):.1f} to {max(ratio_out.values()):.1f} (per material:
    {', '.join(f"{r} ({roles[r].removeprefix('synth-')}) {v:.1f}x" for r, v in
               ratio_out.items())}). The matte {roles['left'].removeprefix('synth-')} loses as
    much as the others in proportion ({per_material['left'][0]:.3f} ->
    {per_material['left'][1]:.3f}); what differs is the absolute error, largest on
    {roles[glossy].removeprefix('synth-')} ({per_material[glossy][0]:.3f} ->
    {per_material[glossy][1]:.3f}).
    """)

# %% [markdown]
# The oracle's residual (a few tenths of a percent) is what the renderer gives away by
# placing every pixel on the plane $z = 0$ instead of at its true height. With the true
# materials in the dictionary (all four are exemplars, Sec. 0) what is left is the normals:
# under a light away from the camera the energy of these images sits in the highlights of a
# few tilted pixels, which a fraction of a degree of normal error moves off their pixel
# (chapter 04 measures this), so the glossiest materials carry the largest per-material error.
# Without the true materials the exemplars only imitate them on the univariate slice, and the
# novel lights, which see the BRDFs at difference angles the flash photos never did, show it:
# the out-of-dictionary errors are larger on every material by a similar factor (above), and
# the largest absolute errors sit on the glossiest material, whose imitations' lobes brighten
# at larger difference angles where the true one does not.
#
# ## 3. Material editing (Sec. 5.2, Fig. 6)
#
# A pixel's BRDF is linear in its abundances, so the mean BRDF of a region $R$ is the BRDF of
# its mean abundances: $\bar\rho_R = \hat D\,\bar{\mathbf c}_R$ with
# $\bar{\mathbf c}_R = |R|^{-1}\sum_{p\in R}\hat{\mathbf c}_p$ (per channel). *Swapping* two
# regions gives each the other's $\bar{\mathbf c}$; *transferring* gives a region the mean
# BRDF of a region of another reconstruction, on the union of both exemplar sets. The edited
# sample is rendered with the original normals and lights. Here the regions are the ones a user
# would paint — the left background and the letters (taken from the simulator's labels) — and
# the source of the transfer is a second capture: a small flat sample of blue metallic paint
# (20 photos), reconstructed with the same defaults.

# %%
lab = gt.labels
idx = {role: list(gt.material_names).index(name) for role, name in roles.items()}
left, letters, disc = lab == idx["left"], lab == idx["letters"], lab == idx["disc"]
swapped = edit.swap_materials(rec, left, letters)

paint_scene = make_scene("flat", lib, size_mm=20, resolution=24, seed=5,
                         materials=["synth-blue-metallic-paint"])
paint_stack, _ = simulate_rectified_stack(lib, paint_scene, n_photos=20, noise=0.01, seed=2,
                                          n_novel=1)
t = time.time()
paint = reconstruct(paint_stack, lib)
T_REC2 = time.time() - t
transferred = edit.transfer_material(rec, disc, paint, np.ones(paint.shape, bool))
cam, light = gt.novel_camera_positions[0], gt.novel_light_positions[0]
E = gt.novel_light_intensities[0]
views = {name: relight.relight(r, cam, light, E)
         for name, r in [("reconstruction", rec), ("letters <-> background", swapped),
                         ("disc <- blue metallic paint", transferred)]}
added = transferred.exemplar_names[rec.n_exemplars:]
print(f"source reconstructed in {T_REC2:.0f} s; the transfer added {len(added)} exemplars "
      f"(union of {rec.n_exemplars} + {paint.n_exemplars} -> {transferred.n_exemplars})")

# %%
ex = percentile_exposure(views["reconstruction"])
fig, ax = plt.subplots(1, 4, figsize=(12, 3.2))
for a, (name, img) in zip(ax, views.items(), strict=False):
    a.imshow(linear_to_srgb8(img * ex))
    a.set_title(name)
changed_swap = np.any(views["letters <-> background"] != views["reconstruction"], axis=-1)
changed_tr = np.any(np.abs(views["disc <- blue metallic paint"] - views["reconstruction"])
                    > 1e-6 * views["reconstruction"].max(), axis=-1)
ax[3].imshow(np.stack([changed_swap, changed_tr, np.zeros_like(changed_tr)], -1).astype(float))
ax[3].set_title("changed pixels: swap (red), transfer (green)")
for a in ax:
    a.axis("off")
fig.tight_layout()

# %% [markdown]
# Rendering is per pixel, so an edit changes exactly the pixels of its regions and nothing
# else (right panel), and the letters keep their embossed shading because the normals are the
# reconstruction's. A swapped region loses its own spatial variation: every pixel gets the
# region's *mean* BRDF, as in the paper.
#
# ## 4. Material traits (Sec. 5.2, Fig. 7)
#
# Each library material carries a trait label (the paper's groups: metal + metallic paint,
# fabric + diffuse paint, acrylic + plastic). For a trait group $M_i$ the paper maps
#
# $$m_p^i = \frac{\sum_{j\in M_i} c_p(j)}{\sum_k c_p(k)} .$$
#
# Abundances of atoms of very different brightness are not comparable — one unit of a black
# plastic reflects a hundredth of what one unit of white paint does — so each abundance is
# weighted by its atom's directional albedo at normal incidence,
# $a_k = \int_{\Omega^+}\rho_k(\mathbf n,\omega_o)\cos\theta_o\,d\omega_o$, and summed over R, G
# and B: $m_p^i$ is then *the fraction of the pixel's reflected energy that comes from
# materials of trait $i$* (`traits.trait_maps`, `weighting="energy"`). The ground truth applies
# the same definition to the simulator's abundances over the true materials; each pixel's
# label is its dominant trait. Accuracy is measured on all pixels and on "pure" pixels (one
# true material above 95 %, away from blend bands and edges).

# %%
m_rec = traits.trait_maps(rec, lib)
m_raw = traits.trait_maps(rec, lib, weighting="none")
m_true = traits.scene_trait_maps(gt.abundances, gt.material_names, lib)
m_orc = traits.trait_maps(oracle, lib)
m_out = traits.trait_maps(rec_out, lib_out)      # traits of materials the dictionary never saw
seg_rec, seg_true = traits.trait_segmentation(m_rec), traits.trait_segmentation(m_true)
seg_out = traits.trait_segmentation(m_out)
pure = gt.abundances.max(axis=-1) > 0.95
acc = {"all": traits.segmentation_accuracy(seg_rec, seg_true),
       "pure": traits.segmentation_accuracy(seg_rec, seg_true, pure),
       "pure, unweighted": traits.segmentation_accuracy(traits.trait_segmentation(m_raw),
                                                        seg_true, pure),
       "oracle": traits.segmentation_accuracy(traits.trait_segmentation(m_orc), seg_true),
       "out of dictionary, all": traits.segmentation_accuracy(seg_out, seg_true),
       "out of dictionary, pure": traits.segmentation_accuracy(seg_out, seg_true, pure)}
acc_material = {role: float(np.mean(seg_out[(lab == idx[role]) & pure]
                                    == seg_true[(lab == idx[role]) & pure]))
                for role in roles}
print("trait segmentation accuracy: " + ", ".join(f"{k} {v:.3f}" for k, v in acc.items()))
print("mean |m_rec - m_true| per trait: "
      + ", ".join(f"{g} {v:.3f}" for g, v in zip(TRAITS, np.abs(m_rec - m_true).mean((0, 1)),
                                                 strict=True)))

print("out of dictionary, pure pixels classified right per material: "
      + ", ".join(f"{r} ({lib.traits[lib.index(roles[r])]}) {v:.2f}"
                  for r, v in acc_material.items()))

# %% [markdown]
# Fig. 7's top panel: the trait fractions $m_p^i$ of two pixels, one inside a region of one
# material and one in a blend band between two, for the reconstruction, the out-of-dictionary
# reconstruction and the truth.

# %%
blend = (gt.abundances.max(-1) < 0.7) & (gt.abundances.max(-1) > 0.3)
pix = {"pure pixel": tuple(np.argwhere(pure & (lab == idx["disc"]))[0]),
       "blend pixel": tuple(np.argwhere(blend)[len(np.argwhere(blend)) // 2])}
fig, ax = plt.subplots(1, 2, figsize=(10, 2.8), sharey=True)
xb = np.arange(len(TRAITS))
for a, (pname, (pr, pc)) in zip(ax, pix.items(), strict=True):
    for j, (name, m) in enumerate([("reconstruction", m_rec), ("out of dictionary", m_out),
                                   ("truth", m_true)]):
        a.bar(xb + (j - 1) * 0.27, m[pr, pc], width=0.27, label=name)
    a.set_xticks(xb, [t.replace("+", " + ") for t in TRAITS], fontsize=7)
    a.set_title(f"{pname} (row {pr}, column {pc})", fontsize=8)
ax[0].set_ylabel("trait fraction $m_p^i$")
ax[0].legend(fontsize=7)
fig.tight_layout()
plt.show()

# %%
fig, ax = plt.subplots(3, 4, figsize=(12, 8.4))
for r, (name, m) in enumerate([("reconstruction", m_rec), ("out of dictionary", m_out),
                               ("truth", m_true)]):
    for i, g in enumerate(TRAITS):
        im = ax[r, i].imshow(m[..., i], cmap="gray", vmin=0, vmax=1)
        ax[r, i].set_title(f"{name}: {g}", fontsize=8)
        fig.colorbar(im, ax=ax[r, i], fraction=0.046, label="fraction of reflected energy")
    ax[r, 3].imshow(traits.trait_false_colour(m))
    ax[r, 3].set_title(f"{name}: traits in false colour", fontsize=8)
for a in ax.ravel():
    a.set_xticks([]), a.set_yticks([])
fig.legend(handles=[Patch(color=traits.TRAIT_COLOURS[g], label=g.replace("+", " + "))
                    for g in TRAITS], loc="lower right", ncol=3, fontsize=8,
           title="false colour: each trait's colour, mixed by its fraction")
fig.tight_layout(rect=(0, 0.05, 1, 1))

# %% [markdown]
# A trait map is only as good as the exemplars: a pixel's trait comes from the labels of the
# exemplars it is explained by, so a material the dictionary lacks is attributed to the trait of
# whichever atoms imitate it best on the univariate slice. With the true abundances (oracle) the
# maps are exactly the ground truth. Out of the dictionary the traits of the unseen materials
# follow from the atoms that imitate them (the exemplars printed in Sec. 0): a pure pixel keeps
# its trait when the atoms that reproduce its univariate slice are of the same kind, which holds
# for most pure pixels of every material here (the per-material line), and fails where an atom
# of another kind imitates the slice as well. A trait map of a material outside the dictionary
# is only as right as the dictionary's nearest imitations.
#
# ## 5. Game-engine maps (PBR export)
#
# For engines that use a metallic-roughness material the reconstruction is exported as a base
# colour (the diffuse floor $\pi\hat\rho_p$ at $\theta_h = 60^\circ$, or for metals the albedo),
# a metallic map (here: the metal trait fraction), a roughness from the half width of each
# pixel's univariate lobe (inverting a GGX lobe's half maximum) and a tangent-space normal map
# (`export.pbr_maps`, `export.save_pbr_maps`). This is a display approximation: the engine's
# GGX model is not the tabulated BRDF.

# %%
pbr = export.pbr_maps(rec, metallic=m_rec[..., TRAITS.index("metal+metallic-paint")])
pbr_files = export.save_pbr_maps(pbr, OUT / "pbr")
fig, ax = plt.subplots(1, 4, figsize=(12, 3.0))
ax[0].imshow(linear_to_srgb8(pbr["base_color"]))
ax[0].set_title("base colour (sRGB)")
im = ax[1].imshow(pbr["metallic"], cmap="gray", vmin=0, vmax=1)
ax[1].set_title("metallic")
fig.colorbar(im, ax=ax[1], fraction=0.046, label="metalness (0-1)")
im = ax[2].imshow(pbr["roughness"], cmap="gray", vmin=0, vmax=1)
ax[2].set_title("roughness")
fig.colorbar(im, ax=ax[2], fraction=0.046, label="GGX roughness (0-1)")
ax[3].imshow((pbr["normal"] + 1) / 2)
ax[3].set_title("tangent-space normal map")
for a in ax:
    a.set_xticks([]), a.set_yticks([])
fig.tight_layout()

# %% [markdown]
# ## 6. Checks
#
# * **Surface:** integrating the true normals reproduces the height within 2 % of the relief;
#   the reconstructed surface is within 15 % of the relief (RMS), clearly closer to the truth
#   than a flat plane, and confidence weighting does not make it worse (by more than 10 %).
# * **Relighting:** the oracle matches the novel-light ground truth within 2 % (relative RMS),
#   so the renderer is not what limits the relit reconstruction; the reconstruction with the
#   true materials in its dictionary relights within the bound below, and leaving them out
#   costs accuracy (Sec. 2) without breaking the normals or the surface.
# * **Editing:** swapped and transferred renders are identical to the original outside the
#   edited regions and differ inside them; the transfer's exemplar set is the union.
# * **Traits:** fractions sum to one; the oracle's maps are the ground truth; the reconstructed
#   segmentation agrees with the ground truth on at least 80 % of the pure pixels, and the
#   energy weighting is not worse than raw abundances there; out of the dictionary the traits
#   of the unseen materials are still right on most pure pixels.

# %%
assert surf["oracle"] < 0.02 * relief * 1e6, surf
assert surf["weighted"] < 0.15 * relief * 1e6, surf
assert surf["weighted"] < 0.9 * surf["flat plane"], surf
assert surf["weighted"] < 1.1 * surf["plain"], surf
assert max(rel_orc) < 0.02, rel_orc
assert max(rel_err) < 0.5 and np.mean(rel_err) < 0.25, rel_err      # the reconstruction relit
assert np.mean(rel_out) > np.mean(rel_err), (rel_out, rel_err)      # out of dictionary: worse
assert np.median(err_n_out) < 3.0 and surf["out of dictionary"] < surf["flat plane"], surf
outside = ~(left | letters)
assert np.array_equal(views["letters <-> background"][outside],
                      views["reconstruction"][outside])
assert changed_swap[left].mean() > 0.9 and changed_swap[letters].mean() > 0.9
assert np.allclose(views["disc <- blue metallic paint"][~disc], views["reconstruction"][~disc],
                   rtol=1e-5, atol=1e-6 * views["reconstruction"].max())
assert changed_tr[disc].mean() > 0.9 and not changed_tr[~disc].any()
assert set(transferred.exemplar_names) == set(rec.exemplar_names) | set(paint.exemplar_names)
assert np.allclose(m_rec.sum(-1), 1, atol=1e-5) and np.allclose(m_true.sum(-1), 1, atol=1e-5)
assert np.allclose(m_orc, m_true, atol=1e-5) and acc["oracle"] == 1.0
# energy weighting is never worse than raw abundance shares (up to one pixel in a few hundred)
assert acc["pure"] >= 0.80 and acc["pure"] >= acc["pure, unweighted"] - 0.005, acc
assert acc["out of dictionary, pure"] >= 0.6, acc                   # unseen materials' traits
assert np.mean(list(acc_material.values())) > 0.75, acc_material       # most unseen materials
print(f"all checks passed in {time.time() - T0:.0f} s")
