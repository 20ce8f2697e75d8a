"""Exact stability charts against analytic crossing curves; region counts consistent with crossings."""

import numpy as np
import pytest
from scipy.optimize import brentq

import lpre_sym as ls


def _hayes():
    m = ls.Model("hayes"); x = m.state("x"); a = m.parameter("a", -1.0); b = m.parameter("b", 0.0)
    m.ode(x, a * x + b * m.delay(x, 1.0, name="d"))
    return m


def test_hayes_chart_on_the_analytic_curves():
    ch = ls.stability_chart(_hayes(), {"a": (-6.0, 3.0), "b": (-12.0, 6.0)}, f_max=3.0, scan=7)
    zero = [c for c in ch.curves if c.kind == "zero"]
    hopf = [c for c in ch.curves if c.kind == "hopf"]
    assert len(zero) == 1 and len(hopf) >= 3 and not ch.notes
    assert np.max(np.abs(zero[0].points.sum(axis=1))) < 1e-8              # a + b = 0
    for c in hopf:
        w = c.omega
        assert np.all(w > 0)
        assert np.max(np.abs(c.points[:, 0] - w / np.tan(w))) < 1e-8      # a = ω cot ω
        assert np.max(np.abs(c.points[:, 1] + w / np.sin(w))) < 1e-8      # b = −ω / sin ω
    # the branches: ω in (0, π) (ends at the Bogdanov–Takens point (1, −1)), (2π, 3π) and (π, 2π)
    bands = sorted(int(c.omega.mean() // np.pi) for c in hopf)
    assert bands == [0, 1, 2]
    # each curve crosses the rectangle: its ends lie on the boundary (or at ω → 0 for the first)
    for c in ch.curves:
        for q in (c.points[0], c.points[-1]):
            on_edge = min(abs(q[0] + 6), abs(q[0] - 3), abs(q[1] + 12), abs(q[1] - 6)) < 1e-9
            assert on_edge or np.hypot(q[0] - 1, q[1] + 1) < 1e-3


def test_hayes_regions_certified_and_consistent():
    ch = ls.stability_chart(_hayes(), {"a": (-2.0, 1.0), "b": (-3.0, 1.0)}, f_max=1.0, scan=5)
    assert all(r.certified for r in ch.regions)
    # the stable region of x' = a x + b x(t−1) is a < −b and a < ω cot ω (b < −1 side): check each label
    for r in ch.regions:
        a, b = r.point
        lam = ls.exact_spectrum(_hayes().with_parameters(a=a, b=b), f_max=5.0, re_min=-1.0)
        assert r.unstable == int(np.sum(lam.real >= 0) + np.sum((lam.real >= 0) & (lam.imag > 0)))
    assert sorted(r.unstable for r in ch.regions) == [0, 1, 2]
    # the count changes by the multiplicity of the crossing: 2 across a Hopf curve, 1 across a + b = 0
    L = ch.grid["region"]
    by = {i: r.unstable for i, r in enumerate(ch.regions)}
    assert {abs(by[i] - by[j]) for i, j in zip(L[:, :-1].ravel(), L[:, 1:].ravel()) if i != j} <= {1, 2}


@pytest.mark.parametrize("r", [0.7, 1.6])
def test_time_lag_chamber_chart(r):
    m = ls.Model("chamber"); ph = m.state("phi", 0.0); n = m.parameter("n", 0.2)
    th = m.parameter("theta", 1.0); tau = m.parameter("tau", 1.0)
    m.ode(ph, (-ph + n * (ph - m.delay(ph, tau, name="d"))) / th)
    ch = ls.stability_chart(m, {"tau": (0.3, 3.0), "n": (0.3, 2.0)}, f_max=2.0, scan=5)
    (c,) = [c for c in ch.curves if c.kind == "hopf"]
    x = c.omega * c.points[:, 0]                                   # x = ωτ, θ = 1
    assert np.max(np.abs(c.points[:, 1] - 1 / (1 - np.cos(x)))) < 1e-8
    assert np.max(np.abs(c.points[:, 0] - x * np.tan(x / 2))) < 1e-8
    # the curve at τ/θ = r by interpolation agrees with the closed form to the polyline's accuracy
    xr = brentq(lambda X: X * np.tan(X / 2) - r, 1e-9, np.pi - 1e-9)
    o = np.argsort(c.points[:, 0])
    assert abs(np.interp(r, c.points[o, 0], c.points[o, 1]) - 1 / (1 - np.cos(xr))) < 1e-2


def test_chart_outputs(tmp_path):
    ch = ls.stability_chart(_hayes(), {"a": (-2.0, 1.0), "b": (-3.0, 1.0)}, f_max=1.0, scan=4)
    ds = ch.to_xarray()
    assert ds["unstable"].shape == (4, 4) and ds["curve"].size == sum(len(c.points) for c in ch.curves)
    ax = ch.plot(path=tmp_path / "c.png", grid=True)
    assert (tmp_path / "c.png").stat().st_size > 0 and ax.get_xlabel() == "a"
    sw = ls.sweep(_hayes(), {"a": np.linspace(-2, 1, 4), "b": np.linspace(-3, 1, 3)}, exact=True, f_max=1.0)
    ax = ch.plot(sweep=sw)
    assert "sweep: stable" in [t.get_text() for t in ax.get_legend().get_texts()]
    with pytest.raises(ls.SpecError, match="not the chart's parameters"):
        ch.plot(sweep=ls.sweep(_hayes(), {"a": [-1.0, 0.0]}, exact=True, f_max=1.0))
    import json
    d = ch.to_dict()
    assert json.loads(json.dumps(d, allow_nan=False)) == d


def test_bad_input():
    m = _hayes()
    with pytest.raises(ls.UnknownNameError, match="'c' is not a parameter"):
        ls.stability_chart(m, {"a": (0, 1), "c": (0, 1)})
    with pytest.raises(ls.SpecError, match="lo < hi"):
        ls.stability_chart(m, {"a": (1, 0), "b": (0, 1)})
    with pytest.raises(ls.SpecError, match="two parameters"):
        ls.stability_chart(m, {"a": (0, 1)})


def test_fold_curve_of_the_cusp():
    # x' = p + q x − x³ folds on 27 p² = 4 q³ (q > 0): the fold system continued through the cusp point
    m = ls.Model("cusp"); x = m.state("x", -1.5); p = m.parameter("p", -1.0); q = m.parameter("q", -0.5)
    m.ode(x, p + q * x - x**3)
    ch = ls.stability_chart(m, {"p": (-1.0, 1.0), "q": (-0.5, 2.0)}, f_max=1.0, scan=5)
    (c,) = ch.curves
    assert c.kind == "zero" and c.fold and not ch.notes
    P = c.points
    assert np.max(np.abs(27 * P[:, 0] ** 2 - 4 * P[:, 1] ** 3)) < 1e-8
    # both ends on the boundary p = ±1, q = 3 (1/2)^(2/3); the curve passes the cusp (0, 0)
    assert np.allclose(sorted(P[[0, -1], 0]), [-1, 1], atol=1e-12)
    assert np.allclose(P[[0, -1], 1], 3 * 0.5 ** (2 / 3), atol=1e-9)
    assert np.min(np.abs(P).max(axis=1)) < 0.05


def test_closed_zero_curve():
    # x' = (a² + b² − 1) x + (x(t−1) − x)/2: the zero root on the unit circle (λ = 0 ⇔ a² + b² = 1), no Hopf
    m = ls.Model("ring"); x = m.state("x"); a = m.parameter("a", 0.0); b = m.parameter("b", 0.0)
    m.ode(x, (a**2 + b**2 - 1) * x + 0.5 * (m.delay(x, 1.0, name="d") - x))
    ch = ls.stability_chart(m, {"a": (-2.0, 2.0), "b": (-2.0, 2.0)}, f_max=1.0, scan=6)
    (c,) = ch.curves
    assert c.kind == "zero" and c.closed and not c.fold
    assert np.max(np.abs(np.hypot(c.points[:, 0], c.points[:, 1]) - 1)) < 1e-8
    assert np.allclose(c.points[0], c.points[-1])
    inside = [r for r in ch.regions if np.hypot(*r.point) < 1]
    outside = [r for r in ch.regions if np.hypot(*r.point) > 1]
    assert [r.unstable for r in inside] == [0] and {r.unstable for r in outside} == {1} and not ch.notes


def test_engine_chart_points_are_on_the_axis():
    # each point of the engine's Hopf curve: the exact spectrum of the model built there has the root iω
    m = ls.load_model("lpre_engine")
    t0, xi0 = m.parameters["tau_cg"], m.parameters["xi_fi"]
    ch = ls.stability_chart(m, {"tau_cg": (0.5 * t0, 3 * t0), "xi_fi": (0.3 * xi0, 3 * xi0)}, f_max=100.0, scan=4)
    (c,) = ch.curves
    assert c.kind == "hopf" and ch.op == (t0, xi0) and not ch.notes
    for i in (0, len(c.points) - 1):
        mi = m.with_parameters(tau_cg=c.points[i, 0], xi_fi=c.points[i, 1])
        lam = ls.exact_spectrum(mi, f_max=1.1 * c.omega[i] / (2 * np.pi), re_min=-50.0)
        assert np.min(np.abs(lam - 1j * c.omega[i])) < 1e-7 * c.omega[i]
    assert sorted(r.unstable for r in ch.regions) == [0, 2] and all(r.certified for r in ch.regions)


def test_regions_labelled_off_the_curves():
    # a symmetric rectangle puts the scan point (0, 0) on a + b = 0, where λ = 0 is a root: no region may be
    # labelled there, and the three regions of the Hayes chart keep their own counts
    ch = ls.stability_chart(_hayes(), {"a": (-3.0, 3.0), "b": (-4.0, 4.0)}, f_max=1.0, scan=7)
    assert sorted(r.unstable for r in ch.regions) == [0, 1, 2]
    for r in ch.regions:
        a, b = r.point
        assert abs(a + b) > 1e-6
        lam = ls.exact_spectrum(_hayes().with_parameters(a=a, b=b), f_max=5.0, re_min=-1.0)
        assert lam.size == 0 or np.min(np.abs(lam.real)) > 1e-6
        assert r.unstable == int(np.sum(lam.real >= 0) + np.sum((lam.real >= 0) & (lam.imag > 0)))
