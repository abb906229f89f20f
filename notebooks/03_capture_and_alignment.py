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
# # 03 — Capture: the printed target, board detection and the aligned stack
#
# *Hui et al., "Reflectance Capture using Univariate Sampling of BRDFs", ICCV 2017 — Sec. 4,
# "Acquisition setup and calibration".*
#
# > "Our imaging setup consists of a nearly-collocated camera and light source, we assume the
# > intrinsic matrix of the camera is known via a one-time pre-calibration. We acquire Q
# > (typically, about 100) images at different viewpoints of a target. [...] For each view, we use
# > the four checker board patterns attached to the corners of the target to compute the
# > homography. The checker board patterns also allow us to compensate the lighting variations
# > within each captured image. Using the homography, we align pixels across different images and
# > find world coordinates of all pixels."
#
# This chapter builds that pipeline and measures it. We print a target (a sample window framed by
# four distinct checkerboards), photograph it with the simulator of
# `uvbrdf.capture.simulator.simulate` (which knows the truth), find and identify the boards in
# every photo, recover each camera pose, resample every photo onto a common metric grid of the
# sample window, and estimate each photo's flash intensity from the white squares. The result is
# the `AlignedStack` that the reconstruction (Eq. 4) consumes: per pixel, $Q$ intensities with
# known light and view directions. We then check the detector and the radiometric calibration on
# real photos.

# %%
# %matplotlib inline
import os
import shutil
import time
import warnings
from pathlib import Path

import cv2
import matplotlib.pyplot as plt
import numpy as np

from uvbrdf.brdf.coords import dirs_to_half_diff
from uvbrdf.capture.alignment import align, detect, radiometry
from uvbrdf.capture.alignment import pose as camera_pose
from uvbrdf.capture.files import capture_io, exif
from uvbrdf.capture.printed_target import target, target_layout
from uvbrdf.capture.simulator.ground_truth import GroundTruth
from uvbrdf.capture.simulator.simulate import simulate_capture
from uvbrdf.common import colour
from uvbrdf.library.core import load_library

plt.rcParams.update({"figure.dpi": 80, "font.size": 9})
warnings.filterwarnings("ignore", message="IProgress not found")  # tqdm without ipywidgets
T0 = time.time()
OUT = Path("outputs") / "03_capture_and_alignment"   # the target, capture and stack, kept
shutil.rmtree(OUT, ignore_errors=True)
OUT.mkdir(parents=True)

# %% [markdown]
# ## 1. The printed target
#
# World frame: the target is the plane $z=0$, the origin at the centre of the sample window,
# $x$ to the right, $y$ up the page, $+z$ towards the camera (metres). Two boards sit above the
# window and two below, each one square of white paper away from it. Their inner-corner patterns
# $(5,4)$, $(4,3)$, $(3,6)$, $(6,5)$ differ as unordered pairs, so a board is identified by its
# pattern whatever the photo's rotation, and each has $\text{cols}+\text{rows}$ odd, so its two
# outer corner squares differ in colour and a 180° turn is visible on the board itself.
# `uvbrdf target --paper A4 --out target.pdf` writes the PDF at exact physical size, a 300 dpi
# PNG and the layout JSON; `target.albedo_at` is the printed reflectance (of paper and ink,
# printed below) that the simulator renders.

# %%
layout = target_layout.default_layout("A4")
paths = target.write_target(layout, OUT / "target.pdf", dpi=60)
page = target.render_target(layout, dpi=60)
fig, ax = plt.subplots(figsize=(3.4, 4.6))
pw, ph = layout.paper_size
ax.imshow(page, cmap="gray", extent=(-pw / 2 * 1e3, pw / 2 * 1e3, -ph / 2 * 1e3, ph / 2 * 1e3))
for b in layout.boards:
    x0, x1, y0, y1 = b.bounds()
    ax.text((x0 + x1) / 2 * 1e3, (y1 if b.id[0] == "T" else y0) * 1e3 + (6 if b.id[0] == "T"
            else -9), f"{b.id} {b.cols}x{b.rows}", ha="center", color="C3", fontsize=8)
    c0 = b.corners()[0]
    ax.plot(c0[0] * 1e3, c0[1] * 1e3, "o", color="C3", ms=3)
