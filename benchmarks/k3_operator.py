"""Issue 27, item 3: a cheaper exact operator for K load cases, measured (an experiment, not in the solver).

The K-case tangent is the block diagonal of the cases' elastic tangents plus the coupling through ρ, which is
rank one per quadrature point (models/tangent.py, p = 1):

    J = blockdiag(E_i) + Gᵀ diag(c) G,   G[q, ·] = |Ω_q| Σ_i w_i P_i(x_q) : Grad φ(x_q),
    c_q = (d s(ρ/ρ*)^n/dρ)(∂ρ/∂ψ̄) / |Ω_q|   (|Ω_q| the quadrature weight times det J at point q)

G is assembled as a bilinear form with the density's quadrature space as test space; each E_i on one case's
own d-vector space (its K-case pattern would have K² times the nonzeros: assembled in the blocked space it
took 113 ms against the whole coupled tangent's 90 ms). The solver applies J today by a vector assembly of
ufl.action(J, x) (tangent_action.py). Modes, each a fresh Simulation of the `cases` group's humerus
(benchmarks/load_cases.py: 4 062 DOFs per case, 2 load + 2 hold steps, serial), the time of Simulation.run:

    k1           one case (the yardstick: cost = t / (3 t_k1))
    action       K = 3 as the solver runs it: GMRES on the tangent action, block Jacobi (fieldsplit) over the
                 cases from the assembled coupled tangent at fresh set-ups
    factored     K = 3, GMRES on blockdiag(E_i) + Gᵀ diag(c) G (E_i, G, c refreshed at every Newton
                 iteration), the same block Jacobi
    factored_pc  the same operator, preconditioned by MUMPS factors of E_i + C_ii assembled on each case's
                 space from the quadrature coefficients at fresh set-ups (no coupled matrix, no fieldsplit)
    check        ||J_factored x − J x|| / ||J x|| and the same for the action, at the end of a run, and the
                 parts' times there (ms, mean of 100 after one: the action, the factored operator, its
                 coupling alone, one refresh, the coupled matrix's assembly)

    docker/run python3 benchmarks/k3_operator.py k1,action,factored,factored_pc --reps 3

prints one JSON line per run and the best time and cost of each mode (docs/benchmarks.md, "Issue 27 item 3").
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

import dolfinx.fem as fem  # noqa: E402
import dolfinx.fem.petsc  # noqa: E402
import numpy as np  # noqa: E402
import ufl  # noqa: E402

from benchmarks.load_cases import HUMERUS_MESH, cases_scene  # noqa: E402
from bone_dolfinx.stepping import Simulation  # noqa: E402

comm = MPI.COMM_WORLD


def _elastic(m, rho_q, case, test, trial):
    """w_i ∫ ∂P/∂F(F_i)[Grad δw] : Grad v dx at ρ = rho_q (a quadrature coefficient), on one case's space."""
    i, j, k, n = ufl.indices(4)
    F = ufl.variable(ufl.Identity(m.dim) + case.grad_u)
    P = m.elastic_weight(rho_q) * ufl.diff(m.neo.energy_of_F(F), F)
    return case.weight * ufl.diff(P, F)[i, j, k, n] * ufl.grad(trial)[k, n] * ufl.grad(test)[i, j]


