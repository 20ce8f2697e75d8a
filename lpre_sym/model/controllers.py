"""The hydromechanical elements of engine controllers: orifices, cavities with a moving wall, spools, governors.

Part of the element library (:mod:`lpre_sym.model.elements` re-exports every
name; use them as ``lpre_sym.elements.Cavity`` …). They use the units of the
selector model: pressure MPa (the orifice relations in Pa), volume flow
m^3/s, position in the unit the caller chooses through ``x_scale`` (m per
unit, e.g. 1e-3 for mm), and the relative units of the gas-turbine rotors.
Their parameters and ports are checked as those of every element (see
:mod:`lpre_sym.model.elements`): from A. V. Nei, "Features of modelling
gas-turbine-engine controllers on digital computers" (CIAM, 2022).

Examples
--------
>>> k = orifice_coefficient(0.7, 1e-6, 800.0)
>>> round(orifice_flow(2e5, k=k, eps=1.0) * 1e6, 6)   # cm^3/s
15.652476
"""

from __future__ import annotations

import casadi as ca

from .units import Element, check_length_scale, check_number

__all__ = ["ssqrt", "orifice_coefficient", "orifice_flow", "Cavity", "SpoolPiston", "Spool", "IsodromicGovernor"]


def ssqrt(x, eps):
    """Smooth signed square root ``x / (x^2 + eps^2)^(1/4)``: ``sign(x) sqrt|x|`` for ``|x| >> eps``,
    slope ``1/sqrt(eps)`` at 0, so that Jacobians exist at zero pressure drop.

    Parameters
    ----------
    x : float or expression
        The argument (a pressure drop for :func:`orifice_flow`).
    eps : float
        Smoothing scale, in the unit of ``x``, > 0.

    Returns
    -------
    float or expression
        The smoothed ``sign(x) sqrt|x|``.

    Examples
    --------
    >>> round(ssqrt(4.0, 1e-9), 9), ssqrt(0.0, 1e-3)
    (2.0, 0.0)
    """
    check_number(eps, "eps", "ssqrt")
    return x / (x ** 2 + eps ** 2) ** 0.25


def orifice_coefficient(mu, f, rho):
    """``k = μ f sqrt(2/ρ)`` of an orifice (m^3/s per Pa^(1/2)).

    Parameters
    ----------
    mu : float or symbol
        Discharge coefficient ``μ`` (dimensionless), in (0, 1].
    f : float or symbol
        Orifice area (m^2), >= 0 (0: closed).
    rho : float or symbol
        Liquid density (kg/m^3), > 0.

    Returns
    -------
    casadi expression
        The coefficient ``k`` (m^3/s per Pa^(1/2)).

    Examples
    --------
    >>> round(orifice_coefficient(0.7, 1e-6, 800.0) * 1e9, 6)
    35.0
    """
    check_number(mu, "mu", "orifice_coefficient", rule="efficiency")
    check_number(f, "f", "orifice_coefficient", unit="m^2", rule="nonneg")
    check_number(rho, "rho", "orifice_coefficient", unit="kg/m^3")
    return mu * f * ca.sqrt(2 / rho)