ax.set_xlabel("x (mm)")
ax.set_ylabel("y (mm)")
ax.set_title("A4 target (red dot: corner 0 of each board)")
plt.show()
print({k: p.name for k, p in paths.items()},
      f"square {layout.boards[0].square * 1e3:g} mm, window "
      f"{layout.window_size[0] * 1e3:g} x {layout.window_size[1] * 1e3:g} mm; printed "
      f"albedo: paper {layout.albedo_white:g}, ink {layout.albedo_black:g}")

# %% [markdown]
# ## 2. Simulated hand-held flash photos
#
# The simulator places a synthetic sample (four library materials, relief of a few tenths of a
# millimetre) in the window and renders 640 x 480 photos from hand-held poses 15-40 cm away,
# with a flash 1 cm beside the lens whose intensity falls off as $\cos^2\alpha$ about the optical
# axis, auto-exposure, shot and read noise, 16-bit linear PNG. It records the true poses and
# light intensities in `gt.npz`. (A small capture keeps this notebook fast; the paper uses ~100
# photos.)

# %%
lib = load_library("synthetic", "coarse", progress=False)
t = time.time()
cap_dir = simulate_capture(OUT / "capture", lib, n_photos=12, supersample=2,
                           scene_resolution=100, n_novel=1, seed=3)
sim_s = time.time() - t
cap = capture_io.read_capture(cap_dir)
gt = GroundTruth.load(cap_dir / "gt.npz")
fig, axs = plt.subplots(1, 4, figsize=(11, 2.4), sharey=True)
for ax, i in zip(axs, (0, 3, 6, 9), strict=True):
    ax.imshow(colour.linear_to_srgb(cap.read_photo(i) / 0.6))
    C = gt.camera_positions[i]
    ax.set_title(f"photo {i}: camera at {np.linalg.norm(C) * 100:.0f} cm (sRGB)", fontsize=8)
    ax.set_xlabel("u (px)", fontsize=8)
axs[0].set_ylabel("v (px)", fontsize=8)
plt.show()
print(f"{len(cap)} photos simulated in {sim_s:.0f} s; encoding {cap.encoding}, flash offset "
      f"{cap.flash_offset.tolist()} m, falloff k = {cap.falloff_exponent}")

# %% [markdown]
# ## 3. Finding and identifying the boards
#
# `detect.find_checkerboard` wraps OpenCV's sector-based detector (`findChessboardCornersSB`)
# and refines the corners with `cornerSubPix` on a slightly blurred image. `detect.detect_boards`
# searches each pattern, largest first (a small pattern also occurs *inside* a larger board),
# keeps a detection only if its squares alternate and a white quiet zone surrounds it, masks it
# and searches on; once one board is known, the others are first searched where it predicts
# them. The corner order is then fixed from the board's own colours and the camera's handedness,
# and the correspondences to the world corners of the layout give a homography and, with the
# intrinsics, the camera pose (planar PnP, refined by Levenberg-Marquardt).

# %%
photo = cap.read_photo(3)
det = detect.detect_boards(photo, layout)
fig, ax = plt.subplots(figsize=(4.6, 3.5))
ax.imshow(colour.linear_to_srgb(photo / 0.6))
for k, (bid, d) in enumerate(sorted(det.items())):
    p = d.image_points
    ax.plot(p[:, 0], p[:, 1], ".-", color=f"C{k}", ms=2, lw=0.6)
    ax.plot(p[0, 0], p[0, 1], "o", color=f"C{k}", ms=5, mfc="none")
    ax.text(p[:, 0].mean(), p[:, 1].min() - 8, bid, color=f"C{k}", ha="center", fontsize=9)
ax.set_title("photo 3: boards found, corner 0 circled")
ax.set(xlabel="u (px)", ylabel="v (px)")
plt.show()
pose = camera_pose.estimate_pose(np.concatenate([d.object_points for d in det.values()]),
                                 np.concatenate([d.image_points for d in det.values()]),
                                 cap.camera.K, cap.camera.dist)
