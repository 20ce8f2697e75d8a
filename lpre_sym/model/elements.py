"""A library of engine and controller elements with their equations and units.

Every element is declared into a :class:`~lpre_sym.model.Model` or one of its
namespaced :class:`~lpre_sym.model.Component` s. The connection convention is
the one of the bundled models: **an element declares its own variables in
its constructor and writes its equations in** ``connect(...)``, which takes
the pressures and flows at its ports as expressions. Engines are loops of
elements feeding each other, so every variable exists before the first
equation is written::

    line = Line(m.component("suc"), L=83.0, xi=1e-6, G0=300.0)   # declares suc.G
    pin = LiquidVolume(m.component("pump"), C=1.2e-3, rho=1140.0, p0=0.4)
    line.connect(p_tank, pin.p)        # L dG/dt = 1e6 (p_in - p_out - xi G|G|)
    pin.connect(line.G, G_pump)        # rho C dp/dt = G_in - G_out

Functions (:func:`pump_rise`, :func:`turbine_flow`, :func:`nozzle_flow`,
:func:`orifice_flow`, …) are the algebraic relations between port values.
The hydromechanical elements of the controllers are defined in
:mod:`lpre_sym.model.controllers` and exported from here too.

Units of the liquid and gas paths (those of the bundled LPRE model):
pressure MPa, mass flow kg/s, density kg/m^3, volume m^3, line inertance
``l/A`` 1/m, compliance ``C = V/E`` m^3/MPa, gas work capacity ``RT`` MJ/kg,
rotor speed rad/s, torque N m, power MW, and the areas of the gas-flow
formulas (:func:`turbine_flow`, :func:`nozzle_flow`) in **10⁻³ m²**: with p
in MPa (10⁶ Pa) and RT in MJ/kg (√RT in 10³ m/s), ``A p/√RT`` with A in m²
is 10⁶/10³ = 10³ times the flow in kg/s, so A is written in units of
10⁻³ m² (:data:`AREA_UNIT`). The hydromechanical elements
(:class:`Cavity`, :class:`SpoolPiston`, :func:`orifice_flow`) use the units of
the selector model: pressure MPa, volume flow m^3/s, position in the unit the
caller chooses through ``x_scale`` (m per unit, e.g. 1e-3 for mm).

**Checked parameters and units.** Every element checks its parameters when it is created (and those of
``connect`` when it is connected): a number must be finite, and positive
where the physics says so (inertances, compliances, densities, volumes,
inertias, areas, lengths, wave speeds, time constants, delays), non-negative
where zero makes sense (loss coefficients, damping); a parameter symbol of
the model (or an expression of parameters) is checked through its value.
Anything else is a :class:`~lpre_sym.errors.ModelError` that names the
element, the parameter and the value. Each port and parameter has a unit;
a declared symbol (``m.input("P1", 5e5, unit="Pa")``) whose ``unit=``
differs from it is refused, naming both units and the element, unless the
element was created with ``convert=True``, which multiplies it by the
factor (pint's: the optional extra ``units``). Expressions (``p + dp``) and
undeclared units are not checked. How units are compared, with pint and
without it, is in :mod:`lpre_sym.model.units`. The element functions
(:func:`pump_rise`, …) check their numeric keywords; they do not know the
model, so a symbol passed to them is taken as it is.

The elements come from the two source papers: the delayed gas-generator
equations (1)–(3) of "Accounting for delays in LPRE low-frequency stability
analysis by the matrix spectrum" (Institute of Technical Mechanics, Dnipro,
2017) and the spool-valve selector of A. V. Nei, "Features of modelling
gas-turbine-engine controllers on digital computers" (CIAM, 2022); the
rest are the textbook lumped elements of engine dynamics.

Examples
--------
A tank feeding a volume through a line, at its steady state:

>>> import casadi as ca
>>> import lpre_sym as ls
>>> from lpre_sym.elements import Line, LiquidVolume
>>> m = ls.Model("feed")
>>> P1 = m.input("P1", 0.5, unit="MPa")
>>> line = Line(m.component("line"), L=80.0, xi=1e-6, G0=100.0)
>>> vol = LiquidVolume(m.component("vol"), C=1e-3, rho=1000.0, p0=0.49)
>>> line.connect(P1, vol.p)
>>> vol.connect(line.G, 100.0 * ca.sqrt(vol.p / 0.49))
>>> op = ls.steady_state(m)
>>> round(float(op["line.G"]), 6), round(float(op["vol.p"]), 6)
(100.0, 0.49)
"""

from __future__ import annotations

import math

import casadi as ca

from ..core.validate import _shown
from ..errors import ModelError
from .controllers import Cavity, IsodromicGovernor, Spool, SpoolPiston, orifice_coefficient, orifice_flow, ssqrt
from .units import Element, check_number