def orifice_flow(dp, *, k, eps):
    """Orifice volume flow (m^3/s): ``Q = k sqrt(Δp)`` with the smooth signed root :func:`ssqrt`.

    Parameters
    ----------
    dp : float or expression
        Pressure drop across the orifice (Pa); the flow takes its sign.
    k : float or expression
        Orifice coefficient (m^3/s per Pa^(1/2)), from :func:`orifice_coefficient`, >= 0.
    eps : float
        Smoothing scale of :func:`ssqrt` (Pa), > 0.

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
    check_number(k, "k", "orifice_flow", unit="m^3/s/Pa^0.5", rule="nonneg")
    return k * ssqrt(dp, eps)


class Cavity(Element):
    """A compressible cavity of a hydraulic device whose wall is a moving piston:
    ``(V0 ± F x)/E dp/dt = Q_in − Q_out ∓ F v`` (pressure in MPa).

    ``sign = +1``: the piston's motion (``x``, ``v`` positive) enlarges the
    cavity; ``−1``: it shrinks it. ``x_scale`` converts the caller's position
    unit to m (1e-3 for mm).

    Parameters
    ----------
    c : Model or Component
    name : str
        Name of the pressure state.
    p0 : float
        Start pressure (MPa).
    doc : str, optional
        Description of the pressure state.
    convert : bool, optional
        Convert declared symbols of other units instead of refusing them (default False).
    """

    def __init__(self, c, name, *, p0, doc=None, convert=False):
        self._place(c, convert, name if isinstance(name, str) else None)
        self.p = c.state(name, start=self._par(p0, "p0", "MPa", "finite"), unit="MPa", doc=doc)

    def connect(self, Q_net, *, E, V0, F, x, v, sign=+1, x_scale=1.0, inflation=1.0):
        """Write the cavity's balance for the net inflow and the piston's motion.

        ``dp/dt = 1e-6 E / (inflation (V0 + sign F x x_scale)) (Q_net − sign F v)`` (p in MPa).

        Parameters
        ----------
        Q_net : float or expression
            Net volume inflow ``Q_in − Q_out`` (m^3/s).
        E : float or symbol
            Bulk modulus of the liquid (Pa), > 0.
        V0 : float or symbol
            Cavity volume at ``x = 0`` (m^3), > 0.
        F : float or symbol
            Piston area (m^2), >= 0.
        x : float or expression
            Piston position, in the caller's unit (converted by ``x_scale``; a declared unit of ``x``
            must be ``x_scale`` metres).
        v : float or expression
            Piston velocity (m/s).
        sign : {+1, -1}, optional
            ``+1`` (default): positive motion enlarges the cavity; ``-1``: it shrinks it.
        x_scale : float, optional
            Metres per unit of ``x`` (default 1.0; 1e-3 for mm), > 0.
        inflation : float, optional
            Factor multiplying the cavity's volume (paper 2's artificial inflation of small factors;
            default 1.0, none), > 0.
        """
        Q_net, v = self._port(Q_net, "Q_net", "m^3/s"), self._port(v, "v", "m/s")
        E, V0, F = self._par(E, "E", "Pa"), self._par(V0, "V0", "m^3"), self._par(F, "F", "m^2", "nonneg")
        sign, inflation = self._par(sign, "sign", "1", "sign"), self._par(inflation, "inflation", "1")
        x_scale = check_number(x_scale, "x_scale", self._where, unit="m per unit of x")
        check_length_scale(self.c, x, x_scale, f"{self._where}: port x")
        self.c.ode(self.p, E / (inflation * (V0 + sign * F * x * x_scale)) * (Q_net - sign * F * v) * 1e-6)


class SpoolPiston(Element):
    """A spool (or piston) of mass ``m`` on a spring, driven by a pressure difference:
    ``dx/dt = v / x_scale``, ``m dv/dt = F Δp − C x − b v`` (SI; Δp in MPa).

    Declares the states ``name`` (position, unit ``x_unit``) and ``v`` (m/s);
    ``stops`` (lo, hi) in the position unit become limits of the position
    (mechanical stops: paper 2's step organisation checks them right after
    each step).

    Parameters
    ----------
    c : Model or Component
    name : str
        Name of the position state (default ``"X"``).
    x0 : float
        Start position (``x_unit``).
    x_unit : str
        Unit of the position (default ``"mm"``); with pint it must be ``x_scale`` metres.
    x_scale : float
        Metres per unit of the position (default 1e-3), > 0.
    stops : (float, float), optional
        Mechanical stops (lo, hi) of the position.
    doc : str, optional
        Description of the position state.
    convert : bool, optional
        Convert declared symbols of other units instead of refusing them (default False).
    """

    def __init__(self, c, name="X", *, x0, x_unit="mm", x_scale=1e-3, stops=None, doc=None, convert=False):
        self._place(c, convert, name if isinstance(name, str) else None)
        self.x_scale = check_number(x_scale, "x_scale", self._where, unit="m per unit of x")
        check_length_scale(None, x_unit, self.x_scale, f"{self._where}: `x_unit`")
        self.x = c.state(name, start=self._par(x0, "x0", str(x_unit), "finite"), unit=x_unit, doc=doc)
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
            Piston area (m^2), >= 0.
        C_spring : float or symbol
            Spring stiffness (N/m), >= 0.
        mass : float or symbol
            Mass of the spool (kg), > 0.
        b : float or symbol, optional
            Viscous damping coefficient (N s/m), >= 0; default 0.
        inflation : float, optional
            Factor multiplying the mass (paper 2's artificial inflation of small factors; default 1.0, none), > 0.
        """
        dp, F = self._port(dp, "dp", "MPa"), self._par(F, "F", "m^2", "nonneg")
        C_spring, mass = self._par(C_spring, "C_spring", "N/m", "nonneg"), self._par(mass, "mass", "kg")
        b, inflation = self._par(b, "b", "N s/m", "nonneg"), self._par(inflation, "inflation", "1")
        xm = self.x * self.x_scale
        self.c.ode(self.x, self.v / self.x_scale)
        self.c.ode(self.v, (F * dp * 1e6 - C_spring * xm - b * self.v) / (inflation * mass))