print(f"boards {sorted(det)}; {sum(len(d.image_points) for d in det.values())} corners; "
      f"PnP reprojection RMS {pose.rms:.3f} px")

# %% [markdown]
# ## 4. The aligned stack
#
# `align.align_capture` runs this for every photo, drops photos whose boards are not all found,
# that are blurred or mostly saturated, and resamples each photo at the projections of a metric
# grid over the window (`cv2.remap`, bilinear on linear intensities, lens distortion included).
# The flash sits at $\mathbf C_q + R_q^\top\mathbf o$. Its intensity $E_q$ comes from the white
# squares: paper is Lambertian with known albedo $a_w$, so each white square gives
#
# $$E_q = \frac{I_s\, r_s^2}{(a_w/\pi)\,\cos\theta_s\,\cos^k\alpha_s},$$
#
# the irradiance model of the stack (`uvbrdf.capture.stack`), and the median over squares is robust
# to
# a square that is occluded or saturated. Invalid pixels (red outlines below): outside the
# photo, saturated ($\geq 0.98$ of white, e.g. a specular highlight) or darker than the sensor's
# noise floor.

# %%
t = time.time()
# a photo that cannot be aligned is dropped with a warning naming it and why (none here)
stack = align.align_capture(cap_dir, pixel_size_m=0.5e-3, progress=False)
align_s = time.time() - t
fig, axs = plt.subplots(1, 4, figsize=(9, 2.4))
for ax, k in zip(axs, (0, 3, 6, 9), strict=True):
    ax.imshow(colour.linear_to_srgb(stack.intensities[k] / 0.4),
              extent=(-50, 50, -50, 50))
    ax.contour(np.linspace(-50, 50, stack.shape[1]), np.linspace(50, -50, stack.shape[0]),
               ~stack.valid[k], levels=[0.5], colors="r", linewidths=0.5)
    ax.set_title(f"rectified photo {k} (sRGB)", fontsize=8)
    ax.set_xlabel("x (mm)")
axs[0].set_ylabel("y (mm)")
axs[-1].plot([], [], "r-", lw=0.8, label="invalid pixels")
axs[-1].legend(loc="lower right", fontsize=7)
plt.show()
print("invalid: saturated at >= "
      f"{align.AlignOptions().saturation:g} of white")
print(f"stack {stack.intensities.shape} ({stack.pixel_size * 1e3:g} mm/pixel) from "
      f"{len(cap)} photos in {align_s:.0f} s; kept {stack.n_photos}, dropped "
      f"{len(stack.meta['dropped'])}; valid {100 * stack.valid.mean():.1f} %")

# %% [markdown]
# ## 5. Light and view directions per pixel
#
# The stack's `geometry()` gives, per photo and pixel, the unit light and view directions (from
# the world points to the flash and the camera) and the irradiance factor
# $E_q\cos^k\alpha/r^2$. In the flat frame ($\mathbf n = \mathbf z$), the Rusinkiewicz angles of
# (light, view) show which part of the BRDF each pixel samples: $\theta_h$ sweeps across the
# window within one photo, and $\theta_d$ stays small (a nearly collocated flash) -- the
# univariate slice of Sec. 3.

# %%
geo = stack.geometry(photos=[0, 3, 6, 9])
th, _, td, _ = dirs_to_half_diff(geo.light_dirs, geo.view_dirs)
fig, axs = plt.subplots(1, 5, figsize=(11, 2.6), gridspec_kw={"width_ratios": [1, 1, 1, 1, 0.06]})
for ax, k, im in zip(axs[:4], (0, 3, 6, 9), np.degrees(th), strict=True):
    h = ax.imshow(im, extent=(-50, 50, -50, 50), cmap="viridis", vmin=0, vmax=40)
    ax.set_title(rf"$\theta_h$ (flat normal), photo {k}", fontsize=8)
    ax.set_xlabel("x (mm)")
axs[0].set_ylabel("y (mm)")
fig.colorbar(h, cax=axs[4], label=r"$\theta_h$ (deg)")
fig.tight_layout()
plt.show()
print(f"theta_h over the four photos: {np.degrees(th).min():.1f}-{np.degrees(th).max():.1f} deg;"
      f" theta_d <= {np.degrees(td).max():.2f} deg")