__all__ = [
    "Line", "DistributedLine", "LiquidVolume", "CavitatingInlet", "GasVolume", "Rotor",
    "GasGenerator", "CombustionChamber", "Inflow", "pump_rise", "pump_torque", "pump_power",
    "turbine_flow", "turbine_work", "subsonic_flow_function", "nozzle_gamma", "nozzle_flow",
    "quadratic_loss", "ssqrt", "orifice_coefficient", "orifice_flow", "Cavity", "SpoolPiston", "Spool", "IsodromicGovernor",
    "AREA_UNIT",
]


#: The unit of the flow areas of :func:`turbine_flow` and :func:`nozzle_flow` (10⁻³ m²; see the module docstring),
#: to declare them with: ``m.parameter("A_t", 47.7, unit=AREA_UNIT)``.
AREA_UNIT = "1e-3 m^2"


# ---------------------------------------------------------------------------
# liquid paths
# ---------------------------------------------------------------------------

def quadratic_loss(G, xi):
    """Pressure loss of a line, injector or valve: ``Δp = ξ G|G|`` (MPa for ξ in MPa s^2/kg^2).

    Parameters
    ----------
    G : float or casadi.SX or casadi.MX
        Mass flow (kg/s); the loss takes its sign (``G|G|``).
    xi : float or symbol
        Loss coefficient (MPa s^2/kg^2).

    Returns
    -------
    float or casadi expression
        The pressure loss (MPa).

    Examples
    --------
    >>> quadratic_loss(-10.0, 0.01)
    -1.0
    """
    check_number(xi, "xi", "quadratic_loss", unit="MPa s^2/kg^2", rule="nonneg")
    return xi * G * (ca.fabs(G) if isinstance(G, (ca.SX, ca.MX)) else abs(G))


class Line(Element):
    """Incompressible liquid line (or pump + line) with inertance and quadratic loss.

    Equation (``G`` in kg/s, pressures in MPa, ``L = l/A`` in 1/m)::

        L dG/dt = 1e6 (p_in − p_out − ξ G|G|)

    Assumptions: the liquid is incompressible over the line's length (the
    line is short against the wavelength of the frequencies of interest:
    ``l << a/(4 f_max)``; otherwise use :class:`DistributedLine`); the loss
    is quadratic (turbulent flow) and lumped.

    Parameters
    ----------
    c : Model or Component
        Where the state ``G`` is declared.
    L : float or symbol
        Inertance ``l/A`` (1/m), > 0.
    xi : float or symbol
        Loss coefficient (MPa s^2/kg^2), >= 0.
    G0 : float
        Start value of the flow (kg/s).
    doc : str, optional
        Description of the state ``G``.
    convert : bool, optional
        Convert a declared symbol of another unit (a pressure in Pa at a port
        in MPa) instead of refusing it (default False; see the module docstring).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("l"); line = Line(m, L=100.0, xi=1e-4, G0=10.0)
    >>> line.connect(0.1, 0.09)                   # steady at G = 10: 0.1 - 0.09 = 1e-4 * 10^2
    >>> round(float(ls.steady_state(m)["G"]), 9)
    10.0
    """

    def __init__(self, c, *, L, xi, G0, doc=None, convert=False):
        self._place(c, convert)
        self.L, self.xi = self._par(L, "L", "1/m"), self._par(xi, "xi", "MPa s^2/kg^2", "nonneg")
        self.G = c.state("G", start=self._par(G0, "G0", "kg/s", "finite"), unit="kg/s", doc=doc)

    def connect(self, p_in, p_out):
        """Write ``L dG/dt = 1e6 (p_in − p_out − ξ G|G|)``.

        Parameters
        ----------
        p_in, p_out : float or expression
            Pressures at the line's inlet and outlet (MPa).
        """
        p_in, p_out = self._port(p_in, "p_in", "MPa"), self._port(p_out, "p_out", "MPa")
        self.c.ode(self.G, 1e6 * (p_in - p_out - self.xi * self.G * ca.fabs(self.G)) / self.L)


