"""The model DSL: declare symbols and equations, validate, freeze.

A :class:`Model` collects parameters, states, algebraic variables, inputs,
delays, equations and outputs written as CasADi SX expressions. Nothing is
computed while a model is written; :meth:`Model.system` validates the whole
model (before any numerics) and freezes it into a
:class:`~lpre_sym.model.system.System`, the vector form every other layer
works on.

Reusable components are written once as functions of a :class:`Component`
(a namespaced view of a model, ``m.component("gg")``), so that a model with a
gas generator and a chamber has ``gg.p`` and ``cc.p``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import casadi as ca

from ..core.validate import _as_real, _shown, check_real
from ..errors import DelayError, ModelError, UnbalancedModelError, UndeclaredSymbolError, UnknownNameError, suggest
from .system import System, _check_structure

__all__ = ["Model", "Component", "Delay", "Description", "as_system"]

# fullmatch, not match with "$": "$" also matches before a final newline
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")


_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


#: Longest name accepted (a model's name becomes file names, which the OS limits to 255 bytes).
MAX_NAME = 200


def _bad_name(name) -> Optional[str]:
    """Why ``name`` is not a valid (dotted) variable name, or None."""
    if not isinstance(name, str):
        return f"it is of type {type(name).__name__}, not a string"
    if len(name) > MAX_NAME:
        return f"it has {len(name)} characters (at most {MAX_NAME})"
    if not _NAME.fullmatch(name):
        return "use letters, digits and '_', with dots only between component names"
    return None


def _check_model_name(name) -> str:
    """A model name names generated C code and files: an identifier CasADi accepts as a Function name."""
    shown = repr(name) if not isinstance(name, str) or len(name) <= 60 else repr(name[:40]) + "..."
    if not isinstance(name, str):
        raise ModelError(f"model name {shown} must be a string, got {type(name).__name__}")
    if len(name) > MAX_NAME:
        raise ModelError(f"model name {shown} has {len(name)} characters; use at most {MAX_NAME} "
                         "(it names generated files)")
    if not _IDENT.fullmatch(name) or not ca.Function.check_name(name):
        raise ModelError(f"model name {shown} must be an identifier (letters, digits, '_') that starts with a "
                         "letter and has no '__', since it names generated C code and CasADi Functions")
    return name


_KINDS = ("parameter", "state", "algebraic", "input", "delay", "output")


@dataclass
class _Var:
    kind: str
    name: str
    sym: Any
    value: float
    unit: Optional[str] = None
    doc: Optional[str] = None


@dataclass(frozen=True)
class Delay:
    """One delay link y(t) = expr(t − tau) of a model.

    Attributes
    ----------
    name : str
        The delay's name (its symbol's name).
    tau : float
        The delay in seconds, evaluated with the model's parameter values.
    expr : casadi.SX
        The delayed expression (of states, algebraic variables, inputs).
    symbol : casadi.SX
        The symbol that stands for ``expr(t - tau)`` in the equations.
    tau_expr : casadi.SX
        The delay as an expression of parameters (a constant for a number).
    """

    name: str
    tau: float
    expr: Any
    symbol: Any
    tau_expr: Any


def _as_sx(value, what: str):
    if isinstance(value, ca.SX):
        sx = value
    elif isinstance(value, (ca.MX, ca.DM)) and not isinstance(value, ca.DM):
        raise ModelError(f"{what}: MX expressions are not supported; write it with the model's SX symbols")
    else:
        try:
            sx = ca.SX(value)
        except Exception:  # noqa: BLE001 - turn anything into our error
            raise ModelError(f"{what}: expected a CasADi expression of the model's symbols or a number, "
                             f"got {_shown(value)}") from None
    if sx.numel() != 1:
        raise ModelError(f"{what}: expected a scalar expression, got shape {sx.shape}")
    return sx


def _short(name) -> str:
    return repr(name) if not isinstance(name, str) or len(name) <= 60 else repr(name[:40]) + "..."


def _finite(value, what: str) -> float:
    v = float(value) if isinstance(value, bool) else _as_real(value)  # a 0/1 flag is a number here
    if v is None:
        raise ModelError(f"{what}: expected a number, got {_shown(value)}")
    if not math.isfinite(v):
        raise ModelError(f"{what} is {v}; give a finite number")
    return v


class _Declarations:
    """The declaration methods shared by :class:`Model` and :class:`Component`."""

    def _full(self, name: str) -> str:  # pragma: no cover - overridden
        raise NotImplementedError

    def _model(self) -> "Model":  # pragma: no cover - overridden
        raise NotImplementedError

    def parameter(self, name: str, value: float, *, unit: Optional[str] = None, doc: Optional[str] = None):
        """Declare a parameter with a value (overridable later); returns its symbol.

        Examples
        --------
        >>> m = Model("demo")
        >>> k = m.parameter("k", 2.0, unit="1/s")
        """
        return self._model()._declare("parameter", self._full(name), value, unit, doc)

    def state(self, name: str, start: float = 0.0, *, unit: Optional[str] = None, doc: Optional[str] = None):
        """Declare a differential state with its start value; returns its symbol."""
        return self._model()._declare("state", self._full(name), start, unit, doc)

    def algebraic(self, name: str, start: float = 0.0, *, unit: Optional[str] = None, doc: Optional[str] = None):
        """Declare an algebraic variable (``start`` is the initial guess); returns its symbol."""
        return self._model()._declare("algebraic", self._full(name), start, unit, doc)

    def input(self, name: str, value: float = 0.0, *, unit: Optional[str] = None, doc: Optional[str] = None):
        """Declare an input with its steady value; returns its symbol."""
        return self._model()._declare("input", self._full(name), value, unit, doc)

    def delay(self, expr, tau, *, name: Optional[str] = None, doc: Optional[str] = None):
        """Declare ``expr(t - tau)``; returns the symbol that stands for it.

        Parameters
        ----------
        expr : casadi.SX
            Any expression of states, algebraic variables, inputs (and other
            delays' symbols).
        tau : float or casadi.SX
            The delay in seconds: a positive number, or an expression of
            parameters only.
        name : str, optional
            The delay's name (default ``delayN``).

        Examples
        --------
        >>> m = Model("demo")
        >>> x = m.state("x", start=1.0)
        >>> xd = m.delay(x, 0.5, name="d1")
        >>> m.ode(x, -xd)
        """
        m = self._model()
        if name is None:
            name = f"delay{len(m._delays) + 1}"
        return m._declare_delay(self._full(name), expr, tau, doc)

    def ode(self, x, rhs):
        """Set dx/dt = rhs for the state symbol ``x`` (exactly once per state)."""
        return self._model()._ode(x, rhs)

    def alg(self, residual, *, name: Optional[str] = None):
        """Add the algebraic equation 0 = residual (optionally named)."""
        m = self._model()
        if name is None:
            name = f"alg{len(m._algs) + 1}"
        return m._alg(self._full(name), residual)

    def output(self, name: str, expr, *, unit: Optional[str] = None, doc: Optional[str] = None):
        """Declare an output y = expr; returns the expression."""
        return self._model()._output(self._full(name), expr, unit, doc)

    def limit(self, var, lo: Optional[float] = None, hi: Optional[float] = None):
        """Clamp a state to [lo, hi] right after each integration step (a mechanical stop)."""
        return self._model()._limit(var, lo, hi)

    def component(self, name: str) -> "Component":
        """A namespaced view: names declared through it are prefixed ``name.``.

        Examples
        --------
        >>> m = Model("engine")
        >>> def chamber(c, V):
        ...     p = c.state("p", start=1.0)
        ...     c.ode(p, (1.0 - p) / V)
        ...     return p
        >>> gg_p = chamber(m.component("gg"), 0.1)
        >>> cc_p = chamber(m.component("cc"), 0.2)
        >>> m.states
        ['gg.p', 'cc.p']
        """
        return Component(self._model(), self._full(name))

    def __getitem__(self, name: str):
        """The symbol (or output expression) declared under ``name`` (relative to a component)."""
        return self._model()._lookup(self._full(name))


class Component(_Declarations):
    """A namespaced view of a :class:`Model` for reusable sub-models.

    Every name declared through a component is prefixed with its path and a
    dot; components nest (``m.component("ox").component("line")`` declares
    ``ox.line.*``). A component function takes a component and returns the
    symbols the rest of the model connects to.
    """

    def __init__(self, model: "Model", prefix: str):
        why = _bad_name(prefix)
        if why:
            raise ModelError(f"component name {_short(prefix)} is not a valid name: {why}")
        self._m = model
        self.prefix = prefix

    def _full(self, name: str) -> str:
        return f"{self.prefix}.{name}" if isinstance(name, str) else name

    def _model(self) -> "Model":
        return self._m

    def __repr__(self):
        return f"<Component {self.prefix!r} of model {self._m.name!r}>"


class Model(_Declarations):
    """A dynamic model written symbolically.

    Parameters
    ----------
    name : str
        The model's name (used for generated C code, reports, caches).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("lag")
    >>> T = m.parameter("T", 0.1)
    >>> x = m.state("x", start=1.0)
    >>> u = m.input("u", 0.0)
    >>> m.ode(x, (u - m.delay(x, 0.02, name="d")) / T)
    >>> y = m.output("y", 2 * x)
    >>> m.states, m.inputs, [d.name for d in m.delays]
    (['x'], ['u'], ['d'])
    """

    def __init__(self, name: str):
        self.name = _check_model_name(name)
        self._vars: Dict[str, _Var] = {}
        self._by_hash: Dict[int, str] = {}
        self._odes: Dict[str, Any] = {}
        self._algs: List[Tuple[str, Any]] = []
        self._outputs: Dict[str, Any] = {}
        self._output_meta: Dict[str, Tuple[Optional[str], Optional[str]]] = {}   # name -> (unit, doc)
        self._delays: List[dict] = []
        self._limits: Dict[str, Tuple[float, float]] = {}
        # approximant states -> their value at rest (a constant past) as an expression of the other variables
        self._rest: Dict[str, Any] = {}
        self._version = 0
        self._frozen: Optional[Tuple[int, "System"]] = None
        self.meta: Dict[str, Any] = {}

    # -- declaration internals --------------------------------------------
    def _full(self, name: str) -> str:
        return name

    def _model(self) -> "Model":
        return self

    def _touch(self):
        self._version += 1
        self._frozen = None

    def _check_name(self, kind: str, name: str):
        why = _bad_name(name)
        if why:
            raise ModelError(f"{kind} name {_short(name)} is not a valid name: {why}")
        if name in self._vars or name in self._outputs:
            other = self._vars[name].kind if name in self._vars else "output"
            raise ModelError(f"duplicate name {name!r}: already declared as a {other} in model "
                             f"{self.name!r}; choose another name or use a component")
        if any(n == name for n, _ in self._algs):
            raise ModelError(f"duplicate name {name!r}: already names an algebraic equation")

    def _declare(self, kind, name, value, unit, doc):
        self._check_name(kind, name)
        label = {"state": "start value", "algebraic": "start value (initial guess)",
                 "parameter": "value", "input": "value"}[kind]
        v = _finite(value, f"{kind} {name!r}: {label}")
        sym = ca.SX.sym(name)
        self._vars[name] = _Var(kind, name, sym, v, unit, doc)
        self._by_hash[sym.element_hash()] = name
        self._touch()
        return sym

    def _symbols_of(self, expr, what: str, allowed: Sequence[str], error=ModelError) -> List[str]:
        """Names of the symbols of ``expr``; each must be declared here and of an allowed kind."""
        names = []
        for s in ca.symvar(expr):
            name = self._by_hash.get(s.element_hash())
            if name is None:
                raise UndeclaredSymbolError(
                    f"{what} uses the symbol {s.name()!r}, which model {self.name!r} did not declare "
                    "(a symbol from another model, or a plain casadi.SX.sym); declare it with "
                    "parameter/state/algebraic/input/delay")
            kind = self._vars[name].kind
            if kind not in allowed:
                raise error(f"{what} may not depend on the {kind} {name!r} "
                                 f"(allowed: {', '.join(allowed)})")
            names.append(name)
        return names

    def _declare_delay(self, name, expr, tau, doc):
        self._check_name("delay", name)
        expr = _as_sx(expr, f"delay {name!r}: delayed expression")
        self._symbols_of(expr, f"delay {name!r}: delayed expression",
                         ("state", "algebraic", "input", "parameter", "delay"))
        if isinstance(tau, (ca.SX, ca.MX)):
            tau_sx = _as_sx(tau, f"delay {name!r}: tau")
            self._symbols_of(tau_sx, f"delay {name!r}: tau", ("parameter",), DelayError)
            if not tau_sx.is_constant():
                tau_value = self._eval_params(tau_sx)
            else:
                tau_value = float(ca.DM(tau_sx))
        else:
            try:
                tau_value = float(tau)
            except (TypeError, ValueError):
                raise DelayError(f"delay {name!r}: tau must be a number or an expression of parameters, "
                                 f"got {tau!r}") from None
            tau_sx = ca.SX(tau_value)
        self._check_tau(name, tau_value)
        sym = ca.SX.sym(name)
        self._vars[name] = _Var("delay", name, sym, float("nan"), None, doc)
        self._by_hash[sym.element_hash()] = name
        self._delays.append(dict(name=name, sym=sym, expr=expr, tau=tau_sx))
        self._touch()
        return sym

    @staticmethod
    def _check_tau(name, tau_value):
        if not math.isfinite(tau_value):
            raise DelayError(f"delay {name!r}: tau is {tau_value}; give a positive finite delay in seconds")
        if tau_value <= 0:
            raise DelayError(f"delay {name!r}: tau = {tau_value} s must be positive "
                             "(for no delay, use the expression itself)")

    def _eval_params(self, expr) -> float:
        syms = [v.sym for v in self._vars.values() if v.kind == "parameter"]
        vals = [v.value for v in self._vars.values() if v.kind == "parameter"]
        if not syms:
            return float(ca.DM(ca.evalf(expr)))
        fn = ca.Function("tau", [ca.vertcat(*syms)], [expr])
        return float(fn(vals))

    def _var_of(self, x, kinds, what):
        if isinstance(x, str):
            name = x
            if name not in self._vars:
                raise ModelError(f"{what}: {name!r} is not declared in model {self.name!r}"
                                 + _suggest(name, self._vars))
        else:
            xs = _as_sx(x, what)
            if not xs.is_symbolic():
                raise ModelError(f"{what}: expected a declared symbol, got the expression {xs}")
            name = self._by_hash.get(xs.element_hash())
            if name is None:
                raise UndeclaredSymbolError(f"{what}: the symbol {xs.name()!r} was not declared in "
                                            f"model {self.name!r}")
        kind = self._vars[name].kind
        if kind not in kinds:
            raise ModelError(f"{what}: {name!r} is a {kind}, expected a {' or '.join(kinds)}")
        return name

    def _ode(self, x, rhs):
        name = self._var_of(x, ("state",), "ode")
        if name in self._odes:
            raise ModelError(f"state {name!r} has two ODEs; give each state exactly one m.ode(...)")
        rhs = _as_sx(rhs, f"ODE of state {name!r}")
        self._symbols_of(rhs, f"ODE of state {name!r}", ("state", "algebraic", "input", "parameter", "delay"))
        self._odes[name] = rhs
        self._touch()

    def _alg(self, name, residual):
        why = _bad_name(name)
        if why:
            raise ModelError(f"algebraic equation name {_short(name)} is not a valid name: {why}")
        if name in self._vars or name in self._outputs or any(n == name for n, _ in self._algs):
            raise ModelError(f"duplicate name {name!r} for an algebraic equation; choose another name")
        residual = _as_sx(residual, f"algebraic equation {name!r}")
        self._symbols_of(residual, f"algebraic equation {name!r}",
                         ("state", "algebraic", "input", "parameter", "delay"))
        self._algs.append((name, residual))
        self._touch()

    def _output(self, name, expr, unit, doc):
        self._check_name("output", name)
        expr = _as_sx(expr, f"output {name!r}")
        self._symbols_of(expr, f"output {name!r}", ("state", "algebraic", "input", "parameter", "delay"))
        self._outputs[name] = expr
        self._output_meta[name] = (unit, doc)
        self._touch()
        return expr

    def _limit(self, var, lo, hi):
        name = self._var_of(var, ("state",), "limit")
        lo_v = -math.inf if lo is None else check_real(lo, "lo", f"limit on state {name!r}", finite=False,
                                                       error=ModelError)
        hi_v = math.inf if hi is None else check_real(hi, "hi", f"limit on state {name!r}", finite=False,
                                                      error=ModelError)
        if math.isnan(lo_v) or math.isnan(hi_v) or lo_v > hi_v:
            raise ModelError(f"limit on state {name!r}: need lo <= hi, got lo={lo}, hi={hi}")
        start = self._vars[name].value
        if not lo_v <= start <= hi_v:
            raise ModelError(f"limit on state {name!r}: its start value {start} lies outside [{lo_v}, {hi_v}]")
        self._limits[name] = (lo_v, hi_v)
        self._touch()

    def _lookup(self, name):
        if name in self._vars:
            return self._vars[name].sym
        if name in self._outputs:
            return self._outputs[name]
        raise UnknownNameError(f"{name!r} is not declared in model {self.name!r}" + _suggest(name, self._vars))

    # -- views ----------------------------------------------------------------
    def _names(self, kind):
        return [n for n, v in self._vars.items() if v.kind == kind]

    @property
    def states(self) -> List[str]:
        """State names in declaration order."""
        return self._names("state")

    @property
    def algebraics(self) -> List[str]:
        """Algebraic variable names in declaration order."""
        return self._names("algebraic")

    @property
    def inputs(self) -> List[str]:
        """Input names in declaration order."""
        return self._names("input")

    @property
    def outputs(self) -> List[str]:
        """Output names in declaration order."""
        return list(self._outputs)

    @property
    def parameters(self) -> Dict[str, float]:
        """Parameter values by name (a copy)."""
        return {n: v.value for n, v in self._vars.items() if v.kind == "parameter"}

    @property
    def start(self) -> Dict[str, float]:
        """Start values of states and algebraic variables, and input values, by name."""
        return {n: v.value for n, v in self._vars.items() if v.kind in ("state", "algebraic", "input")}

    @property
    def limits(self) -> Dict[str, Tuple[float, float]]:
        """Physical limits (lo, hi) by state name."""
        return dict(self._limits)

    @property
    def equations(self) -> List[str]:
        """Algebraic equation names in declaration order."""
        return [n for n, _ in self._algs]

    @property
    def delays(self) -> List[Delay]:
        """The delays in declaration order, each with ``.name``, ``.tau`` (s), ``.expr``."""
        out = []
        for d in self._delays:
            tau = float(ca.DM(d["tau"])) if d["tau"].is_constant() else self._eval_params(d["tau"])
            out.append(Delay(d["name"], tau, d["expr"], d["sym"], d["tau"]))
        return out

    def info(self, name: str) -> dict:
        """Kind, value/start, unit and doc of a declared name.

        Parameters
        ----------
        name : str
            A declared variable (parameter, state, algebraic, input, delay) or output, by its full name
            (``"comp.x"`` inside a component).

        Returns
        -------
        dict
            ``kind``, ``name``, ``value`` (``None`` for an output), ``unit`` and ``doc``.

        Raises
        ------
        UnknownNameError
            If ``name`` is not declared in the model.
        """
        if name in self._vars:
            v = self._vars[name]
            return dict(kind=v.kind, name=name, value=v.value, unit=v.unit, doc=v.doc)
        if name in self._outputs:
            unit, doc = self._output_meta.get(name, (None, None))
            return dict(kind="output", name=name, value=None, unit=unit, doc=doc)
        raise UnknownNameError(f"{name!r} is not declared in model {self.name!r}" + _suggest(name, self._vars))

    def __contains__(self, name):
        return name in self._vars or name in self._outputs

    def __repr__(self):
        return (f"<Model {self.name!r}: {len(self.states)} states, {len(self.algebraics)} algebraic, "
                f"{len(self.inputs)} inputs, {len(self.parameters)} parameters, {len(self._delays)} delays, "
                f"{len(self._outputs)} outputs>")

    # -- copies -----------------------------------------------------------------
    def copy(self, name: Optional[str] = None) -> "Model":
        """An independent copy sharing the (immutable) symbols and expressions.

        Parameters
        ----------
        name : str, optional
            Name of the copy (an identifier, as for :class:`Model`); default: this model's name.
        """
        m = Model.__new__(Model)
        m.name = self.name if name is None else name
        m._vars = {n: _Var(v.kind, v.name, v.sym, v.value, v.unit, v.doc) for n, v in self._vars.items()}
        m._by_hash = dict(self._by_hash)
        m._odes = dict(self._odes)
        m._algs = list(self._algs)
        m._outputs = dict(self._outputs)
        m._output_meta = dict(self._output_meta)
        m._delays = [dict(d) for d in self._delays]
        m._limits = dict(self._limits)
        m._rest = dict(self._rest)
        m._version = 0
        m._frozen = None
        m.meta = dict(self.meta)
        if name is not None:
            _check_model_name(name)
        return m

    def with_parameters(self, **values) -> "Model":
        """A copy with some parameter values changed.

        Parameters
        ----------
        **values
            New values by name, numbers; set on the copy with :meth:`set_values` (which also
            accepts start and input values).

        Examples
        --------
        >>> m = Model("m"); k = m.parameter("k", 1.0)
        >>> m.with_parameters(k=3.0).parameters
        {'k': 3.0}
        """
        m = self.copy()
        m.set_values(**values)
        return m

    def with_start(self, **values) -> "Model":
        """A copy with some start values (states, algebraic guesses) or input values changed.

        Parameters
        ----------
        **values
            New values by name, numbers; set on the copy with :meth:`set_values`.
        """
        m = self.copy()
        m.set_values(**values)
        return m

    def set_values(self, **values) -> "Model":
        """Change parameter values, start values or input values in place; returns the model.

        Parameters
        ----------
        **values
            New finite values by the name of a parameter, state, algebraic variable or input (not a
            delay); delays depending on changed parameters are checked again.

        Raises
        ------
        ModelError
            For a name that is not such a variable, or a value that is not a finite number.
        """
        for name, value in values.items():
            if name not in self._vars or self._vars[name].kind == "delay":
                raise ModelError(f"{name!r} is not a parameter, state, algebraic variable or input of model "
                                 f"{self.name!r}" + _suggest(name, [n for n, v in self._vars.items()
                                                                    if v.kind != "delay"]))
            v = self._vars[name]
            v.value = _finite(value, f"{v.kind} {name!r}")
            self._rest.pop(name, None)   # a start value the user wrote is used as written
        self._touch()
        for d in self.delays:  # re-check delays that depend on parameters
            self._check_tau(d.name, d.tau)
        return self

    # -- validation and freezing -----------------------------------------------
    def check(self) -> "Model":
        """Validate the whole model; raise a :class:`ModelError` naming what is wrong.

        Checks: every state has exactly one ODE; as many algebraic equations as
        algebraic variables; the algebraic block ∂g/∂z is structurally
        nonsingular (index 1), by a maximum matching on its sparsity; every
        delay is positive and finite.
        """
        self.system()
        return self

    def system(self) -> "System":
        """Validate and freeze into a :class:`System` (cached until the model changes)."""
        if self._frozen is not None and self._frozen[0] == self._version:
            return self._frozen[1]
        missing = [n for n in self.states if n not in self._odes]
        if missing:
            raise UnbalancedModelError(
                f"model {self.name!r}: state{'s' if len(missing) > 1 else ''} "
                f"{', '.join(repr(n) for n in missing)} ha{'ve' if len(missing) > 1 else 's'} no ODE; "
                "add m.ode(state, rhs) for each")
        nz, ng = len(self.algebraics), len(self._algs)
        if nz != ng:
            raise UnbalancedModelError(
                f"model {self.name!r} must have the same number of algebraic equations (you have {ng}: "
                f"{', '.join(n for n, _ in self._algs) or 'none'}) and algebraic variables (you have {nz}: "
                f"{', '.join(self.algebraics) or 'none'})")
        for d in self.delays:
            self._check_tau(d.name, d.tau)
        sys_ = System._build(self)
        _check_structure(sys_)
        self._frozen = (self._version, sys_)
        return sys_

    def describe(self) -> "Description":
        """A readable listing: every variable with its value, unit and description, and the equations.

        Returns
        -------
        Description
            A ``str`` (print it) that also renders as a table in notebooks.

        Examples
        --------
        >>> m = Model("lag")
        >>> T = m.parameter("T", 0.1, unit="s", doc="time constant")
        >>> x = m.state("x", start=1.0, unit="m")
        >>> u = m.input("u", 0.0, unit="m")
        >>> m.ode(x, (u - m.delay(x, 0.02, name="d")) / T)
        >>> _ = m.output("y", 2 * x, unit="m")
        >>> print(m.describe())
        model lag: 1 state, 0 algebraic, 1 input, 1 parameter, 1 delay, 1 output
        parameters
          T = 0.1  [s]  time constant
        states (start values)
          x = 1  [m]
        inputs (held values)
          u = 0  [m]
        delays
          d = x(t - 0.02 s)
        equations
          d(x)/dt = ((u-d)/T)
        outputs
          y = (2.*x)  [m]
        """
        def n(count, word):
            return f"{count} {word}{'' if count == 1 else 's'}"

        lines = [f"model {self.name}: {n(len(self.states), 'state')}, {len(self.algebraics)} algebraic, "
                 f"{n(len(self.inputs), 'input')}, {n(len(self.parameters), 'parameter')}, "
                 f"{n(len(self._delays), 'delay')}, {n(len(self._outputs), 'output')}"]
        rows = []

        def section(title, items):
            if items:
                lines.append(title)
                width = max(len(i[0]) for i in items)
                for name, val, unit, doc in items:
                    tail = (f"  [{unit}]" if unit else "") + (f"  {doc}" if doc else "")
                    lines.append(f"  {name:<{width}} = {val}{tail}")
                    rows.append((title.split(" ")[0], name, val, unit or "", doc or ""))

        V = self._vars
        for kind, title in (("parameter", "parameters"), ("state", "states (start values)"),
                            ("algebraic", "algebraic variables (start guesses)"), ("input", "inputs (held values)")):
            section(title, [(k, f"{v.value:g}", v.unit, v.doc) for k, v in V.items() if v.kind == kind])
        section("delays", [(d.name, f"{d.expr}(t - {d.tau:g} s)" if d.tau_expr.is_constant()
                            else f"{d.expr}(t - {d.tau:g} s), delay = {d.tau_expr}", None, V[d.name].doc)
                           for d in self.delays])
        eqs = [f"d({k})/dt = {r}" for k, r in self._odes.items()]
        eqs += [f"0 = {r}   ({k})" for k, r in self._algs]
        if eqs:
            lines.append("equations")
            lines.extend(f"  {e}" for e in eqs)
        meta = self._output_meta
        section("outputs", [(k, str(e), *meta.get(k, (None, None))) for k, e in self._outputs.items()])
        if self._limits:
            lines.append("limits")
            lines.extend(f"  {k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in self._limits.items())
        return Description("\n".join(lines), rows=rows, equations=eqs)


class Description(str):
    """The text of :meth:`Model.describe`; prints as itself and renders as tables in notebooks."""

    rows: List[Tuple[str, str, str, str, str]]
    equations: List[str]

    def __new__(cls, text, *, rows=(), equations=()):
        obj = super().__new__(cls, text)
        obj.rows = list(rows)
        obj.equations = list(equations)
        return obj

    def __repr__(self):
        return str(self)

    def _repr_html_(self) -> str:
        import html

        head = html.escape(self.splitlines()[0]) if self else ""
        body = "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(n)}</td><td>{html.escape(v)}</td>"
                       f"<td>{html.escape(u)}</td><td>{html.escape(d)}</td></tr>" for k, n, v, u, d in self.rows)
        eqs = "".join(f"<li><code>{html.escape(e)}</code></li>" for e in self.equations)
        return (f"<div><b>{head}</b><table><thead><tr><th>kind</th><th>name</th><th>value</th><th>unit</th>"
                f"<th>description</th></tr></thead><tbody>{body}</tbody></table>"
                f"<p>equations</p><ul>{eqs}</ul></div>")


_suggest = suggest  # the old private name, still imported by models and modules


def as_system(model, who: str) -> System:
    """The frozen :class:`System` of a Model (validated) or a System; else a :class:`ModelError` naming ``who``.

    Examples
    --------
    >>> as_system(None, "steady_state")
    Traceback (most recent call last):
    ...
    lpre_sym.errors.ModelError: steady_state: `model` must be an lpre_sym Model, got NoneType None
    """
    if isinstance(model, Model):
        return model.system()
    if isinstance(model, System):
        return model
    raise ModelError(f"{who}: `model` must be an lpre_sym Model, got {type(model).__name__} {_shown(model)}")