# %% [markdown]
# ## 6. Accuracy against the simulator's ground truth
#
# For every kept photo: the camera-centre error, the rotation error, the registration error
# (how far, in photo pixels, the estimated camera sees each world point of the window from where
# the true camera sees it: the misalignment of the rectified photo), the light-intensity error
# and how well one $E_q$ predicts every white square (the Lambertian check of the compensation).

# %%
err = align.alignment_errors(stack, gt)
rows = [("camera centre (mm)", "centre_mm", 1), ("rotation (deg)", "rotation_deg", 1),
        ("registration RMS (px)", "registration_px", 1), ("E_q vs truth (%)", "light_rel", 100),
        ("white squares predicted (%)", "white_rel", 100)]
print(f"{'':30s}{'median':>9s}{'max':>9s}")
for name, key, scale in rows:
    v = err[key] * scale
    print(f"{name:30s}{np.median(v):9.3f}{np.max(v):9.3f}")
print(f"PnP reprojection RMS: median {np.median(stack.meta['reprojection_rms_px']):.3f} px")

# %% [markdown]
# ## 7. Real photos
#
# The simulator's photos are clean; real ones have lens distortion, blur and JPEG artefacts.
# Three sets of real photos (read-only reference data, found through `$UVBRDF_SHARED_DIR` or
# `../../shared`; skipped when absent):
#
# * OpenCV's 26 stereo calibration photos of a 9 x 6 board (640 x 480 grey, two cameras):
#   detection recall, and the single-board homography residual before and after removing the
#   lens distortion (self-calibrated per camera from its 13 views, `pose.calibrate_from_views`,
#   Zhang 2000);
# * OpenCV's ChArUco photos (5 x 7 board, DICT_6X6_250) with their published intrinsics:
#   marker decoding and pose; files of other dictionaries must decode to nothing, not crash;
# * a phone's exposure bracket of a colour chart (10 exposures, 0.001-0.6 s from EXIF) and a
#   flash photo of an 18 % grey card at 20 cm: the response curve (Debevec & Malik 1997) and the
#   flash falloff $I = A\cos^k\alpha\cos^3\beta$ (`uvbrdf.capture.alignment.radiometry`).

# %%
shared = Path(os.environ.get("UVBRDF_SHARED_DIR", Path("..") / ".." / "shared")).resolve()
HAVE_SHARED = (shared / "real_photos").is_dir()
real = {}
if not HAVE_SHARED:
    print(f"reference photos not found at {shared}: real-photo checks skipped "
          "(set UVBRDF_SHARED_DIR)")
else:
    j, i = np.mgrid[0:6, 0:9]
    obj = np.c_[np.stack([i.ravel(), j.ravel()], -1) * 0.025, np.zeros(54)]
    files = sorted((shared / "real_photos" / "checkerboards").glob("*.jpg"))
    corners = {f.name: detect.find_checkerboard(cv2.imread(str(f), 0), (9, 6)) for f in files}
    real["detected"] = sum(c is not None for c in corners.values())
    real["n_files"] = len(files)
    raw_rms, und_rms = [], []
    for side in ("left", "right"):
        cs = [c for n, c in corners.items() if n.startswith(side) and c is not None]
        cam, calib_rms = camera_pose.calibrate_from_views([obj] * len(cs), cs, (640, 480))
        for c in cs:
            raw_rms.append(camera_pose.fit_homography(obj, c)[1])
            u = cv2.undistortPoints(c.reshape(-1, 1, 2), cam.K, cam.dist, P=cam.K)
            und_rms.append(camera_pose.fit_homography(obj, u.reshape(-1, 2))[1])
        print(f"{side}: calibration RMS {calib_rms:.3f} px, k1 = {cam.dist[0]:.3f}")
    real["raw_rms"], real["und_rms"] = np.array(raw_rms), np.array(und_rms)
    print(f"9x6 boards detected: {real['detected']} / {real['n_files']}; single-board "
          f"homography RMS: raw median {np.median(raw_rms):.2f} px (max {max(raw_rms):.2f}), "
          f"distortion removed median {np.median(und_rms):.3f} px (max {max(und_rms):.3f})")