class Factored:
    """The operator (a MATPYTHON shell) and, for factored_pc, the preconditioner (a PCPYTHON context)."""

    def __init__(self, sim):
        s, m = sim.solver, sim.model
        self.s, self.m, self.K, self.d = s, m, m.K, m.dim
        d, V, Q = m.dim, m.V, m.Q
        self.W = W = fem.functionspace(m.mesh, ("Lagrange", m.scene.mesh.degree, (d,)))
        assert np.array_equal(W.dofmap.list, V.dofmap.list)  # one node numbering: case i = a strided view
        pts = Q.element.interpolation_points()
        self.rho_q, self.c_q, self.gs_q = fem.Function(Q), fem.Function(Q), fem.Function(Q)
        self.rho_expr = fem.Expression(m.rho, pts)
        r = ufl.variable(m.rho)
        self.c_expr = fem.Expression(ufl.diff(m.elastic_weight(r), r) * ufl.diff(m.rho, m.mechanics[0].psi)
                                     / m.weights[0], pts)
        tau = ufl.TestFunction(Q)
        self.measure = dolfinx.fem.petsc.assemble_vector(fem.form(tau * m.dx))  # |Ω_q|
        self.measure.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        du = ufl.TrialFunction(V)
        grads = [m._trial_gradient(du, i) for i in range(m.K)]
        self.aG = fem.form(tau * sum(wt * ufl.inner(c.P_neo, g)
                                     for wt, c, g in zip(m.weights, m.mechanics, grads, strict=True)) * m.dx)
        self.G = dolfinx.fem.petsc.assemble_matrix(self.aG)
        self.G.assemble()
        v, w = ufl.TestFunction(W), ufl.TrialFunction(W)
        weights = m.weights
        self.aE = [fem.form(_elastic(m, self.rho_q, _Case(c, wt), v, w) * m.dx)
                   for c, wt in zip(m.mechanics, weights, strict=True)]
        self.E = [dolfinx.fem.petsc.create_matrix(a) for a in self.aE]
        self.aP = [fem.form((_elastic(m, self.rho_q, _Case(c, wt), v, w)
                             + self.gs_q * wt * ufl.inner(c.P_neo, ufl.grad(v)) * wt * ufl.inner(c.P_neo,
                                                                                                  ufl.grad(w)))
                            * m.dx) for c, wt in zip(m.mechanics, weights, strict=True)]
        self.P = [dolfinx.fem.petsc.create_matrix(a) for a in self.aP]
        self.rows = self._fixed_rows()
        self.lu = []
        for P in self.P:
            ksp = PETSc.KSP().create(comm)
            ksp.setOperators(P)
            ksp.setType("preonly")
            ksp.getPC().setType("lu")
            ksp.getPC().setFactorSolverType("mumps")
            self.lu.append(ksp)
        self.q = self.G.createVecLeft()
        self.xw = [E.createVecRight() for E in self.E]
        self.yw = [E.createVecLeft() for E in self.E]
        self.xz = s.b.duplicate()
        self.fixed = s.action._fixed_owned
        n = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
        N = V.dofmap.index_map.size_global * V.dofmap.index_map_bs
        self.mat = PETSc.Mat().createPython(((n, N), (n, N)), context=self, comm=comm)
        self.mat.setUp()
        self.actions = 0
        self.refresh_s = self.pc_s = 0.0

    def _fixed_rows(self):
        """Each case's fixed dofs as global rows of its own space (from the blocked space's bcs)."""
        Kd, d, W = self.K * self.d, self.d, self.W
        offset, owned = W.dofmap.index_map.local_range[0] * d, W.dofmap.index_map.size_local * d
        rows = [[] for _ in range(self.K)]
        for bc in self.s.bcs:
            dofs, n = bc.dof_indices()
            for dof in dofs[:n]:
                node, comp = divmod(int(dof), Kd)
                case, a = divmod(comp, d)
                if node * d + a < owned:
                    rows[case].append(offset + node * d + a)
        return [np.unique(np.array(r, dtype=PETSc.IntType)) for r in rows]

    def refresh(self):
        """ρ, c, G and the E_i at the current state (every Newton iteration)."""
        t0 = time.perf_counter()
        self.rho_q.interpolate(self.rho_expr)
        self.c_q.interpolate(self.c_expr)
        self.gs_q.x.array[:] = self.c_q.x.array
        self.c_q.x.petsc_vec.pointwiseDivide(self.c_q.x.petsc_vec, self.measure)
        for A, a in [(self.G, self.aG)] + list(zip(self.E, self.aE, strict=True)):
            A.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(A, a)
            A.assemble()
        self.refresh_s += time.perf_counter() - t0

    def setup_pc(self):
        t0 = time.perf_counter()
        for P, a, rows, ksp in zip(self.P, self.aP, self.rows, self.lu, strict=True):
            P.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(P, a)
            P.assemble()
            P.zeroRowsColumns(rows, 1.0)
            ksp.setOperators(P)
            ksp.setUp()
        self.pc_s += time.perf_counter() - t0

    def _per_case(self, x, y, apply):
        xa, ya = x.array_r.reshape(-1, self.K, self.d), y.array.reshape(-1, self.K, self.d)
        for i in range(self.K):
            self.xw[i].array[:] = xa[:, i, :].ravel()
            apply(i, self.xw[i], self.yw[i])
            ya[:, i, :] = self.yw[i].array_r.reshape(-1, self.d)

    def mult(self, mat, x, y):
        x.copy(self.xz)
        self.xz.array[self.fixed] = 0.0
        self._per_case(self.xz, y, lambda i, a, b: self.E[i].mult(a, b))
        self.G.mult(self.xz, self.q)
        self.q.pointwiseMult(self.q, self.c_q.x.petsc_vec)
        self.G.multTransposeAdd(self.q, y, y)
        y.array[self.fixed] = x.array_r[self.fixed]
        self.actions += 1

    def apply(self, pc, x, y):
        self._per_case(x, y, lambda i, a, b: self.lu[i].solve(a, b))


