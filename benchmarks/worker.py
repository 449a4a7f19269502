"""One benchmark case in a fresh process (serial, or every rank of `mpirun -n 2`): build, time, measure
memory.

Run by benchmarks/run.py as `[mpirun -n R] python3 benchmarks/run.py --worker SPEC_JSON --out FILE`; the
spec names the case (see run.py: box_spec, humerus_spec). A fresh process per case makes ru_maxrss (a peak,
never reset) the peak of that case alone. Rank 0 writes the result JSON to FILE.

Measured (times are wall clock on rank 0 between barriers; PETSc event times are the max over ranks):

- build_s: bone_dolfinx.stepping.Simulation(scene) (mesh, spaces, forms + JIT, matrix/vector, SNES)
- isolated (`spec["isolated"]`): at the full load from u = 0 (the first Newton iteration of a load step),
  `repeats` times: residual_s = solver.form_residual (includes the local density Newton step the callback
  runs), jacobian_s = solver.form_jacobian (zero + assemble + MatAssembly, for a fresh preconditioner: also
  on the tangent action, solver.operator), then with that matrix pc_setup_s =
  ksp.setUp() (MUMPS factorisation / GAMG hierarchy), ksp_solve_s = ksp.solve (PC already set up) and
  resolve_s = a second ksp.solve. linear_solve_s = pc_setup_s + ksp_solve_s is what one Newton iteration pays.
- run: Simulation.run() with the spec's short schedule: per step Newton and linear iterations and wall
  time; time_per_newton_s = run wall time / total Newton iterations; PETSc event totals of the run.
- cpu_share: process CPU time / wall time of the run, mean over ranks; below 1 the cores were shared
  with other processes (Open MPI's waits spin, so on 2 ranks it is an upper bound of useful work).
- memory: ru_maxrss (kB) before building (the baseline: interpreter + dolfinx + PETSc), after building,
  after the isolated timings and at the end; summed over ranks and divided by the DOFs.
"""

import json
import os
import resource
import sys
import time
from pathlib import Path


def _maxrss_kb() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # Linux: kB


def _rss_kb() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return -1


def box_scene(spec: dict) -> dict:
    """Unit cube, n³×6 tets, xmin clamped, uniform traction on xmax; the default material and density law."""
    from bone_dolfinx.scene import from_dict

    n = spec["n"]
    solver = {"linear": spec["linear"]}
    if spec.get("petsc"):
        solver["petsc"] = spec["petsc"]
    return from_dict({
        "name": f"box_n{n}_{spec['linear']}",
        "mesh": {"shape": "box", "size": [1.0, 1.0, 1.0], "cells": [n, n, n]},
        "density": {"flux": spec["flux"]} if spec.get("flux") else {},  # > 0: the nodal model (u, ρ)
        "time": {"dt": 1.0, "load_steps": spec["load_steps"], "hold_steps": spec["hold_steps"]},
        "fix": [{"on": "xmin"}],
        "load": [{"on": "xmax", "traction": list(spec.get("traction", [0.5, 0.0, 0.0]))}],
        "solver": solver,
        "output": {"vtx": False, "progress": False},
    })


def humerus_scene(spec: dict) -> dict:
    from bone_dolfinx.scene import load_scene

    repo = Path(__file__).resolve().parents[1]
    overrides = [f"mesh.mesh_size={spec['mesh_size']}", f"time.load_steps={spec['load_steps']}",
                 f"time.hold_steps={spec['hold_steps']}", f"solver.linear=\"{spec['linear']}\"",
                 "output.vtx=false", "output.progress=false"]
    for key, value in (spec.get("petsc") or {}).items():
        overrides.append(f"solver.petsc.{key}={json.dumps(value)}")
    return load_scene(repo / "scenes" / "humerus_phase2.toml", overrides=overrides)


def scene_of(spec: dict):
    """The scene of a spec: box, humerus, or a load-case scene of the `cases` group (load_cases.py)."""
    if spec["kind"] == "cases":
        from benchmarks.load_cases import cases_scene

        return cases_scene(spec)
    return box_scene(spec) if spec["kind"] == "box" else humerus_scene(spec)


EVENTS = ("SNESSolve", "SNESFunctionEval", "SNESJacobianEval", "SNESLineSearch", "KSPSolve", "PCSetUp",
          "PCApply", "MatLUFactorNum", "MatLUFactorSym")


