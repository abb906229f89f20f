"""Tests of uvbrdf.sampling.identify: exact recovery, noisy consistency, the offset case, bad
input, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uvbrdf.brdf import models as M
from uvbrdf.cli.main import main
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.identify import fit_batch, fit_univariate
from uvbrdf.sampling.identify_line import floor_limit, line_fit, linearize
from uvbrdf.sampling.identify_slices import MODEL_NAMES, PARAM_NAMES

TH = np.radians(85.0 * (np.arange(40) / 39.0) ** 2)  # dense near the lobe, never pi/2


def _draw(model: str, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    """Random parameter sets spanning shiny to rough."""
    u = rng.uniform
    logu = lambda lo, hi: np.exp(u(np.log(lo), np.log(hi), n))  # noqa: E731
    return {
        "cook-torrance": {"rho_d": u(0.01, 0.5, n), "F0": u(0.02, 0.95, n),
                          "m": logu(0.03, 0.6)},
        "blinn-phong": {"rho_d": u(0.02, 0.9, n), "rho_s": u(0.01, 0.9, n),
                        "n": logu(5.0, 3000.0)},
        "ward": {"rho_d": u(0.02, 0.9, n), "rho_s": u(0.01, 0.5, n), "alpha": logu(0.03, 0.6)},
        "ashikhmin-shirley": {"R_d": u(0.05, 0.9, n), "R_s": u(0.02, 0.9, n),
                              "n": logu(10.0, 3000.0)},
    }[model]


def _values(model: str, p: dict[str, np.ndarray], th: np.ndarray, td: float = 0.0,
            **kw: str) -> np.ndarray:
    n = len(next(iter(p.values())))
    cls = M.MODELS[model]
    return np.stack([cls(**{k: v[i] for k, v in p.items()}, **kw).univariate(th, td)[..., 0]
                     for i in range(n)])


# ------------------------------------------------------------------------ noiseless exactness
@pytest.mark.parametrize("model", MODEL_NAMES)
@pytest.mark.parametrize("theta_d_deg", [0.0, 6.0])
def test_noiseless_recovery_is_exact(model, theta_d_deg):
    rng = np.random.default_rng(11)
    p = _draw(model, rng, 60)
    td = np.radians(theta_d_deg)
    fit = fit_batch(model, TH, _values(model, p, TH, td), td)
    for k, v in p.items():
        assert np.max(np.abs(fit.params[k] / v - 1)) < 1e-9, k
    assert np.all(fit.converged) and np.all(fit.physical)
    assert np.max(fit.residual) < 1e-10


@pytest.mark.parametrize("fresnel", ["constant", "schlick", "exact"])
def test_cook_torrance_offset_fresnel_exact(fresnel):
    rng = np.random.default_rng(5)
    p = _draw("cook-torrance", rng, 30)
    td = np.radians(20.0)  # a large offset so that F(theta_d) differs from F0
    y = _values("cook-torrance", p, TH, td, fresnel=fresnel)
    fit = fit_batch("cook-torrance", TH, y, td, fresnel=fresnel)
    for k, v in p.items():
        assert np.max(np.abs(fit.params[k] / v - 1)) < 1e-9, k
    if fresnel != "constant":  # ignoring the offset's Fresnel factor biases F0
        wrong = fit_batch("cook-torrance", TH, y, 0.0, fresnel=fresnel)
        assert np.max(np.abs(wrong.params["F0"] / p["F0"] - 1)) > 1e-3


def test_fit_univariate_rgb_and_grey():
    truth = M.AshikhminShirley(R_d=[0.2, 0.5, 0.7], R_s=[0.05, 0.1, 0.4], n=[50.0, 200.0, 900.0])
    td = np.radians(4.0)
    fit = fit_univariate("ashikhmin-shirley", TH, truth.univariate(TH, td), td)
    assert fit.identifiable and fit.model == "ashikhmin-shirley"
    assert set(fit.params) == {"R_d", "R_s", "n"} and fit.residual.shape == (3,)
    for k in fit.params:
        np.testing.assert_allclose(fit.params[k], getattr(truth, k), rtol=1e-9)
    np.testing.assert_allclose(fit.brdf.univariate(TH, td), truth.univariate(TH, td), rtol=1e-9)
    assert isinstance(fit.brdf, M.AshikhminShirley)
    grey = fit_univariate("ward", TH, M.Ward(0.3, 0.04, 0.2).univariate(TH)[:, 0])
    np.testing.assert_allclose(grey.params["alpha"], [0.2, 0.2, 0.2], rtol=1e-9)
    assert "identified" in grey.message


# ------------------------------------------------------------------------ the paper's steps
def test_floor_limit_and_eq2_straight_line():
    th = np.radians(np.linspace(0.0, 85.0, 60))
    ct = M.CookTorrance(rho_d=0.12, F0=0.7, m=0.2)
    y = ct.univariate(th)[:, 0]
    assert floor_limit("cook-torrance", th, y) == pytest.approx(0.12, rel=1e-9)
    assert np.isnan(floor_limit("cook-torrance", th[th < np.radians(40)], y[th < np.radians(40)]))
    x, lhs = linearize("cook-torrance", th, y, 0.12)
    ok = np.isfinite(lhs) & (th < np.radians(45))
    slope, icpt = np.polyfit(x[ok], lhs[ok], 1)
    assert slope == pytest.approx(-1 / 0.2**2, rel=1e-8)  # Eq. (2): slope -1/m^2
    assert icpt == pytest.approx(np.log(0.7 / 0.2**2), rel=1e-8)  # intercept log(F0/m^2)
    p = line_fit("cook-torrance", th, y, 0.12)
    assert p["F0"] == pytest.approx(0.7, rel=1e-7) and p["m"] == pytest.approx(0.2, rel=1e-7)


@pytest.mark.parametrize("model", ["blinn-phong", "ashikhmin-shirley"])
def test_logcos_straight_line(model):
    th = np.radians(np.linspace(0.0, 30.0, 25))
    truth = {"blinn-phong": M.BlinnPhong(0.3, 0.2, 120.0),
             "ashikhmin-shirley": M.AshikhminShirley(0.4, 0.1, 120.0)}[model]
    y = truth.univariate(th)[:, 0]
    floor = 0.3 if model == "blinn-phong" else 0.4 * 0.9
    x, lhs = linearize(model, th, y, floor)
    slope = np.polyfit(x[1:], lhs[1:], 1)[0]
    assert slope == pytest.approx(120.0 if model == "blinn-phong" else 119.0, rel=1e-9)
    # without refinement the paper's estimator is exact on noiseless samples with a tail
    th2 = np.radians(np.linspace(0.0, 85.0, 50))
    fit = fit_univariate(model, th2, truth.univariate(th2)[:, 0], refine=False)
    assert fit.params["n"][0] == pytest.approx(120.0, rel=1e-3)


# ------------------------------------------------------------------------ noisy consistency
@pytest.mark.parametrize("model", MODEL_NAMES)
def test_noisy_estimates_are_consistent_and_calibrated(model):
    rng = np.random.default_rng(3)
    truth = {"cook-torrance": M.CookTorrance(0.1, 0.5, 0.15),
             "blinn-phong": M.BlinnPhong(0.3, 0.2, 150.0),
             "ward": M.Ward(0.3, 0.05, 0.15),
             "ashikhmin-shirley": M.AshikhminShirley(0.4, 0.1, 150.0)}[model]
    th = np.radians(np.linspace(0.0, 80.0, 30))
    clean = truth.univariate(th)[:, 0]
    errs = {}
    for sigma in (0.01, 0.04):
        y = clean * (1 + sigma * rng.standard_normal((600, th.size)))
        fit = fit_batch(model, th, y)
        assert np.mean(fit.identifiable) > 0.95
        for k in PARAM_NAMES[model]:
            v = float(np.asarray(getattr(truth, k)))
            est = fit.params[k]
            errs[(k, sigma)] = np.median(np.abs(est / v - 1))
            # unbiased to well within the spread, and the predicted error is calibrated
            assert abs(np.mean(est) - v) < 0.25 * np.std(est), k
            z = (est - v) / (fit.rel_std[k] * max(v, 1e-3))
            assert 0.8 < np.std(z) < 1.25, (k, np.std(z))
        assert np.median(fit.residual) == pytest.approx(sigma, rel=0.15)
    for k in PARAM_NAMES[model]:  # error scales with the noise
        assert 2.5 < errs[(k, 0.04)] / errs[(k, 0.01)] < 6.0


def test_refinement_beats_the_straight_line_under_noise():
    rng = np.random.default_rng(4)
    ct = M.CookTorrance(0.1, 0.5, 0.2)
    th = np.radians(np.linspace(0.0, 85.0, 25))
    y = ct.univariate(th)[:, 0] * (1 + 0.05 * rng.standard_normal((300, th.size)))
    lin = fit_batch("cook-torrance", th, y, refine=False)
    nls = fit_batch("cook-torrance", th, y)
    e_lin = np.median(np.abs(lin.params["m"] / 0.2 - 1))
    e_nls = np.median(np.abs(nls.params["m"] / 0.2 - 1))
    assert e_nls < 0.8 * e_lin


# ------------------------------------------------------------------------ not identifiable
def test_samples_that_miss_the_lobe_are_flagged():
    th = np.radians(np.linspace(30.0, 60.0, 25))
    fit = fit_univariate("cook-torrance", th, M.CookTorrance(0.1, 0.5, 0.05).univariate(th))
    assert not fit.identifiable
    assert "not identifiable" in fit.message and "miss the specular lobe" in fit.message
    assert "F0" in fit.message and "m" in fit.message
    assert np.all(np.isinf(fit.rel_std["F0"])) and np.all(np.isinf(fit.rel_std["m"]))
    np.testing.assert_allclose(fit.params["rho_d"], 0.1, rtol=1e-9)  # the floor is still seen
    assert np.all(fit.rel_std["rho_d"] < 0.01)


def test_phone_range_flags_the_floor_of_a_rough_material():
    # theta_h <= 20 deg never separates a rough lobe from the floor
    rng = np.random.default_rng(8)
    th = np.radians(np.linspace(0.0, 20.0, 20))
    ct = M.CookTorrance(0.1, 0.5, 0.5)
    y = ct.univariate(th) * (1 + 0.02 * rng.standard_normal((th.size, 3)))
    fit = fit_univariate("cook-torrance", th, y)
    assert not fit.identifiable and "rho_d" in fit.message
    # the same material seen up to 85 degrees is identified
    th2 = np.radians(np.linspace(0.0, 85.0, 20))
    y2 = ct.univariate(th2) * (1 + 0.02 * rng.standard_normal((th2.size, 3)))
    fit2 = fit_univariate("cook-torrance", th2, y2)
    assert fit2.identifiable, fit2.message
    np.testing.assert_allclose(fit2.params["m"], 0.5, rtol=0.05)


def test_unphysical_fit_is_reported():
    # a Lambertian-only channel plus a lobe too bright for any F0 <= 1
    th = np.radians(np.linspace(0.0, 80.0, 30))
    y = M.CookTorrance(0.1, 1.0, 0.2).univariate(th)[:, 0] * 1.0
    y = 0.1 + (y - 0.1) * 1.5
    fit = fit_univariate("cook-torrance", th, y)
    assert not fit.identifiable and "physical range" in fit.message and "F0" in fit.message


# ------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"model": "phong"}, "unknown model"),
        ({"theta_h": np.radians([0.0, 10.0, 20.0])}, "samples but theta_h"),
        ({"theta_h": np.linspace(0, 85, 6)}, "did you pass degrees"),
        ({"theta_h": np.radians([0, 10, 20, 30, 40, 90.0])}, "footnote 1"),
        ({"theta_h": np.radians([0, 10, 20, 20, 20, 20.0])}, "at least 4"),
        ({"values": np.array([0.2, 0.1, np.nan, 0.1, 0.1, 0.1])}, "NaN"),
        ({"values": np.array([0.2, 0.1, -0.01, 0.1, 0.1, 0.1])}, "negative"),
        ({"values": np.zeros(6)}, "all BRDF values are zero"),
        ({"values": np.ones((6, 2))}, "expected shape"),
        ({"theta_d": np.radians(95.0)}, "theta_d"),
        ({"fresnel": "schlick", "model": "ward"}, "only the cook-torrance"),
    ],
)
def test_bad_input_raises_clear_errors(kwargs, match):
    args = {"model": "cook-torrance", "theta_h": np.radians([0, 5, 10, 20, 40, 60.0]),
            "values": M.CookTorrance().univariate(np.radians([0, 5, 10, 20, 40, 60.0]))}
    args.update(kwargs)
    model, th, y = args.pop("model"), args.pop("theta_h"), args.pop("values")
    with pytest.raises(UvbrdfError, match=match):
        fit_univariate(model, th, y, **args)


def test_bad_rgb_values_name_sample_and_channel():
    th = np.radians([0, 5, 10, 20, 40, 60.0])
    y = M.CookTorrance().univariate(th)
    y[3, 1] = np.nan
    with pytest.raises(UvbrdfError, match=r"sample 3 \(theta_h = 20 deg\), channel g"):
        fit_univariate("cook-torrance", th, y)
    y = M.CookTorrance().univariate(th)
    y[:, 2] = 0.0
    with pytest.raises(UvbrdfError, match="zero in channel b"):
        fit_univariate("cook-torrance", th, y)


def test_too_few_samples():
    th = np.radians([0.0, 10.0, 20.0])
    with pytest.raises(UvbrdfError, match="at least 4"):
        fit_univariate("blinn-phong", th, M.BlinnPhong().univariate(th))


# ------------------------------------------------------------------------ CLI
def _csv(path, th_deg, rgb, td_deg=None):
    cols = "theta_h_deg,r,g,b" + (",theta_d_deg" if td_deg is not None else "")
    rows = [cols]
    for t, v in zip(th_deg, rgb, strict=True):
        rows.append(",".join(f"{x:.17g}" for x in (t, *v))
                    + (f",{td_deg}" if td_deg is not None else ""))
    path.write_text("\n".join(rows) + "\n")


def test_cli_identify(tmp_path, capsys):
    th = np.linspace(0.0, 80.0, 30)
    truth = M.CookTorrance([0.1, 0.2, 0.3], [0.9, 0.6, 0.3], 0.2, fresnel="schlick")
    f = tmp_path / "s.csv"
    _csv(f, th, truth.univariate(np.radians(th), np.radians(5.0)), td_deg=5.0)
    out_json = tmp_path / "fit.json"
    rc = main(["identify", "--model", "cook-torrance", "--fresnel", "schlick", str(f),
               "--json", str(out_json)])
    out = capsys.readouterr().out
    assert rc == 0 and "identified" in out and "theta_d = 5 deg" in out
    res = json.loads(out_json.read_text())
    np.testing.assert_allclose(res["params"]["F0"], [0.9, 0.6, 0.3], rtol=1e-8)
    assert res["identifiable"] is True
    assert not list(tmp_path.glob("*.partial"))


def test_cli_identify_not_identifiable_and_errors(tmp_path, capsys):
    th = np.linspace(30.0, 60.0, 20)
    f = tmp_path / "miss.csv"
    _csv(f, th, M.CookTorrance(0.1, 0.5, 0.05).univariate(np.radians(th)))
    assert main(["identify", str(f)]) == 1
    assert "NOT IDENTIFIABLE" in capsys.readouterr().out
    assert main(["identify", str(tmp_path / "absent.csv")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("theta_h_deg,r,g\n0,1,1\n")
    assert main(["identify", str(bad)]) == 2
    assert "missing column(s) b" in capsys.readouterr().err
    vary = tmp_path / "vary.csv"
    vary.write_text("theta_h_deg,r,g,b,theta_d_deg\n0,1,1,1,0\n5,1,1,1,2\n")
    assert main(["identify", str(vary)]) == 2
    assert "theta_d_deg varies" in capsys.readouterr().err
    text = tmp_path / "text.csv"
    text.write_text("theta_h_deg,r,g,b\n0,1,x,1\n")
    assert main(["identify", str(text)]) == 2
    assert "line 2" in capsys.readouterr().err
