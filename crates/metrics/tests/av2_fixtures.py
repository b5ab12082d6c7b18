"""Prints the Rust fixtures of av2_fixtures.rs (a test peer, never a project dependency).

Run: python av2_fixtures.py > cases.txt in a venv with `pip install --no-deps av2 numpy universal-pathlib`.
"""
import sys, types, importlib.util
import numpy as np
# av2's metrics module imports only type aliases from av2.utils.typing; stub it to avoid its filesystem deps.
typing_stub = types.ModuleType("av2.utils.typing")
typing_stub.NDArrayBool = typing_stub.NDArrayFloat = np.ndarray
sys.modules["av2.utils.typing"] = typing_stub
import os
av2_dir = os.path.dirname(importlib.util.find_spec("av2").origin)  # locates the package without importing it
spec = importlib.util.spec_from_file_location(
    "av2_metrics", os.path.join(av2_dir, "datasets", "motion_forecasting", "eval", "metrics.py"))
m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)
rng = np.random.default_rng(20261213)
for case in range(4):
    K, N = 3, 6
    gt = np.cumsum(rng.uniform(0.2, 1.5, size=(N, 2)), axis=0)
    fc = gt[None] + rng.normal(0.0, [0.5, 1.2, 4.0, 6.0][case], size=(K, N, 2))
    p = rng.dirichlet(np.ones(K))
    ade = m.compute_ade(fc, gt); fde = m.compute_fde(fc, gt)
    best = int(np.argmin(fde))
    missed = bool(m.compute_is_missed_prediction(fc, gt)[best])
    brier = m.compute_brier_fde(fc, gt, p)[best]
    fmt = lambda a: "[" + ", ".join(repr(float(x)) for x in a) + "]"
    print(f"    Case {{")
    print(f"        truth: &[{', '.join(fmt(r) for r in gt)}],")
    print(f"        modes: &[")
    for k in range(K):
        print(f"            &[{', '.join(fmt(r) for r in fc[k])}],")
    print(f"        ],")
    print(f"        probabilities: &{fmt(p)},")
    print(f"        ade: &{fmt(ade)},")
    print(f"        fde: &{fmt(fde)},")
    print(f"        best_mode: {best},")
    print(f"        missed: {str(missed).lower()},")
    print(f"        brier_min_fde: {float(brier)!r},")
    print(f"    }},")