class DistributedLine(Element):
    """A long liquid line by the method of characteristics: two transport delays with reflection.

    Along the characteristics ``dx/dt = ±a`` of the water-hammer equations the
    Riemann variables ``p ± Z G`` travel unchanged but for friction, so with
    ``T = l/a`` and the characteristic impedance ``Z = a/A`` (MPa s/kg: ``1e-6 a/A``)::

        p_out(t) + Z G_out(t) = p_in(t − T)  + Z G_in(t − T)  − ξ G_in(t − T)|G_in(t − T)|
        p_in(t)  − Z G_in(t)  = p_out(t − T) − Z G_out(t − T) + ξ G_out(t − T)|G_out(t − T)|

    The flows at both ends are algebraic variables ``G_in``, ``G_out``; the
    pressures are those of the elements at the ends (volumes, pumps). The
    friction ``ξ G|G|`` of the whole line is lumped on each characteristic,
    which keeps the steady loss ``p_in − p_out = ξ G²`` exact. The delayed
    algebraic variables make the model a *neutral* delay system: with
    friction the difference operator's spectral radius is
    ``|1 − 2ξ|G|/Z| < 1`` (strongly stable); a lossless line sits on the
    boundary (every reflection returns undamped).

    Parameters
    ----------
    c : Model or Component
    length : float
        Line length (m), > 0.
    area : float
        Flow area (m^2), > 0.
    a : float
        Wave speed (m/s), including the wall compliance, > 0.
    xi : float
        Loss coefficient of the whole line (MPa s^2/kg^2), >= 0.
    G0 : float
        Start value of both flows (kg/s).
    doc : str, optional
        Description of ``G_in`` (default: "flow at the line's inlet").
    convert : bool, optional
        Convert declared symbols of other units instead of refusing them (default False).

    Notes
    -----
    The delays are the line's own: ``T = length/a`` must be a number (or a
    parameter expression) known when the model is built.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("pipe")
    >>> line = DistributedLine(m.component("pipe"), length=10.0, area=0.01, a=1000.0, xi=0.0, G0=0.0)
    >>> round(line.T, 6), round(line.Z, 9)
    (0.01, 0.1)
    """

    def __init__(self, c, *, length, area, a, xi=0.0, G0=0.0, doc=None, convert=False):
        self._place(c, convert)
        length, area, a = self._par(length, "length", "m"), self._par(area, "area", "m^2"), self._par(a, "a", "m/s")
        self.xi = self._par(xi, "xi", "MPa s^2/kg^2", "nonneg")
        G0 = self._par(G0, "G0", "kg/s", "finite")
        self.T = length / a
        self.Z = 1e-6 * a / area
        self.G_in = c.algebraic("G_in", start=G0, unit="kg/s", doc=doc or "flow at the line's inlet")
        self.G_out = c.algebraic("G_out", start=G0, unit="kg/s", doc="flow at the line's outlet")

    def connect(self, p_in, p_out):
        """Write the two characteristic equations between the end pressures.

        Declares the delays ``fwd`` and ``bwd`` (of ``T``) and the algebraic
        equations ``C_plus`` and ``C_minus``.

        Parameters
        ----------
        p_in, p_out : float or expression
            Pressures of the elements at the line's inlet and outlet (MPa).
        """
        c, Z, xi = self.c, self.Z, self.xi
        p_in, p_out = self._port(p_in, "p_in", "MPa"), self._port(p_out, "p_out", "MPa")
        fwd = c.delay(p_in + Z * self.G_in - xi * self.G_in * ca.fabs(self.G_in), self.T, name="fwd",
                      doc="forward wave p + Z G leaving the inlet, arriving T later")
        bwd = c.delay(p_out - Z * self.G_out + xi * self.G_out * ca.fabs(self.G_out), self.T, name="bwd",
                      doc="backward wave p - Z G leaving the outlet, arriving T later")
        c.alg(p_out + Z * self.G_out - fwd, name="C_plus")
        c.alg(p_in - Z * self.G_in - bwd, name="C_minus")


class LiquidVolume(Element):
    """Liquid volume with compliance ``C = V/E`` (m^3/MPa): ``ρ C dp/dt = G_in − G_out``.

    Assumptions: one pressure for the whole volume (its size is small
    against the wavelength), constant bulk modulus ``E`` (include the wall
    compliance in it), mass flows in kg/s.

    Parameters
    ----------
    c : Model or Component
    C : float or symbol
        Compliance (m^3/MPa), > 0.
    rho : float or symbol
        Density (kg/m^3), > 0.
    p0 : float
        Start pressure (MPa).
    doc : str, optional
        Description of the pressure state.
    state_name : str
        Name of the pressure state (default ``"p"``).
    convert : bool, optional
        Convert declared symbols of other units instead of refusing them (default False).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("v"); v = LiquidVolume(m, C=1e-3, rho=1000.0, p0=1.0); v.connect(2.0, 1.0)
    >>> m.states
    ['p']
    """

    state_name = "p"

    def __init__(self, c, *, C, rho, p0, doc=None, state_name=None, convert=False):
        self._place(c, convert)
        self.C, self.rho = self._par(C, "C", "m^3/MPa"), self._par(rho, "rho", "kg/m^3")
        self.p = c.state(state_name or self.state_name, start=self._par(p0, "p0", "MPa", "finite"), unit="MPa",
                         doc=doc)

    def connect(self, G_in, G_out):
        """Write ``ρ C dp/dt = G_in − G_out``.

        Parameters
        ----------
        G_in, G_out : float or expression
            Mass flows into and out of the volume (kg/s).
        """
        G_in, G_out = self._port(G_in, "G_in", "kg/s"), self._port(G_out, "G_out", "kg/s")
        self.c.ode(self.p, (G_in - G_out) / (self.rho * self.C))


