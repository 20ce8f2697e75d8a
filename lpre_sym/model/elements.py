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

Units of the liquid and gas paths (those of the bundled LPRE model):
pressure MPa, mass flow kg/s, density kg/m^3, volume m^3, line inertance
``l/A`` 1/m, compliance ``C = V/E`` m^3/MPa, gas work capacity ``RT`` MJ/kg,
rotor speed rad/s, torque N m, power MW. The hydromechanical elements
(:class:`Cavity`, :class:`SpoolPiston`, :func:`orifice_flow`) use the units of
the selector model: pressure MPa, volume flow m^3/s, position in the unit the
caller chooses through ``x_scale`` (m per unit, e.g. 1e-3 for mm).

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

__all__ = [
    "Line", "DistributedLine", "LiquidVolume", "CavitatingInlet", "GasVolume", "Rotor",
    "GasGenerator", "CombustionChamber", "Inflow", "pump_rise", "pump_torque", "pump_power",
    "turbine_flow", "turbine_work", "subsonic_flow_function", "nozzle_gamma", "nozzle_flow",
    "quadratic_loss", "ssqrt", "orifice_coefficient", "orifice_flow", "Cavity", "SpoolPiston", "Spool", "IsodromicGovernor",
]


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
    return xi * G * (ca.fabs(G) if isinstance(G, (ca.SX, ca.MX)) else abs(G))


class Line:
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
        Inertance ``l/A`` (1/m).
    xi : float or symbol
        Loss coefficient (MPa s^2/kg^2).
    G0 : float
        Start value of the flow (kg/s).
    doc : str, optional
        Description of the state ``G``.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("l"); line = Line(m, L=100.0, xi=1e-4, G0=10.0)
    >>> line.connect(0.1, 0.09)                   # steady at G = 10: 0.1 - 0.09 = 1e-4 * 10^2
    >>> round(float(ls.steady_state(m)["G"]), 9)
    10.0
    """

    def __init__(self, c, *, L, xi, G0, doc=None):
        self.c, self.L, self.xi = c, L, xi
        self.G = c.state("G", start=G0, unit="kg/s", doc=doc)

    def connect(self, p_in, p_out):
        """Write ``L dG/dt = 1e6 (p_in − p_out − ξ G|G|)``.

        Parameters
        ----------
        p_in, p_out : float or expression
            Pressures at the line's inlet and outlet (MPa).
        """
        self.c.ode(self.G, 1e6 * (p_in - p_out - self.xi * self.G * ca.fabs(self.G)) / self.L)


class DistributedLine:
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
        Line length (m).
    area : float
        Flow area (m^2).
    a : float
        Wave speed (m/s), including the wall compliance.
    xi : float
        Loss coefficient of the whole line (MPa s^2/kg^2).
    G0 : float
        Start value of both flows (kg/s).
    doc : str, optional
        Description of ``G_in`` (default: "flow at the line's inlet").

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

    def __init__(self, c, *, length, area, a, xi=0.0, G0=0.0, doc=None):
        self.c, self.xi = c, xi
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
        fwd = c.delay(p_in + Z * self.G_in - xi * self.G_in * ca.fabs(self.G_in), self.T, name="fwd",
                      doc="forward wave p + Z G leaving the inlet, arriving T later")
        bwd = c.delay(p_out - Z * self.G_out + xi * self.G_out * ca.fabs(self.G_out), self.T, name="bwd",
                      doc="backward wave p - Z G leaving the outlet, arriving T later")
        c.alg(p_out + Z * self.G_out - fwd, name="C_plus")
        c.alg(p_in - Z * self.G_in - bwd, name="C_minus")


class LiquidVolume:
    """Liquid volume with compliance ``C = V/E`` (m^3/MPa): ``ρ C dp/dt = G_in − G_out``.

    Assumptions: one pressure for the whole volume (its size is small
    against the wavelength), constant bulk modulus ``E`` (include the wall
    compliance in it), mass flows in kg/s.

    Parameters
    ----------
    c : Model or Component
    C : compliance (m^3/MPa)
    rho : density (kg/m^3)
    p0 : start pressure (MPa)
    state_name : str
        Name of the pressure state (default ``"p"``).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("v"); v = LiquidVolume(m, C=1e-3, rho=1000.0, p0=1.0); v.connect(2.0, 1.0)
    >>> m.states
    ['p']
    """

    state_name = "p"

    def __init__(self, c, *, C, rho, p0, doc=None, state_name=None):
        self.c, self.C, self.rho = c, C, rho
        self.p = c.state(state_name or self.state_name, start=p0, unit="MPa", doc=doc)

    def connect(self, G_in, G_out):
        """Write ``ρ C dp/dt = G_in − G_out``.

        Parameters
        ----------
        G_in, G_out : float or expression
            Mass flows into and out of the volume (kg/s).
        """
        self.c.ode(self.p, (G_in - G_out) / (self.rho * self.C))


class CavitatingInlet(LiquidVolume):
    """Pump inlet with cavitation compliance ``C = −dV_cav/dp`` (m^3/MPa).

    The cavities at the inducer shrink when the inlet pressure rises, which
    acts as a compliance; the balance is that of :class:`LiquidVolume`, with
    the state named ``pin`` (pump inlet pressure). This is the compliance of
    the classic feed-system ("POGO"-like) mode of paper 1's engine.
    """

    state_name = "pin"

    def __init__(self, c, *, C, rho, p0, doc="pump inlet pressure"):
        super().__init__(c, C=C, rho=rho, p0=p0, doc=doc)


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
        Adiabatic index ``κ`` of the gas.

    Returns
    -------
    casadi expression
        The flow function ``ψ(π)`` (dimensionless).

    Examples
    --------
    >>> round(float(subsonic_flow_function(1.0, 1.4)), 12)
    0.0
    """
    return ca.sqrt(2 * kap / (kap - 1) * (pi ** (-2 / kap) - pi ** (-(kap + 1) / kap)))


