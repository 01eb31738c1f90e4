"""Benchmark of the LMI tools, before and after in one run (issue 16).

Measurements (each in a fresh subprocess, wall and CPU seconds of the call itself; the load
average is printed, the machine is shared):

- ``certify``: ``wncs certify`` on the classic 2-state benchmark (A = [[0.8, 0], [0.05, 0.9]],
  A_d = [[-0.1, 0], [-0.2, -0.1]], d_m = 2), both criteria, maximal d_M (expected: Jensen 17,
  Wirtinger 20), via ``lmi.certify.certify_all`` as the command calls it; target < 2 s.
- ``analysis``: maximal d_M (both criteria) of the paper plant (35) with the LQR gain
  (Q = diag(10, 1, 10, 1), R = 1000) and the paper's F0 (V-B); target < 10 s.
- ``synth`` (with ``--synth``): the default synthesis of (14) (``synthesize_gainset`` on
  specs/pendulum_manipulator.yaml); target < 20 s with d_M >= 36.
- ``loop`` (with ``--loop``): the certified region of law A's running loop on the CI baseline
  (``running_loop.certified_region``, box and trade-off, serial: one process), the SDPs of
  ``wncs certify GAINS --law A``; target < 10 s (issue 14).

- ``sdp`` (alone, with ``--sdp``; after only): one margin SDP through cvxpy, handed to
  Clarabel directly, and solved by ``lmi.ipm`` (the default since issue 16's Schur-complement
  solver), on the benchmark and on the paper plant: seconds and t* of each.

``wncs certify`` is also timed as a command line (wall and CPU seconds, imports included)
in each tree. Each also reports the number of SDP solves and the mean seconds per solve
(``analysis.CertProblem.solve``). ``--before REV`` runs the same measurements on git revision
REV (checked out in a temporary worktree, imported through PYTHONPATH) and prints both.
Plain script: ``.venv/bin/python benchmarks/bench_lmi.py [--synth] [--loop] [--sdp] [--before REV]
[--repeat N]``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER_F0 = [[1.9624, 0.3927, 2.4459, 0.7679]]  # Section V-B
EX_A = [[0.8, 0.0], [0.05, 0.9]]
EX_AD = [[-0.1, 0.0], [-0.2, -0.1]]


def _count_sdps():
    """Wrap CertProblem.solve to count solves and their seconds."""
    from wncs_design.lmi import analysis

    stats = {"n": 0, "s": 0.0}
    real = analysis.CertProblem.solve

    def solve(self, solver):
        t = time.perf_counter()
        try:
            return real(self, solver)
        finally:
            stats["n"] += 1
            stats["s"] += time.perf_counter() - t

    analysis.CertProblem.solve = solve
    return stats


def child(kind: str) -> dict:
    """One measurement in this process; returns a JSON-able dict."""
    import numpy as np

    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    stats = _count_sdps()
    t, c = time.perf_counter(), time.process_time()
    out: dict = {}
    if kind == "certify":
        from wncs_design.lmi import certify

        p = certify.DelayProblem(np.array(EX_A), np.array(EX_AD), 2, 200, "benchmark")
        rows = certify.certify_all(p)
        out["d_M"] = {r["criterion"]: r["d_M"] for r in rows}
    elif kind == "analysis":
        from wncs_design.lmi import analysis
        from wncs_design.lti.servo import lqr_F0
        from wncs_design.spec.loader import default_spec_path, load_spec

        spec = load_spec(default_spec_path())
        pl = spec.plant.build()
        gains = {"lqr": lqr_F0(pl.Ad, pl.Bd, spec.design.Q, spec.design.R),
                 "paper": np.array(PAPER_F0)}
        out["d_M"] = {}
        for g, F in gains.items():
            if hasattr(analysis, "max_certified_dM_all"):   # both criteria, Jensen's d_M the hint
                res = analysis.max_certified_dM_all(pl.Ad, pl.Bd @ F, 5, ("jensen", "wirtinger"))
            else:                                           # the trees before it
                res = {cr: analysis.max_certified_dM(pl.Ad, pl.Bd @ F, 5, cr)
                       for cr in ("jensen", "wirtinger")}
            out["d_M"].update({f"{g}/{cr}": r.d_M for cr, r in res.items()})
    elif kind == "synth":
        from wncs_design.design import synthesis
        from wncs_design.spec.loader import default_spec_path, load_spec

        gs = synthesis.synthesize_gainset(load_spec(default_spec_path()))
        out["d_M"] = int(gs.d_M)
        out["F0"] = np.asarray(gs.F0).ravel().tolist()
        out["margin"] = float(gs.certificate["margin"])
    elif kind == "sdp":
        # one margin SDP, through cvxpy (canonicalization + Clarabel, the former path) and
        # handed to Clarabel directly (sdp.solve_direct): same problem data, seconds per solve
        from wncs_design.lmi import analysis, scaling
        from wncs_design.lti.servo import lqr_F0
        from wncs_design.spec.loader import default_spec_path, load_spec

        spec = load_spec(default_spec_path())
        pl = spec.plant.build()
        F = lqr_F0(pl.Ad, pl.Bd, spec.design.Q, spec.design.R)
        cases = {"ex1 wirtinger [2, 20]": (np.array(EX_A), np.array(EX_AD), 2, 20),
                 "plant LQR wirtinger [5, 25]": (pl.Ad, pl.Bd @ F, 5, 25)}
        import cvxpy  # noqa: F401 - imported before timing (its import is not the solve)

        for name, (A, A_d, d_m, d_M) in cases.items():
            s = scaling.balancing_scales(A, A_d)
            Az, Adz = scaling.to_balanced(A, A_d, s)
            for how in ("cvxpy", "direct", "ipm"):
                t1, c1 = time.perf_counter(), time.process_time()
                prob = analysis.CertProblem("wirtinger", Az, Adz, d_m, d_M, block_scales={})
                if how == "cvxpy":
                    prob.problem.solve(solver="CLARABEL")
                    st, tt = prob.problem.status, float(prob.t.value)
                else:
                    st, tt, _ = prob.solve("CLARABEL" if how == "direct" else "IPM")
                out[f"{name} {how}"] = {"s": time.perf_counter() - t1,
                                        "cpu_s": time.process_time() - c1, "status": st, "t": tt}
    elif kind == "loop":
        from wncs_design.formats.gainfile import read_gains
        from wncs_design.lmi import running_loop as rl

        reg = rl.certified_region(read_gains(ROOT / "tests" / "data" / "baseline_default.h5"),
                                  "A", workers=1)
        out["box"] = list(reg.box or [])
        out["tradeoff"] = [list(p) for p in reg.tradeoff]
    else:
        raise SystemExit(f"unknown measurement {kind!r}")
    out.update(wall_s=time.perf_counter() - t, cpu_s=time.process_time() - c,
               sdps=stats["n"], s_per_sdp=stats["s"] / max(stats["n"], 1))
    return out


def run(kind: str, tree: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", kind],
                       capture_output=True, text=True, env=env, cwd=tree)
    if r.returncode != 0:
        return {"error": (r.stderr.strip().splitlines() or ["?"])[-1]}
    return json.loads(r.stdout.strip().splitlines()[-1])


def cli_certify(tree: Path) -> tuple[float, float]:
    """(wall, CPU) seconds of the real command line ``wncs certify`` on the benchmark
    (interpreter start and imports included; CPU = the child's user + system time)."""
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "ex.yaml"
        f.write_text(f"A: {EX_A}\nA_d: {EX_AD}\nd_m: 2\n")
        # the import package wncs_cli is the tree's cli/ folder (the editable install maps
        # the after tree's): a link to it ahead on PYTHONPATH
        (Path(d) / "wncs_cli").symlink_to(tree / "cli")
        env = dict(os.environ, PYTHONPATH=f"{d}{os.pathsep}{tree}", OPENBLAS_NUM_THREADS="1",
                   OMP_NUM_THREADS="1")
        c0 = os.times()
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "wncs_cli.main", "certify", str(f)], check=True,
                       capture_output=True, cwd=tree, env=env)
        wall = time.perf_counter() - t
        c1 = os.times()
        return wall, (c1.children_user - c0.children_user) + (c1.children_system
                                                              - c0.children_system)