class CavitatingInlet(LiquidVolume):
    """Pump inlet with cavitation compliance ``C = −dV_cav/dp`` (m^3/MPa).

    The cavities at the inducer shrink when the inlet pressure rises, which
    acts as a compliance; the balance is that of :class:`LiquidVolume`, with
    the state named ``pin`` (pump inlet pressure). This is the compliance of
    the classic feed-system ("POGO"-like) mode of paper 1's engine.
    """

    state_name = "pin"

    def __init__(self, c, *, C, rho, p0, doc="pump inlet pressure", convert=False):
        super().__init__(c, C=C, rho=rho, p0=p0, doc=doc, convert=convert)


def pump_rise(w, G, *, dp_n, G_n, w_n, h0):
    """Pressure rise of a centrifugal pump by the similarity laws (MPa).

    ``Δp = Δp_n (h0 (w/w_n)^2 − (h0 − 1)(G/G_n)^2)``: a parabolic head–flow
    curve through the nominal point (``Δp_n``, ``G_n``, ``w_n``) with shut-off
    head ``h0 Δp_n`` at nominal speed; head scales with ``w^2`` at similar
    flows.

    Parameters
    ----------
    w : float or expression
        Rotor speed (rad/s).
    G : float or expression
        Mass flow through the pump (kg/s).
    dp_n : float or symbol
        Nominal pressure rise ``Δp_n`` (MPa).
    G_n : float or symbol
        Nominal mass flow (kg/s).
    w_n : float or symbol
        Nominal rotor speed (rad/s).
    h0 : float or symbol
        Shut-off head at nominal speed relative to ``Δp_n`` (dimensionless).

    Returns
    -------
    float or expression
        The pressure rise ``Δp`` (MPa).

    Examples
    --------
    >>> pump_rise(1800.0, 300.0, dp_n=25.0, G_n=300.0, w_n=1800.0, h0=1.2)
    25.0
    """
    for value, name, unit in ((dp_n, "dp_n", "MPa"), (G_n, "G_n", "kg/s"), (w_n, "w_n", "rad/s"), (h0, "h0", "1")):
        check_number(value, name, "pump_rise", unit=unit)
    return dp_n * (h0 * (w / w_n) ** 2 - (h0 - 1) * (G / G_n) ** 2)


def pump_power(G, dp, *, rho, eta):
    """Shaft power of a pump (MW): ``G Δp / (ρ η)`` with Δp in MPa.

    Parameters
    ----------
    G : float or expression
        Mass flow through the pump (kg/s).
    dp : float or expression
        Pressure rise of the pump (MPa).
    rho : float or symbol
        Liquid density (kg/m^3).
    eta : float or symbol
        Pump efficiency (dimensionless).

    Returns
    -------
    float or expression
        The shaft power (MW).

    Examples
    --------
    >>> pump_power(1000.0, 10.0, rho=1000.0, eta=0.5)
    20.0
    """
    check_number(rho, "rho", "pump_power", unit="kg/m^3")
    check_number(eta, "eta", "pump_power", rule="efficiency")
    return G * dp / (rho * eta)


def pump_torque(w, G, dp, *, rho, eta):
    """Shaft torque of a pump (N m): ``1e6 G Δp / (ρ η w)``.

    Parameters
    ----------
    w : float or expression
        Rotor speed (rad/s).
    G : float or expression
        Mass flow through the pump (kg/s).
    dp : float or expression
        Pressure rise of the pump (MPa).
    rho : float or symbol
        Liquid density (kg/m^3).
    eta : float or symbol
        Pump efficiency (dimensionless).

    Returns
    -------
    float or expression
        The shaft torque (N m).

    Examples
    --------
    >>> pump_torque(1000.0, 1000.0, 10.0, rho=1000.0, eta=0.5)
    20000.0
    """
    check_number(rho, "rho", "pump_torque", unit="kg/m^3")
    check_number(eta, "eta", "pump_torque", rule="efficiency")
    return 1e6 * G * dp / (rho * eta * w)


# ---------------------------------------------------------------------------
# gas paths
# ---------------------------------------------------------------------------