def turbine_flow(p_in, p_out, RT, *, A_T, kap):
    """Subcritical turbine nozzle flow (kg/s): ``A_T p_in / sqrt(RT) ψ(p_in/p_out)``.

    Paper 1's eq. (3) before linearisation. ``A_T`` in m^2 (with MPa and
    MJ/kg the units cancel to kg/s).

    Parameters
    ----------
    p_in, p_out : float or expression
        Pressures upstream and downstream of the turbine nozzle (MPa).
    RT : float or expression
        Work capacity ``R T`` of the gas entering the turbine (MJ/kg).
    A_T : float or symbol
        Turbine nozzle area (m^2).
    kap : float or symbol
        Adiabatic index ``κ`` of the gas.

    Returns
    -------
    casadi expression
        The mass flow through the turbine (kg/s).
    """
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
    x = 1 - (p_in / p_out) ** (-(kap - 1) / kap)
    return eta_T * kap / (kap - 1) * RT * x, RT * (1 - eta_T * x)


def nozzle_gamma(kap):
    """``Γ(κ) = sqrt(κ) (2/(κ+1))^((κ+1)/(2(κ−1)))`` of a choked throat.

    Parameters
    ----------
    kap : float
        Adiabatic index ``κ`` of the gas (a number: computed with :mod:`math`).

    Returns
    -------
    float
        ``Γ(κ)``, the factor of :func:`nozzle_flow`.

    Examples
    --------
    >>> round(nozzle_gamma(1.4), 6)
    0.684731
    """
    return math.sqrt(kap) * (2 / (kap + 1)) ** ((kap + 1) / (2 * (kap - 1)))


def nozzle_flow(p, RT, *, A_t, gamma):
    """Choked nozzle throat flow (kg/s): ``A_t Γ p / sqrt(RT)`` (m^2, MPa, MJ/kg).

    Parameters
    ----------
    p : float or expression
        Pressure upstream of the throat (MPa).
    RT : float or expression
        Work capacity ``R T`` of the gas (MJ/kg).
    A_t : float or symbol
        Throat area (m^2).
    gamma : float or symbol
        ``Γ(κ)`` of the gas, from :func:`nozzle_gamma`.

    Returns
    -------
    casadi expression
        The mass flow through the throat (kg/s).
    """
    return A_t * gamma * p / ca.sqrt(RT)