def _events(PETSc, comm) -> dict:
    """Count and time of each PETSc event so far (max over ranks)."""
    from mpi4py import MPI

    out = {}
    for name in EVENTS:
        info = PETSc.Log.Event(name).getPerfInfo()
        out[name] = {"count": int(comm.allreduce(info["count"], op=MPI.MAX)),
                     "time_s": float(comm.allreduce(info["time"], op=MPI.MAX))}
    return out


def _diff(after: dict, before: dict) -> dict:
    return {k: {"count": after[k]["count"] - before[k]["count"],
                "time_s": after[k]["time_s"] - before[k]["time_s"]} for k in after}


def _timed(comm, fn) -> float:
    """Wall time of fn() on rank 0 between barriers."""
    comm.Barrier()
    t = time.perf_counter()
    fn()
    comm.Barrier()
    return time.perf_counter() - t


def actions(solver) -> int:
    """Operator applications so far (the tangent action or the factored K-case operator; 0 on the assembled
    tangent)."""
    op = solver.case_operator if solver.case_operator is not None else solver.action
    return 0 if op is None else op.actions


def isolated_timings(sim, repeats: int, comm) -> dict:
    """Residual, Jacobian and linear-solve times at the full load from u = 0 (see the module docstring)."""

    s, m = sim.solver, sim.model
    # The nodal model's unknown holds the density too: keep it to restore (zeroing it would start the run
    # from rho = 0).
    start = m.unknown.x.array.copy()
    m.load_factor.value = 1.0
    m.dt.value = sim.scene.time.dt * sim.scene.time.load_dt_scale
    m.rho_k.x.array[:] = m.rho_n.x.array
    s.u.x.petsc_vec.copy(s.x)
    ksp = s.snes.getKSP()
    y = s.b.duplicate()
    # the operator the Krylov method applies (the factored K-case operator is its own preconditioning matrix)
    amat = s.case_operator.mat if s.case_operator is not None else s.A if s.action is None else s.action.mat
    pmat = s.case_operator.mat if s.case_operator is not None else s.A

    def timed(fn):
        return _timed(comm, fn)

    rec = {k: [] for k in ("residual_s", "jacobian_s", "pc_setup_s", "ksp_solve_s", "resolve_s",
                           "ksp_iterations", "ksp_reason")}
    for _ in range(repeats):
        # _F takes one local density step from rho_k: same start each time
        m.rho_k.x.array[:] = m.rho_n.x.array
        rec["residual_s"].append(timed(lambda: s.form_residual(s.snes, s.x, s.b)))
        s.reset_preconditioner()  # a fresh one: the matrix is assembled even on the tangent action
        rec["jacobian_s"].append(timed(lambda: s.form_jacobian(s.snes, s.x, amat, pmat)))
        ksp.setOperators(amat, pmat)
        ksp.getPC().setReusePreconditioner(False)  # a fresh set-up each time (no reuse)
        rec["pc_setup_s"].append(timed(ksp.setUp))
        y.set(0.0)
        rec["ksp_solve_s"].append(timed(lambda: ksp.solve(s.b, y)))
        rec["ksp_iterations"].append(ksp.getIterationNumber())
        rec["ksp_reason"].append(int(ksp.getConvergedReason()))
        y.set(0.0)
        rec["resolve_s"].append(timed(lambda: ksp.solve(s.b, y)))
    rec["linear_solve_s"] = [a + b for a, b in zip(rec["pc_setup_s"], rec["ksp_solve_s"], strict=True)]
    rec["b_norm"] = s.b.norm()
    rec["ksp_type"], rec["pc_type"] = ksp.getType(), ksp.getPC().getType()
    y.destroy()
    # Back to the state Simulation.run() starts from.
    m.load_factor.value = 0.0
    m.dt.value = sim.scene.time.dt
    m.unknown.x.array[:] = start
    m.rho_k.x.array[:] = m.rho_n.x.array
    s.reset_preconditioner()
    return rec