def subsonic_flow_function(pi, kap):
    """``ψ(π) = sqrt(2κ/(κ−1) (π^(−2/κ) − π^(−(κ+1)/κ)))`` of a subcritical nozzle, ``π = p_in/p_out``.

    Parameters
    ----------
    pi : float or expression
        Pressure ratio ``π = p_in/p_out`` across the nozzle (dimensionless).
    kap : float or symbol
        Adiabatic index ``κ`` of the gas, > 1.

    Returns
    -------
    casadi expression
        The flow function ``ψ(π)`` (dimensionless).

    Examples
    --------
    >>> round(float(subsonic_flow_function(1.0, 1.4)), 12)
    0.0
    """
    check_number(kap, "kap", "subsonic_flow_function", rule="kappa")
    return ca.sqrt(2 * kap / (kap - 1) * (pi ** (-2 / kap) - pi ** (-(kap + 1) / kap)))


def turbine_flow(p_in, p_out, RT, *, A_T, kap):
    """Subcritical turbine nozzle flow (kg/s): ``A_T p_in / sqrt(RT) ψ(p_in/p_out)``.

    Paper 1's eq. (3) before linearisation. ``A_T`` is in 10⁻³ m²: in SI,
    ``G = A p ψ/√(RT)`` with A in m², p in Pa and RT in J/kg; with p in MPa
    (10⁶ Pa) and RT in MJ/kg (√RT in 10³ m/s) the same G needs
    ``10³ A[m²] p ψ/√RT``, and the factor 10³ is the unit of ``A_T``.

    Parameters
    ----------
    p_in, p_out : float or expression
        Pressures upstream and downstream of the turbine nozzle (MPa).
    RT : float or expression
        Work capacity ``R T`` of the gas entering the turbine (MJ/kg).
    A_T : float or symbol
        Turbine nozzle area (10⁻³ m², :data:`AREA_UNIT`), > 0.
    kap : float or symbol
        Adiabatic index ``κ`` of the gas, > 1.

    Returns
    -------
    casadi expression
        The mass flow through the turbine (kg/s).

    Examples
    --------
    A nozzle of 0.01 m² (10 in units of 10⁻³ m²) at 28 → 19 MPa, RT = 0.19 MJ/kg:

    >>> round(float(turbine_flow(28.0, 19.0, 0.19, A_T=10.0, kap=1.33)), 1)
    412.7
    """
    check_number(A_T, "A_T", "turbine_flow", unit=AREA_UNIT)
    check_number(kap, "kap", "turbine_flow", rule="kappa")
    return A_T * p_in / ca.sqrt(RT) * subsonic_flow_function(p_in / p_out, kap)


def turbine_work(p_in, p_out, RT, *, kap, eta_T):
    """Specific work of a turbine (MJ/kg) and the ``RT`` of the gas leaving it.

    ``L_T = η_T κ/(κ−1) RT (1 − π^(−(κ−1)/κ))``, ``RT_out = RT (1 − η_T (1 − π^(−(κ−1)/κ)))``.

    Parameters
    ----------
    p_in, p_out : float or expression
        Pressures at the turbine inlet and outlet (MPa); ``π = p_in/p_out``.
    RT : float or expression
        Work capacity ``R T`` of the gas entering the turbine (MJ/kg).
    kap : float or symbol
        Adiabatic index ``κ`` of the gas.
    eta_T : float or symbol
        Turbine efficiency ``η_T`` (dimensionless).

    Returns
    -------
    L_T : float or expression
        Specific work of the turbine (MJ/kg).
    RT_out : float or expression
        Work capacity of the gas leaving it (MJ/kg).

    Examples
    --------
    >>> L, RT_out = turbine_work(2.0, 1.0, 1.0, kap=1.4, eta_T=1.0)
    >>> round(float(L + RT_out * 1.4 / 0.4), 12) == round(1.4 / 0.4, 12)   # energy: cp T_in = L + cp T_out
    True
    """
    check_number(kap, "kap", "turbine_work", rule="kappa")
    check_number(eta_T, "eta_T", "turbine_work", rule="efficiency")
    x = 1 - (p_in / p_out) ** (-(kap - 1) / kap)
    return eta_T * kap / (kap - 1) * RT * x, RT * (1 - eta_T * x)


def nozzle_gamma(kap):
    """``Γ(κ) = sqrt(κ) (2/(κ+1))^((κ+1)/(2(κ−1)))`` of a choked throat.

    Parameters
    ----------
    kap : float
        Adiabatic index ``κ`` of the gas, > 1 (a number: computed with :mod:`math`).

    Returns
    -------
    float
        ``Γ(κ)``, the factor of :func:`nozzle_flow`.

    Examples
    --------
    >>> round(nozzle_gamma(1.4), 6)
    0.684731
    """
    if isinstance(kap, (ca.SX, ca.MX)):
        raise ModelError(f"nozzle_gamma: `kap` must be a number (it is computed with math); got {_shown(kap)}")
    check_number(kap, "kap", "nozzle_gamma", rule="kappa")
    return math.sqrt(kap) * (2 / (kap + 1)) ** ((kap + 1) / (2 * (kap - 1)))