class GasVolume:
    """Gas volume (manifold, duct, chamber) with a given work capacity:
    ``dp/dt = κ RT / V (G_in − G_out)``.

    Assumptions: isentropic filling and emptying at the gas state ``RT`` of
    the volume (its energy equation reduced to that), one pressure in the
    volume.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("g"); v = GasVolume(m, kap=1.2, V=0.1, p0=1.0); v.connect(1.0, 1.0, 1.0)
    >>> m.states
    ['p']
    """

    def __init__(self, c, *, kap, V, p0, doc=None):
        self.c, self.kap, self.V = c, kap, V
        self.p = c.state("p", start=p0, unit="MPa", doc=doc)

    def connect(self, G_in, G_out, RT):
        """Write ``dp/dt = κ RT / V (G_in − G_out)``.

        Parameters
        ----------
        G_in, G_out : float or expression
            Mass flows into and out of the volume (kg/s).
        RT : float or expression
            Work capacity ``R T`` of the gas in the volume (MJ/kg).
        """
        self.c.ode(self.p, self.kap * RT / self.V * (G_in - G_out))


class Rotor:
    """Turbopump (or spool) rotor: ``J dw/dt = Σ torques`` (kg m^2, rad/s, N m)."""

    def __init__(self, c, *, J, w0, doc="TPU rotor speed"):
        self.c, self.J = c, J
        self.w = c.state("w", start=w0, unit="rad/s", doc=doc)

    def connect(self, torque):
        """Write ``J dw/dt = torque``.

        Parameters
        ----------
        torque : float or expression
            Sum of the torques on the rotor (N m), e.g. the turbine's minus the pumps'.
        """
        self.c.ode(self.w, torque / self.J)


class GasGenerator:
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
    p0, k0, RT0, GT0 : start values (MPa, 1, MJ/kg, kg/s)
    kap, V : adiabatic index and volume (m^3)
    RT_n, k_n, nu : the ``RT(k)`` law
    tau_o, tau_f : the conversion lags (s)
    """

    def __init__(self, c, *, p0, k0, RT0, GT0, kap, V, RT_n, k_n, nu, tau_o, tau_f):
        self.c = c
        self.kap, self.V, self.RT_n, self.k_n, self.nu = kap, V, RT_n, k_n, nu
        self.tau_o, self.tau_f = tau_o, tau_f
        self.p = c.state("p", start=p0, unit="MPa", doc="GG pressure")
        self.k = c.algebraic("k", start=k0, unit="1", doc="GG mixture ratio of the gas formed (delayed flows)")
        self.RT = c.algebraic("RT", start=RT0, unit="MJ/kg", doc="GG gas work capacity R*T, eq (2)")
        self.GT = c.algebraic("GT", start=GT0, unit="kg/s", doc="GG outflow through the turbine, eq (3)")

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
        G_od = c.delay(G_o, self.tau_o, name="tau_o", doc="oxidizer converted in the GG: G_o(t - tau)")
        G_fd = c.delay(G_f, self.tau_f, name="tau_f", doc="fuel converted in the GG: G_f(t - tau')")
        c.alg(self.k * G_fd - G_od, name="mixture")
        c.alg(self.RT - self.RT_n * ((1 + self.k_n) / (1 + self.k)) ** self.nu, name="RT_of_k")
        c.alg(self.GT - G_T_expr, name="outflow")
        c.ode(self.p, self.kap * self.RT / self.V * (G_od + G_fd - self.GT))
        return G_od, G_fd


class Inflow:
    """One injected stream of a :class:`CombustionChamber`: its flow, the oxidizer fraction of it,
    its combustion lag and the name of that delay."""

    def __init__(self, G, ox_fraction, tau, name, doc=None):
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
    kap, V, p0 : adiabatic index, volume (m^3), start pressure (MPa)
    RT_n, k_n, eps : the ``RT_c(k)`` law
    A_t, gamma : throat area (m^2) and :func:`nozzle_gamma` of the products
    """

    def __init__(self, c, *, kap, V, p0, RT_n, k_n, eps, A_t, gamma, doc="chamber pressure"):
        super().__init__(c, kap=kap, V=V, p0=p0, doc=doc)
        self.RT_n, self.k_n, self.eps, self.A_t, self.gamma = RT_n, k_n, eps, A_t, gamma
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
        burnt = [self.c.delay(s.G, s.tau, name=s.name, doc=s.doc) for s in inflows]
        ox_b = 0
        for s, b in zip(inflows, burnt):
            ox_b = ox_b + b * s.ox_fraction
        total = burnt[0]
        for b in burnt[1:]:
            total = total + b
        self.k_c = ox_b / (total - ox_b)
        self.RT_c = self.RT_n * (self.k_c / self.k_n) ** self.eps
        self.G_noz = nozzle_flow(self.p, self.RT_c, A_t=self.A_t, gamma=self.gamma)
        super().connect(total, self.G_noz, self.RT_c)
        return burnt


