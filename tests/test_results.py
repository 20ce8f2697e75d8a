"""Result objects for their users: pandas / xarray export, load round trip, Model.describe, notebook HTML."""

import math
import sys

import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym import simulate
from lpre_sym import SweepResult, sweep


def _lag():
    m = ls.Model("lag")
    T = m.parameter("T", 0.1, unit="s", doc="time constant")
    x = m.state("x", 0.0, unit="m", doc="position")
    z = m.algebraic("z", 0.0, unit="m/s")
    u = m.input("u", 1.0, unit="m")
    m.ode(x, z)
    m.alg(z - (u - x) / T, name="rate")
    m.output("y", 2 * x, unit="mm")
    return m


def test_to_pandas_index_columns_units():
    pd = pytest.importorskip("pandas")
    res = simulate(_lag(), 0.05, method="rk4", h=1e-3)
    df = res.to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert df.index.name == "t" and np.array_equal(df.index.to_numpy(), res.t)
    assert list(df.columns) == ["x", "z", "y", "u"]  # states, algebraics, outputs, inputs
    for n in df.columns:
        assert np.array_equal(df[n].to_numpy(), res[n])
    assert df.attrs["units"] == {"t": "s", "x": "m", "z": "m/s", "y": "mm", "u": "m"}
    assert df.attrs["model"] == "lag" and df.attrs["method"] == "rk4" and df.attrs["h"] == 1e-3
    # the values are the closed form x = 1 - exp(-t/T) to RK4 accuracy
    assert np.allclose(df["x"], 1 - np.exp(-res.t / 0.1), atol=1e-8)


def test_missing_pandas_or_xarray_names_the_extra(monkeypatch):
    res = simulate(_lag(), 0.01, method="rk4", h=1e-3)
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ls.MissingDependencyError, match=r"lpre_sym\[pandas\]"):
        res.to_pandas()
    m = ls.Model("m"); a = m.parameter("a", -1.0); x = m.state("x"); m.ode(x, a * x)
    sw = sweep(m, {"a": [-1.0, 1.0]})
    monkeypatch.setitem(sys.modules, "xarray", None)
    with pytest.raises(ImportError, match=r"lpre_sym\[xarray\]"):
        sw.to_xarray()


def _map():
    m = ls.Model("map")
    a = m.parameter("a", -1.0, unit="1/s")
    b = m.parameter("b", 0.0, unit="N")
    x = m.state("x", 0.0)
    v = m.state("v", 0.0)
    # x'' = a x' - x + b: stable iff a < 0; steady x = b
    m.ode(x, v)
    m.ode(v, a * v - x + b)
    return m


def test_to_xarray_grid_reshapes_onto_the_axes():
    xr = pytest.importorskip("xarray")
    a_vals, b_vals = [-1.0, -0.5, 0.25, 1.0], [0.0, 2.0, 3.0]
    sw = sweep(_map(), {"a": a_vals, "b": b_vals})
    ds = sw.to_xarray()
    assert isinstance(ds, xr.Dataset)
    assert ds["stable"].dims == ("a", "b") and ds["eigenvalues"].dims == ("a", "b", "mode")
    assert ds["a"].values.tolist() == a_vals and ds["b"].values.tolist() == b_vals
    assert ds["a"].attrs["units"] == "1/s" and ds["b"].attrs["units"] == "N"
    assert list(ds["variable"].values) == ["x", "v"]
    for i, a in enumerate(a_vals):
        for j, b in enumerate(b_vals):
            pt = ds.sel(a=a, b=b)
            assert bool(pt["stable"]) == (a < 0)
            assert float(pt["steady"].sel(variable="x")) == pytest.approx(b, abs=1e-9)
            ref = np.roots([1, -a, 1])  # s^2 - a s + 1
            assert np.allclose(np.sort_complex(pt["eigenvalues"].values), np.sort_complex(ref), atol=1e-9)
            k = i * len(b_vals) + j
            assert float(pt["rightmost"]) == sw.rightmost[k]


def test_to_xarray_points_have_one_point_dimension():
    pytest.importorskip("xarray")
    sw = sweep(_map(), points={"a": [-1.0, 0.5, -0.2], "b": [0.0, 1.0, 2.0]})
    ds = sw.to_xarray()
    assert ds["stable"].dims == ("point",)
    assert ds["a"].dims == ("point",) and ds["a"].values.tolist() == [-1.0, 0.5, -0.2]
    assert ds["stable"].values.tolist() == [True, False, True]