def main() -> None:
    if "--child" in sys.argv:
        print(json.dumps(child(sys.argv[sys.argv.index("--child") + 1])))
        return
    kinds = (["certify", "analysis"] + (["synth"] if "--synth" in sys.argv else [])
             + (["loop"] if "--loop" in sys.argv else []))
    if "--sdp" in sys.argv:
        kinds = ["sdp"]
    repeat = int(sys.argv[sys.argv.index("--repeat") + 1]) if "--repeat" in sys.argv else 1
    trees = {"after": ROOT}
    tmp = None
    if "--before" in sys.argv:
        rev = sys.argv[sys.argv.index("--before") + 1]
        tmp = Path(tempfile.mkdtemp(prefix="bench_lmi_before_"))
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tmp / "t"),
                        rev], check=True, capture_output=True)
        trees = {f"before ({rev})": tmp / "t", **trees}
    try:
        for kind in kinds:
            for label, tree in trees.items():
                for i in range(repeat):
                    load = os.getloadavg()[0]
                    print(f"{kind:9s} {label:22s} run {i + 1}: {json.dumps(run(kind, tree))} "
                          f"(load {load:.1f})", flush=True)
        if "--sdp" not in sys.argv:
            for label, tree in trees.items():
                for i in range(repeat):
                    wall, cpu = cli_certify(tree)
                    print(f"wncs certify (command line) {label:22s} run {i + 1}: {wall:.2f} s "
                          f"wall, {cpu:.2f} s CPU (load {os.getloadavg()[0]:.1f})", flush=True)
    finally:
        if tmp is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(tmp / "t")], capture_output=True)


if __name__ == "__main__":
    main()