# ---------------------------------------------------------------------------
# hydromechanical elements (controllers)
# ---------------------------------------------------------------------------

def ssqrt(x, eps):
    """Smooth signed square root ``x / (x^2 + eps^2)^(1/4)``: ``sign(x) sqrt|x|`` for ``|x| >> eps``,
    slope ``1/sqrt(eps)`` at 0, so that Jacobians exist at zero pressure drop.

    Parameters
    ----------
    x : float or expression
        The argument (a pressure drop for :func:`orifice_flow`).
    eps : float
        Smoothing scale, in the unit of ``x``.

    Returns
    -------
    float or expression
        The smoothed ``sign(x) sqrt|x|``.

    Examples
    --------
    >>> round(ssqrt(4.0, 1e-9), 9), ssqrt(0.0, 1e-3)
    (2.0, 0.0)
    """
    return x / (x ** 2 + eps ** 2) ** 0.25


def orifice_coefficient(mu, f, rho):
    """``k = μ f sqrt(2/ρ)`` of an orifice (m^3/s per Pa^(1/2)).

    Parameters
    ----------
    mu : float or symbol
        Discharge coefficient ``μ`` (dimensionless).
    f : float or symbol
        Orifice area (m^2).
    rho : float or symbol
        Liquid density (kg/m^3).

    Returns
    -------
    casadi expression
        The coefficient ``k`` (m^3/s per Pa^(1/2)).

    Examples
    --------
    >>> round(orifice_coefficient(0.7, 1e-6, 800.0) * 1e9, 6)
    35.0
    """
    return mu * f * ca.sqrt(2 / rho)


def orifice_flow(dp, *, k, eps):
    """Orifice volume flow (m^3/s): ``Q = k sqrt(Δp)`` with the smooth signed root :func:`ssqrt`.

    Parameters
    ----------
    dp : float or expression
        Pressure drop across the orifice (Pa); the flow takes its sign.
    k : float or expression
        Orifice coefficient (m^3/s per Pa^(1/2)), from :func:`orifice_coefficient`.
    eps : float
        Smoothing scale of :func:`ssqrt` (Pa).

    Returns
    -------
    float or expression
        The volume flow ``Q`` (m^3/s).

    Examples
    --------
    >>> k = orifice_coefficient(0.7, 1e-6, 800.0)
    >>> round(orifice_flow(2e5, k=k, eps=1.0) * 1e6, 6)   # cm^3/s
    15.652476
    """
    return k * ssqrt(dp, eps)


class Cavity:
    """A compressible cavity of a hydraulic device whose wall is a moving piston:
    ``(V0 ± F x)/E dp/dt = Q_in − Q_out ∓ F v`` (pressure in MPa).

    ``sign = +1``: the piston's motion (``x``, ``v`` positive) enlarges the
    cavity; ``−1``: it shrinks it. ``x_scale`` converts the caller's position
    unit to m (1e-3 for mm).
    """

    def __init__(self, c, name, *, p0, doc=None):
        self.c = c
        self.p = c.state(name, start=p0, unit="MPa", doc=doc)

    def connect(self, Q_net, *, E, V0, F, x, v, sign=+1, x_scale=1.0, inflation=1.0):
        """Write the cavity's balance for the net inflow and the piston's motion.

        ``dp/dt = 1e-6 E / (inflation (V0 + sign F x x_scale)) (Q_net − sign F v)`` (p in MPa).

        Parameters
        ----------
        Q_net : float or expression
            Net volume inflow ``Q_in − Q_out`` (m^3/s).
        E : float or symbol
            Bulk modulus of the liquid (Pa).
        V0 : float or symbol
            Cavity volume at ``x = 0`` (m^3).
        F : float or symbol
            Piston area (m^2).
        x : float or expression
            Piston position, in the caller's unit (converted by ``x_scale``).
        v : float or expression
            Piston velocity (m/s).
        sign : {+1, -1}, optional
            ``+1`` (default): positive motion enlarges the cavity; ``-1``: it shrinks it.
        x_scale : float, optional
            Metres per unit of ``x`` (default 1.0; 1e-3 for mm).
        inflation : float, optional
            Factor multiplying the cavity's volume (paper 2's artificial inflation of small factors;
            default 1.0, none).
        """
        self.c.ode(self.p, E / (inflation * (V0 + sign * F * x * x_scale)) * (Q_net - sign * F * v) * 1e-6)