def limit_timings(sim, repeats: int, comm) -> dict:
    """Issue 15, the limit of a Newton iteration: one linear-elasticity assembly (matrix and right-hand
    side, the same mesh, space, quadrature, Dirichlet BCs and loads at full load, the density weight of ρ_n)
    plus one linear solve with the run's own linear solver (its ksp_/pc_/mg_ options and near-nullspace, a
    fresh preconditioner). `limit_s` = the minimum over `repeats` of assembly + PC set-up + solve."""
    from petsc4py import PETSc

    import dolfinx.fem as fem
    import dolfinx.fem.petsc
    import ufl

    from bone_dolfinx import compat

    m, s = sim.model, sim.solver
    V = m.V
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)

    def eps(w):
        return ufl.sym(ufl.grad(w))

    a = fem.form(m.law.weight(m.rho_n) * (2 * m.mu * ufl.inner(eps(u), eps(v))
                                          + m.lmbda * ufl.tr(eps(u)) * ufl.tr(eps(v))) * m.dx)
    L = fem.form(m.external)
    A = dolfinx.fem.petsc.create_matrix(a)
    if s._options.get("pc_type") == "gamg":  # as build_solver: the rigid-body modes
        A.setNearNullSpace(m.near_nullspace())
    b = compat.create_vector(L)
    x = b.duplicate()
    prefix = "bench_limit_"
    opts = PETSc.Options()
    keep = {k: v for k, v in s._options.items() if k.startswith(("ksp_", "pc_", "mg_"))}
    for k, val in keep.items():
        opts[prefix + k] = val
    ksp = PETSc.KSP().create(comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setFromOptions()
    lf0 = m.load_factor.value
    m.load_factor.value = 1.0

    def timed(fn):
        return _timed(comm, fn)

    def assemble():
        A.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(A, a, bcs=m.bcs)
        A.assemble()
        with b.localForm() as bl:
            bl.set(0.0)
        dolfinx.fem.petsc.assemble_vector(b, L)
        dolfinx.fem.petsc.apply_lifting(b, [a], bcs=[m.bcs])
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        dolfinx.fem.petsc.set_bc(b, m.bcs)

    rec = {"assembly_s": [], "pc_setup_s": [], "ksp_solve_s": [], "ksp_iterations": []}
    for _ in range(repeats):
        rec["assembly_s"].append(timed(assemble))
        ksp.setOperators(A, A)
        ksp.getPC().setReusePreconditioner(False)
        rec["pc_setup_s"].append(timed(ksp.setUp))
        x.set(0.0)
        rec["ksp_solve_s"].append(timed(lambda: ksp.solve(b, x)))
        rec["ksp_iterations"].append(ksp.getIterationNumber())
        ksp.reset()  # the next repeat sets the preconditioner up from scratch again
        ksp.setFromOptions()
    total = [sum(t) for t in zip(rec["assembly_s"], rec["pc_setup_s"], rec["ksp_solve_s"], strict=True)]
    rec |= {"limit_s": min(total), "total_s": total, "ksp_type": ksp.getType(),
            "pc_type": ksp.getPC().getType(), "options": keep}
    for k in keep:
        opts.delValue(prefix + k)
    m.load_factor.value = lf0
    for obj in (ksp, A, b, x):
        obj.destroy()
    return rec


def _linesearch(sim) -> str:
    """The SNES line search of the run: the scene's solver.petsc, else the solver default."""
    from bone_dolfinx.solver import default_parameters

    key = "snes_linesearch_type"
    return str(sim.scene.solver.petsc.get(key, default_parameters(sim.ndofs).get(key, "bt")))


def run_case(spec: dict) -> dict:
    load0 = os.getloadavg()
    t_import = time.perf_counter()
    from mpi4py import MPI
    from petsc4py import PETSc

    import dolfinx

    from bone_dolfinx.stepping import Simulation, StepFailure

    comm = MPI.COMM_WORLD
    PETSc.Log.begin()
    import_s = time.perf_counter() - t_import
    # The baseline: everything loaded, nothing built.
    base_kb, base_rss_kb = _maxrss_kb(), _rss_kb()

    scene = scene_of(spec)
    comm.Barrier()
    t = time.perf_counter()
    sim = Simulation(scene, None, comm)
    comm.Barrier()
    build_s = time.perf_counter() - t
    built_kb = _maxrss_kb()
    ksp = sim.solver.snes.getKSP()
    out = {"spec": spec, "ranks": comm.size, "dofs": sim.ndofs,
           "cells": sim.model.mesh.topology.index_map(sim.model.mesh.topology.dim).size_global,
           "vertices": sim.model.mesh.geometry.index_map().size_global,
           "dolfinx": dolfinx.__version__, "petsc": ".".join(map(str, PETSc.Sys.getVersion())),
           "ksp_type": ksp.getType(), "pc_type": ksp.getPC().getType(),
           "linesearch": _linesearch(sim), "solver_petsc": scene.solver.petsc,
           "loadavg_start": list(load0), "import_s": import_s, "build_s": build_s,
           # the Jacobian's allocated nonzeros (the cases group: K cases couple into K² blocks per node pair)
           "matrix_nonzeros": int(sim.solver.A.getInfo(PETSc.Mat.InfoType.GLOBAL_SUM)["nz_allocated"])}

    if spec.get("isolated"):
        out["isolated"] = isolated_timings(sim, spec.get("repeats", 2), comm)
    iso_kb = _maxrss_kb()
    sim.solver.reset_preconditioner()  # the run starts with a fresh preconditioner, as it would alone
    # the isolated timings' calls not counted
    pc0 = (sim.solver.fresh_setups, sim.solver.reused_solves, actions(sim.solver))

    step_times, t_last = [], [None]

    def observe(_sim):
        now = time.perf_counter()
        if t_last[0] is not None:
            step_times.append(now - t_last[0])
        t_last[0] = now

    sim.observers.append(observe)
    ev0 = _events(PETSc, comm)
    comm.Barrier()
    t, cpu0 = time.perf_counter(), time.process_time()
    status, message = "completed", ""
    try:
        summary = sim.run()
    except StepFailure as e:
        status, message, summary = "failed", str(e), sim.summary()
    cpu_s = time.process_time() - cpu0  # this rank's CPU time (MPI waits spin, so they count too)
    comm.Barrier()
    run_s = time.perf_counter() - t
    ev = _diff(_events(PETSc, comm), ev0)
    steps = summary["steps"]
    newton = [st["newton_iterations"] for st in steps]
    its = max(sum(newton), 1)
    out["run"] = {
        "status": status, "message": message, "run_s": run_s, "steps": len(steps),
        "newton_per_step": newton,
        "linear_per_step": [st["linear_iterations"] for st in steps],
        "cuts_per_step": [st["cuts"] for st in steps],
        "step_s": step_times,
        "residual_norms_per_step": [st["residual_norms"] for st in steps],
        "newton_total": sum(newton),
        "time_per_newton_s": run_s / its,
        "time_per_step_s": run_s / max(len(steps), 1),
        # Per Newton iteration, from the PETSc events of the run (max over ranks): residual evaluations
        # (line search included), Jacobian assembly, PC set-up (LU: numeric factorisation) and KSP solve.
        "per_newton_s": {"residual": ev["SNESFunctionEval"]["time_s"] / its,
                         "jacobian": ev["SNESJacobianEval"]["time_s"] / its,
                         "pc_setup": ev["PCSetUp"]["time_s"] / its,
                         "ksp_solve": ev["KSPSolve"]["time_s"] / its},
        "residual_evaluations": ev["SNESFunctionEval"]["count"],
        # CPU seconds / wall seconds of the run, mean over ranks: < 1 means other load took the cores.
        "cpu_share": comm.allreduce(cpu_s, op=MPI.SUM) / comm.size / run_s,
        "density": steps[-1]["density"] if steps else None,
        "events": ev,
    }
    out["run"]["preconditioner"] = {"fresh_setups": sim.solver.fresh_setups - pc0[0],
                                    "reused_solves": sim.solver.reused_solves - pc0[1],
                                    "tangent_actions": actions(sim.solver) - pc0[2]}
    end_kb, end_rss_kb = _maxrss_kb(), _rss_kb()
    if spec.get("isolated") and spec["kind"] in ("box", "humerus") and not spec.get("flux"):
        # Issue 15: after the run and its peak memory (the limit's own matrix and factors are not counted)
        out["limit"] = limit_timings(sim, spec.get("repeats", 2), comm)
        out["limit"]["limit_ratio"] = out["run"]["time_per_newton_s"] / out["limit"]["limit_s"]
    sim.solver.destroy()

    def total(v):
        return int(comm.allreduce(v, op=MPI.SUM))

    def biggest(v):
        return int(comm.allreduce(v, op=MPI.MAX))

    n = sim.ndofs
    out["memory"] = {
        "baseline_maxrss_kb_sum": total(base_kb), "baseline_rss_kb_sum": total(base_rss_kb),
        "built_maxrss_kb_sum": total(built_kb), "isolated_maxrss_kb_sum": total(iso_kb),
        "peak_maxrss_kb_sum": total(end_kb), "peak_maxrss_kb_max_rank": biggest(end_kb),
        "end_rss_kb_sum": total(end_rss_kb),
        "peak_bytes_per_dof": total(end_kb) * 1024.0 / n,
        "increment_bytes_per_dof": total(end_kb - base_kb) * 1024.0 / n,
    }
    out["loadavg_end"] = list(os.getloadavg())
    return out if comm.rank == 0 else None


def main(spec_json: str, out_path: str) -> int:
    spec = json.loads(spec_json)
    result = run_case(spec)
    if result is not None:
        Path(out_path).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