def nozzle_flow(p, RT, *, A_t, gamma):
    """Choked nozzle throat flow (kg/s): ``A_t Γ p / sqrt(RT)`` (A_t in 10⁻³ m², p in MPa, RT in MJ/kg).

    In SI ``G = A Γ p/√(RT)`` (m², Pa, J/kg); with MPa and MJ/kg the factor
    10⁶/10³ = 10³ is taken into the unit of ``A_t`` (see :func:`turbine_flow`).

    Parameters
    ----------
    p : float or expression
        Pressure upstream of the throat (MPa).
    RT : float or expression
        Work capacity ``R T`` of the gas (MJ/kg).
    A_t : float or symbol
        Throat area (10⁻³ m², :data:`AREA_UNIT`), > 0.
    gamma : float or symbol
        ``Γ(κ)`` of the gas, from :func:`nozzle_gamma`, > 0.

    Returns
    -------
    casadi expression
        The mass flow through the throat (kg/s).

    Examples
    --------
    A throat of 0.05 m² (50 in units of 10⁻³ m²) at 15 MPa, RT = 1.25 MJ/kg, κ = 1.2:

    >>> round(float(nozzle_flow(15.0, 1.25, A_t=50.0, gamma=nozzle_gamma(1.2))), 1)
    435.0
    """
    check_number(A_t, "A_t", "nozzle_flow", unit=AREA_UNIT)
    check_number(gamma, "gamma", "nozzle_flow", unit="1")
    return A_t * gamma * p / ca.sqrt(RT)


class GasVolume(Element):
    """Gas volume (manifold, duct, chamber) with a given work capacity:
    ``dp/dt = κ RT / V (G_in − G_out)``.

    Assumptions: isentropic filling and emptying at the gas state ``RT`` of
    the volume (its energy equation reduced to that), one pressure in the
    volume.

    Parameters
    ----------
    c : Model or Component
    kap : float or symbol
        Adiabatic index, >= 1 (1: isothermal filling).
    V : float or symbol
        Volume (m^3), > 0.
    p0 : float
        Start pressure (MPa).
    doc : str, optional
        Description of the pressure state ``p``.
    convert : bool, optional
        Convert declared symbols of other units instead of refusing them (default False).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("g"); v = GasVolume(m, kap=1.2, V=0.1, p0=1.0); v.connect(1.0, 1.0, 1.0)
    >>> m.states
    ['p']
    """

    def __init__(self, c, *, kap, V, p0, doc=None, convert=False):
        self._place(c, convert)
        self.kap, self.V = self._par(kap, "kap", "1", "kappa_iso"), self._par(V, "V", "m^3")
        self.p = c.state("p", start=self._par(p0, "p0", "MPa", "finite"), unit="MPa", doc=doc)

    def connect(self, G_in, G_out, RT):
        """Write ``dp/dt = κ RT / V (G_in − G_out)``.

        Parameters
        ----------
        G_in, G_out : float or expression
            Mass flows into and out of the volume (kg/s).
        RT : float or expression
            Work capacity ``R T`` of the gas in the volume (MJ/kg).
        """
        G_in, G_out = self._port(G_in, "G_in", "kg/s"), self._port(G_out, "G_out", "kg/s")
        RT = self._port(RT, "RT", "MJ/kg")
        self.c.ode(self.p, self.kap * RT / self.V * (G_in - G_out))


class Rotor(Element):
    """Turbopump (or spool) rotor: ``J dw/dt = Σ torques`` (kg m^2, rad/s, N m).

    Parameters
    ----------
    c : Model or Component
    J : float or symbol
        Polar moment of inertia (kg m^2), > 0.
    w0 : float
        Start speed (rad/s).
    doc : str, optional
        Description of the speed state ``w``.
    convert : bool, optional
        Convert declared symbols of other units instead of refusing them (default False).
    """

    def __init__(self, c, *, J, w0, doc="TPU rotor speed", convert=False):
        self._place(c, convert)
        self.J = self._par(J, "J", "kg m^2")
        self.w = c.state("w", start=self._par(w0, "w0", "rad/s", "finite"), unit="rad/s", doc=doc)

    def connect(self, torque):
        """Write ``J dw/dt = torque``.

        Parameters
        ----------
        torque : float or expression
            Sum of the torques on the rotor (N m), e.g. the turbine's minus the pumps'.
        """
        self.c.ode(self.w, self._port(torque, "torque", "N m") / self.J)