class SpoolPiston:
    """A spool (or piston) of mass ``m`` on a spring, driven by a pressure difference:
    ``dx/dt = v / x_scale``, ``m dv/dt = F Δp − C x − b v`` (SI; Δp in MPa).

    Declares the states ``name`` (position, unit ``x_unit``) and ``v`` (m/s);
    ``stops`` (lo, hi) in the position unit become limits of the position
    (mechanical stops: paper 2's step organisation checks them right after
    each step).
    """

    def __init__(self, c, name="X", *, x0, x_unit="mm", x_scale=1e-3, stops=None, doc=None):
        self.c, self.x_scale = c, x_scale
        self.x = c.state(name, start=x0, unit=x_unit, doc=doc)
        self.v = c.state("v", start=0.0, unit="m/s", doc="spool velocity")
        if stops is not None:
            c.limit(self.x, *stops)

    def connect(self, dp, *, F, C_spring, mass, b=0.0, inflation=1.0):
        """Write the two ODEs ``dx/dt = v / x_scale`` and ``m dv/dt = F Δp − C x − b v``.

        Parameters
        ----------
        dp : float or expression
            Pressure difference across the piston (MPa).
        F : float or symbol
            Piston area (m^2).
        C_spring : float or symbol
            Spring stiffness (N/m).
        mass : float or symbol
            Mass of the spool (kg).
        b : float or symbol, optional
            Viscous damping coefficient (N s/m); default 0.
        inflation : float, optional
            Factor multiplying the mass (paper 2's artificial inflation of small factors; default 1.0, none).
        """
        xm = self.x * self.x_scale
        self.c.ode(self.x, self.v / self.x_scale)
        self.c.ode(self.v, (F * dp * 1e6 - C_spring * xm - b * self.v) / (inflation * mass))


class Spool:
    """A gas-turbine rotor in relative units: ``T n′ = torque excess``.

    The governor needs the speed and the rotor needs the governor's fuel
    flow, so the state is declared first and the ODE in :meth:`drive`.
    """

    def __init__(self, c, start, doc):
        self.c = c
        self.n = c.state("n", start=start, unit="1", doc=doc)

    def drive(self, torque_excess, T):
        """Write ``T n′ = torque_excess`` (relative torques); returns the speed.

        Parameters
        ----------
        torque_excess : float or expression
            Excess of the turbine torque over the load, in relative units.
        T : float or symbol
            Time constant of the rotor (s).

        Returns
        -------
        symbol
            The speed state ``n``.
        """
        self.c.ode(self.n, torque_excess / T)
        return self.n


class IsodromicGovernor:
    """Centrifugal speed sensor + pilot valve + servo piston with isodromic (PI) feedback::

        σ = k_n (n_dem² − n²)/2 − ζ        pilot-valve opening
        y′ = K_s σ                         servo piston (integrator), stops y_lim
        ζ′ = k_i K_s σ − ζ / T_i           isodrome (dashpot + spring) feedback

    The isodrome makes the governor isochronous (``n = n_dem`` in steady
    state, ``ζ = 0``). Declares ``y`` and ``zeta``; :attr:`sigma` is the
    opening expression.
    """

    def __init__(self, c, n, n_dem, *, K_s, k_n, k_i, T_i, y0, y_lim=(0.2, 1.1)):
        self.y = c.state("y", start=y0, unit="1", doc="metering-needle servo piston position (1 = max regime)")
        self.zeta = c.state("zeta", start=0.0, unit="1", doc="isodromic feedback (pilot-valve units)")
        self.sigma = k_n * (n_dem ** 2 - n ** 2) / 2 - self.zeta
        c.ode(self.y, K_s * self.sigma)
        c.ode(self.zeta, k_i * K_s * self.sigma - self.zeta / T_i)
        c.limit(self.y, *y_lim)