class Spool(Element):
    """A gas-turbine rotor in relative units: ``T n′ = torque excess``.

    The governor needs the speed and the rotor needs the governor's fuel
    flow, so the state is declared first and the ODE in :meth:`drive`.

    Parameters
    ----------
    c : Model or Component
    start : float
        Start speed (relative, 1).
    doc : str
        Description of the speed state ``n``.
    convert : bool, optional
        Convert declared symbols of other units instead of refusing them (default False).
    """

    def __init__(self, c, start, doc, convert=False):
        self._place(c, convert)
        self.n = c.state("n", start=self._par(start, "start", "1", "finite"), unit="1", doc=doc)

    def drive(self, torque_excess, T):
        """Write ``T n′ = torque_excess`` (relative torques); returns the speed.

        Parameters
        ----------
        torque_excess : float or expression
            Excess of the turbine torque over the load, in relative units.
        T : float or symbol
            Time constant of the rotor (s), > 0.

        Returns
        -------
        symbol
            The speed state ``n``.
        """
        self.c.ode(self.n, self._port(torque_excess, "torque_excess", "1") / self._par(T, "T", "s"))
        return self.n


class IsodromicGovernor(Element):
    """Centrifugal speed sensor + pilot valve + servo piston with isodromic (PI) feedback::

        σ = k_n (n_dem² − n²)/2 − ζ        pilot-valve opening
        y′ = K_s σ                         servo piston (integrator), stops y_lim
        ζ′ = k_i K_s σ − ζ / T_i           isodrome (dashpot + spring) feedback

    The isodrome makes the governor isochronous (``n = n_dem`` in steady
    state, ``ζ = 0``). Declares ``y`` and ``zeta``; :attr:`sigma` is the
    opening expression.

    Parameters
    ----------
    c : Model or Component
    n, n_dem : float or expression
        The speed and the demanded speed (relative, 1).
    K_s : float or symbol
        Servo piston velocity per unit opening (1/s), > 0.
    k_n : float or symbol
        Sensor gain (1), > 0.
    k_i : float or symbol
        Isodrome feedback gain (1), >= 0.
    T_i : float or symbol
        Isodrome time constant (s), > 0.
    y0 : float
        Start position of the servo piston (1).
    y_lim : (float, float)
        Its stops.
    convert : bool, optional
        Convert declared symbols of other units instead of refusing them (default False).
    """

    def __init__(self, c, n, n_dem, *, K_s, k_n, k_i, T_i, y0, y_lim=(0.2, 1.1), convert=False):
        self._place(c, convert)
        n, n_dem = self._port(n, "n", "1"), self._port(n_dem, "n_dem", "1")
        K_s, k_n = self._par(K_s, "K_s", "1/s"), self._par(k_n, "k_n", "1")
        k_i, T_i = self._par(k_i, "k_i", "1", "nonneg"), self._par(T_i, "T_i", "s")
        y0 = self._par(y0, "y0", "1", "finite")
        self.y = c.state("y", start=y0, unit="1", doc="metering-needle servo piston position (1 = max regime)")
        self.zeta = c.state("zeta", start=0.0, unit="1", doc="isodromic feedback (pilot-valve units)")
        self.sigma = k_n * (n_dem ** 2 - n ** 2) / 2 - self.zeta
        c.ode(self.y, K_s * self.sigma)
        c.ode(self.zeta, k_i * K_s * self.sigma - self.zeta / T_i)
        c.limit(self.y, *y_lim)