class GasGenerator(Element):
    """Gas generator with the conversion lags of both components: paper 1's eqs. (1)–(3).

    Equations (the delays: ``τ`` of the oxidizer, ``τ′`` of the fuel)::

        (1)  dp/dt = κ RT / V [G_o(t − τ) + G_f(t − τ′) − G_T]
        (2)  k = G_o(t − τ) / G_f(t − τ′),   RT = RT_n ((1 + k_n)/(1 + k))^ν
        (3)  G_T = G_T(p, RT, p_out)          (the outflow: :func:`turbine_flow`)

    ``RT(k)`` is the power law that an oxidizer-rich (``ν > 0``) or
    fuel-rich generator follows near its nominal mixture ratio ``k_n``; the
    linearisation of (2) is paper 1's form. Declares the state ``p`` and the
    algebraic variables ``k``, ``RT``, ``GT``; :meth:`connect` declares the
    delays ``tau_o``, ``tau_f`` and returns the delayed flows.

    Parameters
    ----------
    c : Model or Component
    p0, k0, RT0, GT0 : float
        Start values (MPa, 1, MJ/kg, kg/s).
    kap, V : float or symbol
        Adiabatic index (>= 1) and volume (m^3, > 0).
    RT_n, k_n, nu : float or symbol
        The ``RT(k)`` law: ``RT_n`` (MJ/kg) and ``k_n`` (1) > 0, the exponent ``nu`` (1) finite.
    tau_o, tau_f : float or symbol
        The conversion lags (s), > 0.
    convert : bool, optional
        Convert declared symbols of other units instead of refusing them (default False).
    """

    def __init__(self, c, *, p0, k0, RT0, GT0, kap, V, RT_n, k_n, nu, tau_o, tau_f, convert=False):
        self._place(c, convert)
        self.kap, self.V = self._par(kap, "kap", "1", "kappa_iso"), self._par(V, "V", "m^3")
        self.RT_n, self.k_n = self._par(RT_n, "RT_n", "MJ/kg"), self._par(k_n, "k_n", "1")
        self.nu = self._par(nu, "nu", "1", "finite")
        self.tau_o, self.tau_f = self._par(tau_o, "tau_o", "s"), self._par(tau_f, "tau_f", "s")
        start = {k: self._par(v, k, u, "finite") for k, v, u in
                 (("p0", p0, "MPa"), ("k0", k0, "1"), ("RT0", RT0, "MJ/kg"), ("GT0", GT0, "kg/s"))}
        self.p = c.state("p", start=start["p0"], unit="MPa", doc="GG pressure")
        self.k = c.algebraic("k", start=start["k0"], unit="1", doc="GG mixture ratio of the gas formed (delayed flows)")
        self.RT = c.algebraic("RT", start=start["RT0"], unit="MJ/kg", doc="GG gas work capacity R*T, eq (2)")
        self.GT = c.algebraic("GT", start=start["GT0"], unit="kg/s", doc="GG outflow through the turbine, eq (3)")

    def connect(self, G_o, G_f, G_T_expr):
        """Write (1)–(3) and declare the delays ``tau_o``, ``tau_f``.

        Parameters
        ----------
        G_o, G_f : float or expression
            Oxidizer and fuel mass flows injected into the generator (kg/s).
        G_T_expr : expression
            Outflow ``G_T(p, RT, p_out)`` through the turbine (kg/s), e.g. :func:`turbine_flow`
            of ``self.p`` and ``self.RT``; the algebraic variable ``GT`` is set equal to it.

        Returns
        -------
        G_od, G_fd : expression
            The delayed flows ``G_o(t − τ)`` and ``G_f(t − τ′)`` (kg/s).
        """
        c = self.c
        G_o, G_f = self._port(G_o, "G_o", "kg/s"), self._port(G_f, "G_f", "kg/s")
        G_T_expr = self._port(G_T_expr, "G_T_expr", "kg/s")
        G_od = c.delay(G_o, self.tau_o, name="tau_o", doc="oxidizer converted in the GG: G_o(t - tau)")
        G_fd = c.delay(G_f, self.tau_f, name="tau_f", doc="fuel converted in the GG: G_f(t - tau')")
        c.alg(self.k * G_fd - G_od, name="mixture")
        c.alg(self.RT - self.RT_n * ((1 + self.k_n) / (1 + self.k)) ** self.nu, name="RT_of_k")
        c.alg(self.GT - G_T_expr, name="outflow")
        c.ode(self.p, self.kap * self.RT / self.V * (G_od + G_fd - self.GT))
        return G_od, G_fd