@pytest.mark.parametrize("suffix", ["npz", "json"])
def test_load_round_trips_save(tmp_path, suffix):
    m = _map()
    sw = sweep(m, {"a": [-1.0, 0.5, 2.5], "b": [0.0, 1.0]})
    path = sw.save(tmp_path / f"map.{suffix}")
    back = SweepResult.load(path)
    assert back.names == sw.names and back.model_name == "map" and back.units == {"a": "1/s", "b": "N"}
    assert back.shape == sw.shape and back.f_max == sw.f_max and back.approx == sw.approx
    for k in ("points", "eigenvalues", "converged", "status", "steady", "residual", "iterations", "stable",
              "rightmost", "margin", "least_damped"):
        np.testing.assert_array_equal(getattr(back, k), getattr(sw, k), err_msg=k)
    for n in sw.axes:
        np.testing.assert_array_equal(back.axes[n], sw.axes[n])
    assert back.steady_names == sw.steady_names and back.states == sw.states
    with pytest.raises(ValueError, match="no model attached"):
        back.boundary("a", "b")


def test_load_keeps_nan_rows_and_approx(tmp_path):
    m = ls.Model("m")
    k = m.parameter("k", 1.0)
    x = m.state("x", 1.0)
    m.ode(x, -k * m.delay(x, 0.5, name="d") + 1.0)
    sw = sweep(m, {"k": [0.5, 1.0, 4.0]}, delays="pade:2")
    for suffix in ("npz", "json"):
        back = SweepResult.load(sw.save(tmp_path / f"m.{suffix}"))
        assert back.approx == "pade:2"
        np.testing.assert_array_equal(back.margin, sw.margin)
    with pytest.raises(ls.SpecError, match="CSV"):
        SweepResult.load(sw.save(tmp_path / "m.csv"))
    (tmp_path / "junk.json").write_text('{"a": 1}')
    with pytest.raises(ls.SpecError, match="not a saved sweep"):
        SweepResult.load(tmp_path / "junk.json")
    with pytest.raises(ls.SpecError, match="npz"):
        SweepResult.load(tmp_path / "m.xlsx")


def test_describe_lists_variables_units_and_equations():
    text = _lag().describe()
    assert isinstance(text, str)
    lines = text.splitlines()
    assert lines[0] == "model lag: 1 state, 1 algebraic, 1 input, 1 parameter, 0 delays, 1 output"
    assert "  T = 0.1  [s]  time constant" in lines
    assert "  x = 0  [m]  position" in lines
    assert "  z = 0  [m/s]" in lines
    assert "  d(x)/dt = z" in lines
    assert any(ln.startswith("  0 = ") and ln.endswith("(rate)") for ln in lines)
    assert any(ln.startswith("  y = ") and ln.endswith("[mm]") for ln in lines)
    assert repr(text) == str(text)
    html = text._repr_html_()
    assert "<table>" in html and "time constant" in html and "m/s" in html


def test_describe_shows_delays_with_parameter_tau():
    m = ls.Model("d")
    tau = m.parameter("tau", 0.25, unit="s")
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, 2 * tau, name="lag"))
    text = m.describe()
    assert "  lag = x(t - 0.5 s), delay = (2.*tau)" in text.splitlines()


def test_repr_html_of_results():
    res = simulate(_lag(), 0.01, method="rk4", h=1e-3)
    html = res._repr_html_()
    assert html.startswith("<div>") and "<table>" in html and "m/s" in html and "rk4" in html
    sw = sweep(_map(), {"a": [-1.0, 1.0], "b": [0.0, 1.0]})
    html = sw._repr_html_()
    assert "4 points (grid 2 × 2)" in html and "2 stable, 2 unstable, 0 failed" in html and "1/s" in html
    op = ls.steady_state(_lag())
    html = op._repr_html_()
    assert "<table>" in html and "<td>m/s</td>" in html and "<td>state</td>" in html
    assert math.isclose(op["x"], 1.0)


def test_mode_table_to_pandas_with_and_without_exact_roots():
    import numpy as np
    lam = -2.0 + 2j * np.pi * 12.0
    exact = [lam * (1 + 1e-3), -5.0]
    table = ls.modes([lam, np.conj(lam), -5.0, -40.0 + 2j * np.pi * 30.0], 50.0, exact=exact)
    df = table.to_pandas()
    assert list(df["freq"].round(6)) == [0.0, 12.0, 30.0]
    row = df[df["freq"].round(6) == 12.0].iloc[0]
    assert row["match_freq"] == pytest.approx(table[1].match_freq) and not row["artefact"]
    assert bool(df[df["freq"].round(6) == 30.0].iloc[0]["artefact"])
    assert df.attrs["units"]["freq"] == "Hz"
    plain = ls.modes([lam, np.conj(lam)], 50.0).to_pandas()
    assert "artefact" not in plain.columns and plain["decrement"].iloc[0] == pytest.approx(2.0 / 12.0)
