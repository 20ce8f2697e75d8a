"""The bundled models' numbers before they were rewritten on lpre_sym.elements (regression baseline).

``python tests/data/model_baseline.py`` writes ``model_baseline.json`` beside this file from the models
as they are; it was run once on the commit named in the file, before the rewrite, and
``tests/test_elements.py`` compares today's models with it.
"""

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np

CASES = [
    ("lpre_engine", {}, "P1", 0.55),
    ("gte_turbofan", {"regime": "max"}, "n_dem", 1.02),
    ("gte_turbofan", {"regime": "idle"}, "n_dem", 0.72),
    ("selector", {"variant": "A", "inflation": 10.0}, "p_s", 2.1),
    ("selector", {"variant": "B"}, "p_s", 2.1),
    ("selector", {"variant": "C"}, "p_s", 2.1),
    ("selector", {"variant": "B", "with_engine": True, "regime": "idle"}, "n_dem", 0.72),
]
T_END, H, N_SAMPLES = 0.02, 1e-5, 11


def case_key(name, kwargs):
    return name + "".join(f",{k}={v}" for k, v in sorted(kwargs.items()))


def numbers(name, kwargs, u_name, u_step):
    import lpre_sym as ls
    from lpre_sym import simulate

    m = ls.load_model(name, **kwargs)
    mo = ls.approximate(m, "pade:2") if m.delays else m
    op = ls.steady_state(m)
    s = m.system()
    names = list(s.x_names) + list(s.z_names) + list(s.y_names)
    lin = ls.linearize(mo)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = simulate(mo, T_END, method="rk4", h=H, inputs={u_name: u_step}, start=op if m.delays else None,
                       warn=False)
    idx = np.linspace(0, len(res.t) - 1, N_SAMPLES).round().astype(int)
    out = {
        "names": names,
        "steady": {n: float(op[n]) for n in names},
        "A": lin.A.tolist(), "B": lin.B.tolist(), "C": lin.C.tolist(), "D": lin.D.tolist(),
        "lin_states": list(lin.states),
        "transient_t": res.t[idx].tolist(),
        "transient": {n: np.asarray(res[n])[idx].tolist() for n in names},
    }
    if m.delays:
        roots = ls.exact_spectrum(m, f_max=50.0, re_min=-500.0)
        out["exact_roots"] = [[float(r.real), float(r.imag)] for r in roots]
    return out


if __name__ == "__main__":
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    data = {"commit": commit, "cases": {case_key(n, kw): numbers(n, kw, u, v) for n, kw, u, v in CASES}}
    path = Path(__file__).with_suffix(".json")
    path.write_text(json.dumps(data, indent=1))
    print(f"wrote {path} from {commit}", file=sys.stderr)