# %%
if HAVE_SHARED:
    ch = shared / "real_photos" / "charuco"
    fs = cv2.FileStorage(str(ch / "tutorial_camera_charuco.yml"), cv2.FILE_STORAGE_READ)
    Kc, dc = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    fs.release()
    board = cv2.aruco.CharucoBoard((5, 7), 0.04, 0.02,
                                   cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250))
    real["charuco"] = {}
    for f in sorted(ch.glob("*.*g")):
        r = detect.detect_charuco(cv2.imread(str(f)), board)
        if r is None:
            real["charuco"][f.name] = None
            continue
        p = camera_pose.estimate_pose(board.getChessboardCorners()[r[1]], r[0], Kc, dc)
        real["charuco"][f.name] = (len(r[1]), p.rms, float(np.linalg.norm(p.t)))
    for name, v in real["charuco"].items():
        print(f"  {name:26s}" + ("no markers decoded" if v is None else
                                 f"{v[0]:2d} corners, pose RMS {v[1]:.3f} px, {v[2]:.3f} m"))

# %%
if HAVE_SHARED:
    pf = shared / "real_photos" / "phone_flash_calib"
    bracket = sorted((pf / "colorcard_low").glob("*.jpg"))
    times = radiometry.exposures_from_exif(bracket)
    curve = radiometry.response_curve_from_bracket(radiometry.read_bracket(bracket), times)
    grey = radiometry.read_bracket([pf / "greycard_low.jpg"])[0]
    f35 = exif.read_exif(pf / "greycard_low.jpg")["focal_35mm"]
    fall_srgb = radiometry.flash_falloff_from_greycard(grey, focal_35mm=f35)
    fall = radiometry.flash_falloff_from_greycard(grey, focal_35mm=f35, curve=curve)
    fall_free = radiometry.flash_falloff_from_greycard(grey, focal_35mm=f35, curve=curve,
                                                       fit_axis=True)
    real["fall"], real["fall_srgb"], real["fall_free"], real["curve"] = (
        fall, fall_srgb, fall_free, curve)
    print(f"response deviates from sRGB by up to {100 * curve.deviation_from_srgb(32, 224):.0f} %"
          f" (codes 32-224); steepest step above code 200: "
          f"{np.diff(curve.log_exposure, axis=0)[200:].max():.3f} log units per code\n"
          f"flash falloff, calibrated curve, flash on the optical axis: k = {fall.exponent:.2f}, "
          f"card tilted {fall.card_tilt_deg:.1f} deg, fit RMS {100 * fall.rms_rel:.2f} %\n"
          f"  flash axis fitted too: k = {fall_free.exponent:.2f}, flash axis tilted "
          f"{fall_free.axis_tilt_deg:.1f} deg (its bound is 10 deg per direction), card "
          f"{fall_free.card_tilt_deg:.1f} deg, RMS {100 * fall_free.rms_rel:.2f} %\n"
          f"  sRGB-linearised: k = {fall_srgb.exponent:.2f}, RMS {100 * fall_srgb.rms_rel:.2f} %")

# %%
if HAVE_SHARED:
    fig, axs = plt.subplots(1, 4, figsize=(13, 3.0), layout="constrained")
    z = np.arange(256)
    for c, col in enumerate("rgb"):
        axs[0].semilogy(z, curve.linear[:, c], color=col, lw=1, label=f"recovered {col.upper()}")
    axs[0].semilogy(z, colour.srgb_to_linear(z / 255), "k--", lw=1, label="sRGB EOTF")
    axs[0].set_xlabel("8-bit code")
    axs[0].set_ylabel("relative linear value")
    axs[0].set_title(f"response, {len(times)} exposures", fontsize=8)
    axs[0].legend(fontsize=6)
    lim = (0, float(np.nanmax(fall.observed)))
    im1 = axs[1].imshow(fall.observed, cmap="gray", vmin=lim[0], vmax=lim[1])
    axs[1].set_title("grey card (linearised)", fontsize=8)
    fig.colorbar(im1, ax=axs[1], fraction=0.046, label="linear value (relative)")
    im2 = axs[2].imshow(fall.model, cmap="gray", vmin=lim[0], vmax=lim[1])
    axs[2].set_title(f"fit: k = {fall.exponent:.2f}, card tilted {fall.card_tilt_deg:.1f} deg",
                     fontsize=8)
    fig.colorbar(im2, ax=axs[2], fraction=0.046, label="linear value (relative)")
    r = axs[3].imshow(100 * (fall.observed / fall.model - 1), cmap="RdBu", vmin=-6, vmax=6)
    axs[3].set_title("relative residual", fontsize=8)
    fig.colorbar(r, ax=axs[3], fraction=0.046, label="observed / model - 1 (%)")
    for a in axs[1:]:
        a.set(xlabel="u (px, card photo)", ylabel="v (px)")
    plt.show()

