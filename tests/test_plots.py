"""Figures: axis scales, labels with units, levels and ranges checked on the returned figures."""

import math

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import lpre_sym as ls  # noqa: E402
from lpre_sym import plots  # noqa: E402
from lpre_sym import simulate  # noqa: E402
from lpre_sym import sweep  # noqa: E402


def _heater():
    m = ls.Model("heater")
    x = m.state("T", 0.0, unit="K")
    q = m.input("q", 0.0, unit="W")
    m.ode(x, -x + 2.0 * m.delay(q, 0.05, name="d"))
    m.output("Tout", x, unit="K")
    return m


def test_bode_log_frequency_db_and_degrees():
    m = _heater()
    r = ls.frequency_response(m, "q", "Tout", delays=[None, "pade:1", "pade:3"], f_min=0.01, f_max=30.0, n=300)
    fig = plots.plot_bode(r)
    gain, phase = fig.axes[:2]
    assert gain.get_xscale() == "log" and phase.get_xscale() == "log"
    assert gain.get_ylabel() == "gain [dB re 1 K/W]" and phase.get_ylabel() == "phase [deg]"
    assert phase.get_xlabel() == "frequency f [Hz]"
    lines = {ln.get_label(): ln for ln in gain.get_lines()}
    assert set(lines) >= {"exact", "pade:1", "pade:3"}
    # the exact curve is 20 log10 |2 / (1 + j w)| (the delay is all-pass); its phase -atan(w) - w tau
    f, db = lines["exact"].get_data()
    w = 2 * np.pi * f
    assert np.allclose(db, 20 * np.log10(2 / np.sqrt(1 + w ** 2)), atol=1e-10)
    ph = {ln.get_label(): ln for ln in phase.get_lines()}["exact"].get_ydata()
    assert np.allclose(ph, np.degrees(-np.arctan(w) - w * 0.05), atol=1e-8)
    # Padé P_{1,1} is all-pass too: equal gain, different phase at high frequency
    assert np.allclose(lines["pade:1"].get_ydata(), db, atol=1e-9)


def test_bode_with_margins_and_a_list_of_responses():
    m = _heater()
    from lpre_sym import margins
    mg = margins(m, "q", "Tout")
    r1 = ls.frequency_response(m, "q", "Tout", f_min=0.01, f_max=50.0)
    r2 = ls.frequency_response(m, "q", "T", f_min=0.01, f_max=50.0)
    fig = plots.plot_bode([r1, r2], margins=mg)
    gain = fig.axes[0]
    assert len(gain.get_lines()) >= 2
    assert any(math.isclose(ln.get_xdata()[0], mg.gain_crossover) for ln in gain.get_lines()
               if len(ln.get_xdata()) == 2)
    assert any("PM" in t.get_text() for t in fig.axes[1].texts)
    with pytest.raises(ls.SpecError, match="positive"):
        plots.plot_bode(ls.FrequencyResponse([0.0, 1.0], {"exact": [1, 1]}))


def test_nyquist_units_and_critical_point():
    r = ls.frequency_response(_heater(), "q", "Tout", f_min=0.01, f_max=20.0)
    fig = r.plot("nyquist")
    (ax,) = fig.axes
    assert ax.get_xlabel() == "Re W [K/W]" and ax.get_ylabel() == "Im W [K/W]"
    crit = [ln for ln in ax.get_lines() if ln.get_label() == "−1"]
    assert crit and crit[0].get_xdata()[0] == -1.0
    exact = [ln for ln in ax.get_lines() if ln.get_label() == "exact"][0]
    W = r.responses["exact"]
    assert np.allclose(exact.get_xdata(), W.real) and np.allclose(exact.get_ydata(), W.imag)
    with pytest.raises(ls.SpecError, match="bode"):
        r.plot("polar")


def test_transient_panels_per_unit():
    m = _heater()
    res = simulate(m, 0.2, method="rk4", h=1e-3, inputs={"q": 1.0})
    fig = res.plot(["T", "q"])
    assert len(fig.axes) == 2
    assert fig.axes[0].get_ylabel() == "T [K]" and fig.axes[1].get_ylabel() == "q [W]"
    assert fig.axes[1].get_xlabel() == "t [s]"
    with pytest.raises(ls.ModelError, match="'Tx'"):
        res.plot(["Tx"])
    with pytest.raises(TypeError):
        res.plot(["T"], bogus=1)


def _oscillator():
    m = ls.Model("osc")
    a = m.parameter("a", -1.0, unit="1/s")
    k = m.parameter("k", 1.0, unit="N/m")
    x = m.state("x")
    v = m.state("v")
    m.ode(x, v)
    m.ode(v, a * v - k * x)
    return m


def test_sweep_map_round_levels_units_and_labels_inside():
    sw = sweep(_oscillator(), {"a": np.linspace(-3.0, 0.7, 23), "k": np.linspace(0.5, 40.0, 17)})
    ax = sw.plot()
    assert ax.get_xlabel() == "a [1/s]" and ax.get_ylabel() == "k [N/m]"
    cs = [c for c in ax.collections if hasattr(c, "levels") and len(getattr(c, "levels", [])) > 1]
    assert cs, "no decrement contours"
    lv = np.asarray(cs[0].levels)
    step = np.diff(lv)
    assert np.allclose(step, step[0])
    mant = step[0] / 10 ** math.floor(math.log10(step[0]))
    assert any(math.isclose(mant, v) for v in (1, 2, 2.5, 5)), lv
    assert np.allclose(lv / step[0], np.round(lv / step[0]))  # multiples of the step
    fig = ax.figure
    fig.canvas.draw()
    rend = fig.canvas.get_renderer()
    assert ax.yaxis.label.get_window_extent(rend).x0 >= 0  # the y label is not cut off
    assert ax.xaxis.label.get_window_extent(rend).y0 >= 0


def test_delta_f_range_follows_the_data():
    lam = np.array([-5 + 2j * np.pi * 10, -20 + 2j * np.pi * 30])
    fig = plots.plot_delta_f({"pade:2": lam}, 50.0)
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    dec = [5 / 10, 20 / 30]
    assert lo <= 0 and -lo <= 0.06 * (hi - lo)  # no half-empty negative band
    assert hi >= max(dec) and hi <= 1.2 * max(dec)
    assert ax.get_xlabel() == "frequency f [Hz]"
    # a growing mode extends the range below zero
    fig = plots.plot_delta_f({"x": np.array([3 + 2j * np.pi * 10, -20 + 2j * np.pi * 30])}, 50.0)
    assert fig.axes[0].get_ylim()[0] < -0.3


def test_regions_highlight_the_chosen_method():
    fig = plots.plot_regions(["euler", "rk4"], kind="stability", highlight="rk2", resolution=41)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(lbl.endswith("(chosen)") and "RK2" in lbl.upper() for lbl in labels), labels
    assert sum(lbl.endswith("(chosen)") for lbl in labels) == 1
    handles = ax.get_legend().legend_handles
    widths = {t.get_text(): h.get_linewidth() for t, h in zip(ax.get_legend().get_texts(), handles)}
    assert max(widths.values()) == 3.0 and widths[[lbl for lbl in labels if lbl.endswith("(chosen)")][0]] == 3.0


def test_regions_panels_fill_the_figure():
    """Equal-aspect panels: the figure is sized to them, no wide empty band between the two."""
    fig = plots.plot_regions(["euler", "rk4"], kind="both", resolution=41)
    fig.canvas.draw()
    boxes = [a.get_position() for a in fig.axes]
    assert sum(b.width for b in boxes) > 0.7
    assert boxes[1].x0 - boxes[0].x1 < 0.15