class Inflow:
    """One injected stream of a :class:`CombustionChamber`: its flow, the oxidizer fraction of it,
    its combustion lag and the name of that delay.

    Parameters
    ----------
    G : float or expression
        The injected mass flow (kg/s).
    ox_fraction : float or expression
        The oxidizer fraction of the stream, in [0, 1].
    tau : float or symbol
        Its combustion lag (s), > 0.
    name : str
        The name of the delay.
    doc : str, optional
        Its description.
    """

    def __init__(self, G, ox_fraction, tau, name, doc=None):
        check_number(ox_fraction, "ox_fraction", "Inflow", rule="fraction")
        check_number(tau, "tau", "Inflow", unit="s")
        if not isinstance(name, str):
            raise ModelError(f"Inflow: `name` must be the name of its delay (a str); got {_shown(name)}")
        self.G, self.ox_fraction, self.tau, self.name, self.doc = G, ox_fraction, tau, name, doc


class CombustionChamber(GasVolume):
    """Combustion chamber with combustion lags and a choked nozzle.

    Each injected stream ``i`` burns ``τ_i`` after injection; the products'
    work capacity follows the mixture ratio of what burns::

        G_b,i = G_i(t − τ_i),   ox_b = Σ φ_i G_b,i   (φ_i: oxidizer fraction of stream i)
        k_c = ox_b / (Σ G_b,i − ox_b),   RT_c = RT_n (k_c / k_n)^ε
        dp/dt = κ RT_c / V (Σ G_b,i − G_noz),   G_noz = A_t Γ p / sqrt(RT_c)

    Assumptions: the "time-lag" combustion model (paper 1: combustion delay
    τ of 1e-3 … 1e-2 s), the products mixed at once, ``RT_c(k)`` a power law
    near ``k_n`` (below stoichiometric ``ε > 0``).

    Parameters
    ----------
    c : Model or Component
    kap, V, p0 : float or symbol
        Adiabatic index (>= 1), volume (m^3, > 0), start pressure (MPa).
    RT_n, k_n, eps : float or symbol
        The ``RT_c(k)`` law: ``RT_n`` (MJ/kg) and ``k_n`` (1) > 0, the exponent ``eps`` (1) finite.
    A_t, gamma : float or symbol
        Throat area (10⁻³ m², see :func:`nozzle_flow`; > 0) and :func:`nozzle_gamma` of the products (> 0).
    doc : str, optional
        Description of the pressure state ``p``.
    convert : bool, optional
        Convert declared symbols of other units instead of refusing them (default False).
    """

    def __init__(self, c, *, kap, V, p0, RT_n, k_n, eps, A_t, gamma, doc="chamber pressure", convert=False):
        super().__init__(c, kap=kap, V=V, p0=p0, doc=doc, convert=convert)
        self.RT_n, self.k_n = self._par(RT_n, "RT_n", "MJ/kg"), self._par(k_n, "k_n", "1")
        self.eps = self._par(eps, "eps", "1", "finite")
        self.A_t, self.gamma = self._par(A_t, "A_t", AREA_UNIT), self._par(gamma, "gamma", "1")
        self.k_c = self.RT_c = self.G_noz = None

    def connect(self, *inflows: Inflow):
        """Write the chamber for the injected streams; sets ``k_c``, ``RT_c``, ``G_noz`` (expressions).

        Parameters
        ----------
        *inflows : Inflow
            The injected streams; each one's flow is delayed by its ``tau`` under its ``name``.

        Returns
        -------
        list of expression
            The burnt flows ``G_i(t − τ_i)`` (kg/s), in the order of ``inflows``.
        """
        if not inflows or not all(isinstance(s, Inflow) for s in inflows):
            raise ModelError(f"{self._where}: connect takes one or more Inflow(G, ox_fraction, tau, name); got "
                             f"{', '.join(_shown(s) for s in inflows) or 'none'}")
        burnt, ox_b = [], 0
        for s in inflows:
            G = self._port(s.G, f"G of inflow {s.name!r}", "kg/s")
            tau = self._par(s.tau, f"tau of inflow {s.name!r}", "s")
            burnt.append(self.c.delay(G, tau, name=s.name, doc=s.doc))
            ox_b = ox_b + burnt[-1] * self._par(s.ox_fraction, f"ox_fraction of inflow {s.name!r}", "1", "fraction")
        total = burnt[0]
        for b in burnt[1:]:
            total = total + b
        self.k_c = ox_b / (total - ox_b)
        self.RT_c = self.RT_n * (self.k_c / self.k_n) ** self.eps
        self.G_noz = nozzle_flow(self.p, self.RT_c, A_t=self.A_t, gamma=self.gamma)
        super().connect(total, self.G_noz, self.RT_c)
        return burnt