def _ms(fn, n: int) -> float:
    fn()
    comm.Barrier()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    comm.Barrier()
    return (time.perf_counter() - t0) / n * 1e3


class _Case:
    """A case's mechanics with its weight as a form coefficient (the model's weights are fem.Constants)."""

    def __init__(self, mechanics, weight):
        self.grad_u, self.weight = mechanics.grad_u, weight


def run_mode(mode: str, mesh_size: float) -> dict:
    K = 1 if mode == "k1" else 3
    spec = {"bone": "humerus", "K": K, "mesh_size": mesh_size, "linear": "auto", "load_steps": 2,
            "hold_steps": 2}
    sim = Simulation(cases_scene(spec), None, comm)
    s = sim.solver
    out = {"mode": mode, "dofs": s.b.getSize()}
    if mode in ("factored", "factored_pc", "check"):
        op = Factored(sim)
        if mode == "check":
            sim.run()
            s._copy_in(s.x)
            s.form_residual(s.snes, s.x, s.b)  # the local iterate as the Jacobian callback sees it
            s.A.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(s.A, s.J_form, bcs=s.bcs)
            s.A.assemble()
            op.refresh()
            x, y = s.b.duplicate(), s.b.duplicate()
            x.setRandom()
            s.A.mult(x, y)
            for name, apply in (("factored", op.mult), ("action", s.action.mult)):
                z = s.b.duplicate()
                apply(None, x, z)
                z.axpy(-1.0, y)
                out[f"relative_difference_{name}"] = z.norm() / y.norm()

            def coupling():
                op.G.mult(x, op.q)
                op.q.pointwiseMult(op.q, op.c_q.x.petsc_vec)
                op.G.multTransposeAdd(op.q, y, y)

            def assembled():
                s.A.zeroEntries()
                dolfinx.fem.petsc.assemble_matrix(s.A, s.J_form, bcs=s.bcs)
                s.A.assemble()

            for name, fn, n in (("action", lambda: s.action.mult(None, x, y), 100),
                                ("factored", lambda: op.mult(None, x, y), 100), ("coupling", coupling, 100),
                                ("refresh", op.refresh, 10), ("coupled_assembly", assembled, 10)):
                out[f"{name}_ms"] = _ms(fn, n)
            return out
        s.action.close()
        s.action = op
        if mode == "factored":
            assembled = s.form_jacobian

            def form_jacobian(snes, x, A, P):
                assembled(snes, x, A, P)  # the coupled matrix at fresh set-ups (the block Jacobi's)
                op.refresh()
        else:
            def form_jacobian(snes, x, A, P):
                s._copy_in(x)
                s.linearisations += 1
                fresh = s._choose_preconditioner()
                op.refresh()
                if fresh:
                    op.setup_pc()
            pc = s.snes.getKSP().getPC()
            pc.setType(PETSc.PC.Type.PYTHON)
            pc.setPythonContext(op)
            s._options = {k: v for k, v in s._options.items() if not k.startswith(("pc_", "fieldsplit_"))}
            s.fields = []
        s.snes.setJacobian(form_jacobian, op.mat, s.A)
    t0 = time.perf_counter()
    summary = sim.run()
    out["run_s"] = time.perf_counter() - t0
    out["newton"] = [st["newton_iterations"] for st in summary["steps"]]
    out["krylov"] = sum(st["linear_iterations"] for st in summary["steps"])
    out["mean_density"] = summary["steps"][-1]["density"]["mean"]
    if mode.startswith("factored"):
        out["refresh_s"], out["pc_setup_s"] = op.refresh_s, op.pc_s
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("modes", help="comma-separated: k1, action, factored, factored_pc, check")
    p.add_argument("--reps", type=int, default=1)
    p.add_argument("--mesh-size", type=float, default=HUMERUS_MESH)
    args = p.parse_args()
    best = {}
    for _ in range(args.reps):
        for mode in args.modes.split(","):
            out = run_mode(mode, args.mesh_size)
            if comm.rank == 0:
                print(json.dumps(out), flush=True)
            if "run_s" in out:
                best[mode] = min(best.get(mode, np.inf), out["run_s"])
    if comm.rank == 0 and "k1" in best:
        print(json.dumps({m: {"best_s": t, "cost": t / (3 * best["k1"])} for m, t in best.items()}))


if __name__ == "__main__":
    main()
