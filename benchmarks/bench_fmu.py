"""Model-exchange FMU of a DAE: the numeric sparse Newton against the symbolic solve it replaced.

A ring of ``nz`` coupled nonlinear algebraic equations driven by two states
(the ring of ``tests/test_fmu.py``). The FMU's C holds CasADi's code of g and
of the Newton step (dg/dz)⁻¹ g by CasADi's sparse QR; the peer, measured in
the same run, is the Newton step with CasADi's symbolic ``ca.solve``
expanded in C (what ``lpre_sym.fmu`` generated first), whose code grows much
faster than the Jacobian's nonzeros (so it is built only up to nz = 60).

Printed for each nz: the bytes of the CasADi C (``sources/NAME_fx.c`` of the
FMU, and the peer's Newton function alone), the time to write the whole FMU
(CasADi, compile, zip) and the time to generate and compile the peer's
function with the same compiler and flags, their ratios, and the work array
of an FMU instance in doubles (``LPREFMU_SZ_W``) beside the nz² a dense
factorisation needs. Not a test: run it by hand,

    .venv/bin/python -m benchmarks fmu
"""
import re
import subprocess
import tempfile
import time
import zipfile
from pathlib import Path

import sys

import casadi as ca

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lpre_sym.core.compiler import c_compiler  # noqa: E402
from lpre_sym.export.fmu.numerics import _casadi_file  # noqa: E402
from lpre_sym import fmu
from tests.shared import ring_model  # noqa: E402  (the ring of tests/test_fmu.py)


def symbolic_newton(s, mid):
    """The Newton step with CasADi's symbolic solve, as lpre_sym.fmu generated it before."""
    J = ca.jacobian(s.g, s.z)
    dz = ca.solve(J, s.g)
    z_new = s.z - dz
    err = ca.mmax(ca.fabs(dz) - 1e-11 * (1 + ca.fabs(z_new)))
    return ca.Function(f"{mid}_fx_newton", [s.x, s.z, s.u, s.p], [z_new, err], ["x", "z", "u", "p"],
                       ["z_new", "err"])


def main():
    cc = c_compiler()
    print(f"{'nz':>4} {'FMU _fx.c':>10} {'peer':>10} {'size ratio':>10} {'FMU build':>10} {'peer build':>10} "
          f"{'time ratio':>10} {'work':>8} {'nz^2':>8}")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        for nz in (10, 30, 60, 300):
            m = ring_model(nz)
            t0 = time.perf_counter()
            p = fmu(m, d / f"ring{nz}.fmu", kind="me")
            t_fmu = time.perf_counter() - t0
            with zipfile.ZipFile(p) as z:
                size = z.getinfo(f"sources/ring{nz}_fx.c").file_size
                cfg = z.read("sources/lpre_fmu_config.h").decode()
            work = int(re.search(r"#define LPREFMU_SZ_W (\d+)", cfg).group(1))
            if nz > 60:
                print(f"{nz:>4} {size:>10} {'-':>10} {'-':>10} {t_fmu:>9.2f}s {'-':>10} {'-':>10} {work:>8} "
                      f"{nz * nz:>8}")
                continue
            t0 = time.perf_counter()
            text, _ = _casadi_file([symbolic_newton(m.system(), f"ring{nz}")], f"peer{nz}.c")
            (d / f"peer{nz}.c").write_text(text)
            subprocess.run(list(cc) + ["-std=c99", "-O2", "-fPIC", "-shared", str(d / f"peer{nz}.c"), "-o",
                                       str(d / f"peer{nz}.so"), "-lm"], check=True, capture_output=True)
            t_peer = time.perf_counter() - t0
            print(f"{nz:>4} {size:>10} {len(text):>10} {len(text) / size:>10.1f} {t_fmu:>9.2f}s {t_peer:>9.2f}s "
                  f"{t_peer / t_fmu:>10.1f} {work:>8} {nz * nz:>8}")


if __name__ == "__main__":
    main()
