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
the same problems

- natively, as one would embed them: OSQP and PROXQP (dense) set up once
  with P (data-only, as ours), then per instance only the linear term
  updated and solved, warm-started from the instance before, at a tight
  tolerance (1e-9) and at the solver's default;
- through cvxpy with OSQP, PROXQP and Clarabel (the whole
  `problem.solve()` call, and the solver's own time where cvxpy reports it),

and prints per row the median and p99 time, the ratio of medians to ours and
the largest objective gap to ours (relative to max(1, |objective|)).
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
        f"ours (bound_qp, the active-set method on the dual, warm): median {ours_median:.3f} ms, p99 {p99(ours):.3f} ms"
    )

    def row(label, times, gaps, failed):
        print(
            f"{label}: median {statistics.median(times):.2f} ms (p99 {p99(times):.2f}), "
            f"{statistics.median(times) / ours_median:.0f}x ours; "
            f"largest objective gap to ours {max(gaps, default=float('nan')):.1e}"
            + (f"; {failed} not solved" if failed else "")
        )

    def gap(value, inst):
        return abs(value - inst["objective"]) / max(1.0, abs(inst["objective"]))

    linears = [np.array(inst["linear"]) for inst in instances]
    bounded = n - free
    try:
        import osqp
        import scipy.sparse as sparse

        p_csc = sparse.csc_matrix(np.triu(hessian))
        a_csc = sparse.hstack(
            [sparse.csc_matrix((bounded, free)), sparse.identity(bounded, format="csc")]
        ).tocsc()
        for label, eps in (("tight, eps 1e-9", 1e-9), ("default eps", None)):
            solver = osqp.OSQP()
            options = dict(verbose=False, polishing=True, max_iter=200000)
            if eps is not None:
                options.update(eps_abs=eps, eps_rel=eps)
            solver.setup(p_csc, linears[0], a_csc, np.zeros(bounded), np.full(bounded, np.inf), **options)
            times, gaps, failed = [], [], 0
            for c_value, inst in zip(linears, instances):
                solver.update(q=c_value)
                start = time.perf_counter()
                result = solver.solve()
                times.append((time.perf_counter() - start) * 1000.0)
                if result.x is None or result.info.obj_val is None or not np.isfinite(result.info.obj_val):
                    failed += 1
                    continue
                gaps.append(gap(result.info.obj_val, inst))
            row(f"OSQP native, warm, {label}", times, gaps, failed)
    except ImportError:
        print("OSQP native: osqp or scipy not installed, skipped")
    try:
        from proxsuite import proxqp

        c_in = np.hstack([np.zeros((bounded, free)), np.identity(bounded)])
        for label, eps in (("tight, eps 1e-9", 1e-9), ("default eps", None)):
            qp = proxqp.dense.QP(n, 0, bounded)
            if eps is not None:
                qp.settings.eps_abs = eps
            qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            qp.init(hessian, linears[0], None, None, c_in, np.zeros(bounded), np.full(bounded, 1e30))
            # A previous result must exist before `update` under this
            # initial guess (proxsuite 0.8 crashes otherwise).
            qp.solve()
            times, gaps, failed = [], [], 0
            for c_value, inst in zip(linears, instances):
                qp.update(g=c_value)
                start = time.perf_counter()
                qp.solve()
                times.append((time.perf_counter() - start) * 1000.0)
                x = qp.results.x
                if qp.results.info.status != proxqp.PROXQP_SOLVED:
                    failed += 1
                    continue
                gaps.append(gap(0.5 * x @ hessian @ x + c_value @ x, inst))
            row(f"PROXQP native (dense), warm, {label}", times, gaps, failed)
    except ImportError:
        print("PROXQP native: proxsuite not installed, skipped")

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
            print(f"cvxpy + {name}: not installed, skipped")
            continue
        for warm in (False, True):
            solver_ms, call_ms, gaps, failed = [], [], [], 0
            for c_value, inst in zip(linears, instances):
                c.value = c_value
                start = time.perf_counter()
                try:
                    value = problem.solve(solver=name, warm_start=warm, **options)
                except cp.error.SolverError:
                    failed += 1
                    continue
                call_ms.append((time.perf_counter() - start) * 1000.0)
                stats = problem.solver_stats
                if stats.solve_time:
                    solver_ms.append(stats.solve_time * 1000.0)
                if problem.status not in ("optimal", "optimal_inaccurate"):
                    failed += 1
                    continue
                gaps.append(gap(value, inst))
            if not call_ms:
                print(f"cvxpy + {name}: every solve failed")
                continue
            label = f"cvxpy + {name}, {'warm' if warm else 'cold'}, whole call"
            row(label, call_ms, gaps, failed)
            if solver_ms:
                print(
                    f"  (of which the solver: median {statistics.median(solver_ms):.2f} ms, "
                    f"{statistics.median(solver_ms) / ours_median:.0f}x ours)"
                )
    return 0


def p99(values):
    ordered = sorted(values)
    return ordered[len(ordered) * 99 // 100]


if __name__ == "__main__":
    sys.exit(main())
