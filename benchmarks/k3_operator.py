"""Issue 27, item 3: the cost of K = 3 load cases per Newton iteration against one case, for the ways the
K-case tangent can be applied and preconditioned (docs/benchmarks.md, "The factored operator").

Each mode is a fresh Simulation of the `cases` group's humerus (benchmarks/load_cases.py: 4 062 DOFs per
case, 2 load + 2 hold steps, serial); the figure is the time of Simulation.run, and cost = t / (3 t_k1):

    k1                   one case (the yardstick)
    auto                 K = 3 with the default solver.operator = "auto" (in 3-D: factored; in 2-D: the
                         assembled coupled tangent, LU)
    action               solver.operator = "action": GMRES on the tangent action, block
                         Jacobi over the cases from the assembled coupled tangent at fresh set-ups
    factored             solver.operator = "factored" (the default, "auto", since 2026-12-25):
                         blockdiag(E_i) + Gᵀ diag(c) G (case_operator.py),
                         one MUMPS factorisation of the mean diagonal block for all cases (K right-hand sides)
    factored_per_case    the same operator, one factorisation per case (E_i + C_ii)
    factored_jacobi      the same operator, the action's block Jacobi (the coupled matrix at fresh set-ups)
    check                at a run's end state: ||J_factored x − J x|| / ||J x|| (and the action's), and the
                         parts' times in ms (the operator, its coupling alone, one refresh, the
                         preconditioner's set-up and application, the coupled matrix's assembly)

    docker/run python3 benchmarks/k3_operator.py k1,action,factored --reps 3

prints one JSON line per run, then per mode its best time and its cost in each repetition (against that
repetition's one-case run) and their median.
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mpi4py import MPI  # noqa: E402

import dolfinx.fem.petsc  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.load_cases import FEMUR_MESH, HUMERUS_MESH, cases_scene  # noqa: E402
from bone_dolfinx.case_operator import CaseOperator  # noqa: E402
from bone_dolfinx.scene import validate  # noqa: E402
from bone_dolfinx.stepping import Simulation  # noqa: E402

comm = MPI.COMM_WORLD


def _scene(mode: str, mesh_size: float, bone: str = "humerus", K: int = 3):
    spec = {"bone": bone, "K": 1 if mode == "k1" else K, "mesh_size": mesh_size, "linear": "auto",
            "load_steps": 2, "hold_steps": 2}
    raw = cases_scene(spec).to_dict()
    # "action": the action with block Jacobi over the cases for K ≥ 2 in 3-D; factored_jacobi replaces that
    # action by the factored operator
    raw["solver"]["operator"] = "auto" if mode in ("k1", "auto") else \
        "factored" if mode in ("factored", "factored_per_case") else "action"
    return validate(raw)


def _ms(fn, n: int) -> float:
    fn()
    comm.Barrier()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    comm.Barrier()
    return (time.perf_counter() - t0) / n * 1e3


def _assemble(A, form, bcs=()):
    A.zeroEntries()
    dolfinx.fem.petsc.assemble_matrix(A, form, bcs=list(bcs))
    A.assemble()


def check(sim) -> dict:
    """The factored operator against the assembled tangent at the end state of a run, and its parts' cost."""
    s = sim.solver
    sim.run()
    s._copy_in(s.x)
    s.form_residual(s.snes, s.x, s.b)  # the local iterate as the Jacobian callback sees it
    _assemble(s.A, s.J_form, s.bcs)
    op = CaseOperator(sim.model.factored_tangent(), sim.model.bcs)
    op.refresh()
    op.setup_preconditioner()
    x, y = s.b.duplicate(), s.b.duplicate()
    x.setRandom()
    s.A.mult(x, y)
    out = {}
    for name, apply in (("factored", op.mult), ("action", s.action.mult)):
        z = s.b.duplicate()
        apply(None, x, z)
        z.axpy(-1.0, y)
        out[f"relative_difference_{name}"] = z.norm() / y.norm()

    def coupling():
        op.G.mult(x, op.q)
        op.q.pointwiseMult(op.q, op.c.x.petsc_vec)
        op.G.multTransposeAdd(op.q, y, y)

    for name, fn, n in (("operator", lambda: op.mult(None, x, y), 100), ("coupling", coupling, 100),
                        ("action", lambda: s.action.mult(None, x, y), 100), ("refresh", op.refresh, 10),
                        ("refresh_E0", lambda: _assemble(op.E[0], op._E_forms[0]), 10),
                        ("refresh_G", lambda: _assemble(op.G, op._G_form), 10),
                        ("pc_setup", op.setup_preconditioner, 5),
                        ("pc_apply", lambda: op.apply(None, x, y), 100),
                        ("coupled_assembly", lambda: _assemble(s.A, s.J_form, s.bcs), 10)):
        out[f"{name}_ms"] = _ms(fn, n)
    op.close()
    return out