# %% [markdown]
# The recovered curve is far from the sRGB EOTF (the phone's JPEG tone curve), and with it the
# grey card fits the falloff model better than with the sRGB assumption: photos for
# reconstruction should be RAW or linearised with a calibrated curve. The curve's smoothness
# prior has the same weight at every code, so the sparsely sampled shoulder near the top codes
# rises smoothly (the phone's highlight roll-off) instead of sitting flat and then jumping.
#
# The falloff model is the physics of the card: a Lambertian plane with unit normal
# $\mathbf m$, seen along the ray $\mathbf r$, lies at distance $d/(\mathbf m\cdot\mathbf r)$ and
# is lit at incidence cosine $\mathbf m\cdot\mathbf r$, so it receives
# $I(\alpha)\,(\mathbf m\cdot\mathbf r)^3/d^2$ with $I(\alpha) = A\cos^k\alpha$ the flash's angular
# falloff. The card's tilt and the flash's axis are separate parameters: a phone's flash points
# along the optical axis, and a hand-held card is rarely exactly fronto-parallel. Fitting the
# flash axis as well pins it at its bound and buys only a fraction of a per cent of residual
# (above), so the flash stays on the axis. The exponent folds the flash's own falloff together
# with what remains of lens vignetting after the phone's lens-shading correction, which is what
# the irradiance model of the stack needs. The remaining residual (a few per cent, in rings
# around the centre) is the phone's processing, which no smooth falloff model captures.
#
# ## 8. Checks

# %%
print(f"notebook ran in {time.time() - T0:.0f} s")
assert stack.n_photos == len(cap) and not stack.meta["dropped"]
assert np.median(err["centre_mm"]) < 1.0, err["centre_mm"]
assert np.median(err["rotation_deg"]) < 0.1, err["rotation_deg"]
assert np.sqrt(np.mean(err["registration_px"] ** 2)) < 0.3, err["registration_px"]
assert np.max(err["white_rel"]) < 0.01 and np.max(err["light_rel"]) < 0.01
assert np.degrees(td).max() < 3.0  # nearly collocated: close to the univariate slice
if HAVE_SHARED:
    assert real["detected"] == real["n_files"] == 26
    assert np.max(real["und_rms"]) < 0.5
    dec = {k: v for k, v in real["charuco"].items() if v is not None}
    assert {f"img_0{i}.jpg" for i in range(4)} <= set(dec)
    assert all(v[1] < 0.5 for v in dec.values())
    assert real["charuco"]["gboriginal.jpg"] is None
    fall, free = real["fall"], real["fall_free"]
    assert fall.rms_rel < real["fall_srgb"].rms_rel < 0.06
    # physically plausible falloff: flash on the optical axis, a LED-like exponent, a card
    # tilted as a hand-held one is, and the free flash axis not worth its two parameters
    assert np.allclose(fall.axis, [0, 0, 1]) and 0.3 < fall.exponent < 4
    assert fall.card_tilt_deg < 20 and fall.rms_rel < 0.025
    assert fall.rms_rel - free.rms_rel < 0.005
    assert np.diff(real["curve"].log_exposure, axis=0)[200:].max() < 0.08
stack.save(OUT / "stack.npz")   # chapter 04 reconstructs this stack (its Sec. 8)
print(f"target, capture and aligned stack kept in {OUT}/")
