#!/usr/bin/env python3
"""Times other projects' QP solvers on the very duals our fast path solves.

Optional, not part of CI. From the repository's root:

    python3 -m venv /tmp/qp && /tmp/qp/bin/pip install cvxpy osqp proxsuite clarabel
    cargo run --release -p amod-deepc-core --example export_duals -- /tmp/duals.json
    /tmp/qp/bin/python services/deepc/core/bench/compare.py /tmp/duals.json

`export_duals` writes the dual QP of every instance of the committed fixture
(`bench/fixture-builtin.json`: 70 consecutive upper steps of an upper+lower
run at the paper's size), `min 1/2 v'Pv + c'v` with the first `free` entries
free and the others >= 0, together with the objective and the time of our
active-set solve (warm-started from the instance before). This script solves
the same problems through cvxpy with OSQP, PROXQP and Clarabel (cold, and
warm-started from the instance before where the solver supports it), and
prints per solver the median and p99 of the solver's own time
(`solver_stats.solve_time`, without cvxpy's canonicalization) and of the
whole `problem.solve()` call, the largest objective gap to ours and the
ratio of medians.
"""

import json
import statistics
import sys
import time


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    try:
        import cvxpy as cp
        import numpy as np
    except ImportError as e:
        print(f"needs cvxpy and numpy ({e}); see the docstring", file=sys.stderr)
        return 2
    duals = json.load(open(sys.argv[1]))
    if duals.get("format") != "amod-deepc-duals":
        print(f"{sys.argv[1]}: not an export_duals file", file=sys.stderr)
        return 2
    hessian = np.array(duals["hessian"])
    # Symmetric to the last bit, and PSD up to rounding: cvxpy checks.
    hessian = 0.5 * (hessian + hessian.T)
    free = duals["free"]
    instances = duals["instances"]
    n = hessian.shape[0]
    ours = [inst["warm_ms"] for inst in instances]
    ours_median = statistics.median(ours)
    print(
        f"{len(instances)} duals of {n} multipliers ({free} free); "
        f"ours (active set, warm): median {ours_median:.3f} ms, p99 {p99(ours):.3f} ms"
    )

    v = cp.Variable(n)
    c = cp.Parameter(n)
    objective = cp.Minimize(0.5 * cp.quad_form(v, cp.psd_wrap(hessian)) + c @ v)
    problem = cp.Problem(objective, [v[free:] >= 0])

    solvers = [
        ("OSQP", dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=200000, polishing=True)),
        ("PROXQP", dict(eps_abs=1e-9)),
        ("CLARABEL", dict()),
    ]
    for name, options in solvers:
        if name not in cp.installed_solvers():
            print(f"{name}: not installed, skipped")
            continue
        for warm in (False, True):
            solver_ms, call_ms, gaps, failed = [], [], [], 0
            for inst in instances:
                c.value = np.array(inst["linear"])
                start = time.perf_counter()
                try:
                    value = problem.solve(solver=name, warm_start=warm, **options)
                except cp.error.SolverError:
                    failed += 1
                    continue
                call_ms.append((time.perf_counter() - start) * 1000.0)
                stats = problem.solver_stats
                if stats.solve_time is not None:
                    solver_ms.append(stats.solve_time * 1000.0)
                if problem.status not in ("optimal", "optimal_inaccurate"):
                    failed += 1
                    continue
                gaps.append(abs(value - inst["objective"]) / max(1.0, abs(inst["objective"])))
            if not call_ms:
                print(f"{name}: every solve failed")
                continue
            label = f"{name}, {'warm' if warm else 'cold'}"
            own = (
                f"solver {statistics.median(solver_ms):.2f} ms (p99 {p99(solver_ms):.2f})"
                if solver_ms
                else "solver time not reported"
            )
            print(
                f"{label}: {own}, whole call {statistics.median(call_ms):.2f} ms; "
                f"{statistics.median(solver_ms or call_ms) / ours_median:.0f}x ours; "
                f"largest objective gap to ours {max(gaps, default=float('nan')):.1e}"
                + (f"; {failed} failed" if failed else "")
            )
    return 0


def p99(values):
    ordered = sorted(values)
    return ordered[len(ordered) * 99 // 100]


if __name__ == "__main__":
    sys.exit(main())