def _with_jacobi(sim) -> CaseOperator:
    """factored_jacobi: the factored operator under the action's block Jacobi (the coupled matrix assembled
    at fresh set-ups, as for the action)."""
    s = sim.solver
    op = CaseOperator(sim.model.factored_tangent(), sim.model.bcs)
    s.action.close()
    s.action = op
    assembled = s.form_jacobian

    def form_jacobian(snes, x, A, P):
        assembled(snes, x, A, P)
        op.refresh()

    s.snes.setJacobian(form_jacobian, op.mat, s.A)
    return op


def run_mode(mode: str, mesh_size: float, bone: str = "humerus", K: int = 3) -> dict:
    sim = Simulation(_scene(mode, mesh_size, bone, K), None, comm)
    s = sim.solver
    out = {"mode": mode, "dofs": s.b.getSize()}
    if mode == "check":
        return out | check(sim)
    op = _with_jacobi(sim) if mode == "factored_jacobi" else s.case_operator
    if mode == "factored_per_case":  # the same solver, one factorisation per case
        s.case_operator.close()
        op = s.case_operator = CaseOperator(sim.model.factored_tangent(), sim.model.bcs,
                                                        shared=False)
        s._create_snes()
    t0 = time.perf_counter()
    summary = sim.run()
    out["run_s"] = time.perf_counter() - t0
    out["newton"] = [st["newton_iterations"] for st in summary["steps"]]
    out["krylov"] = sum(st["linear_iterations"] for st in summary["steps"])
    out["mean_density"] = summary["steps"][-1]["density"]["mean"]
    if op is not None:
        out["refresh_s"], out["shared_factorisation"] = op.refresh_s, op.shared
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("modes", help="comma-separated: k1, auto, action, factored, factored_per_case, "
                                 "factored_jacobi, check")
    p.add_argument("--reps", type=int, default=1)
    p.add_argument("--bone", choices=("humerus", "femur"), default="humerus")
    p.add_argument("--cases", type=int, choices=(2, 3), default=3, help="K (default 3)")
    p.add_argument("--mesh-size", type=float, default=None, help="mm (default: the cases group's)")
    args = p.parse_args()
    times = {}  # mode -> run time of each repetition (the modes of one repetition run back to back)
    for _ in range(args.reps):
        for mode in args.modes.split(","):
            out = run_mode(mode, args.mesh_size or (HUMERUS_MESH if args.bone == "humerus" else FEMUR_MESH),
                           args.bone, args.cases)
            if comm.rank == 0:
                print(json.dumps(out), flush=True)
            if "run_s" in out:
                times.setdefault(mode, []).append(out["run_s"])
    if comm.rank == 0 and "k1" in times:
        # cost per repetition against that repetition's one-case run (paired), then the median: the machine's
        # speed drifts between repetitions
        def costs(mode):
            K = 1 if mode == "k1" else args.cases
            return [a / (K * b) for a, b in zip(times[mode], times["k1"], strict=True)]

        print(json.dumps({m: {"best_s": min(t), "costs": [round(c, 3) for c in costs(m)],
                              "median_cost": float(np.median(costs(m)))} for m, t in times.items()}))

if __name__ == "__main__":
    main()
