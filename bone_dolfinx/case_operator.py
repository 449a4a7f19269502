"""K load cases: the tangent as blockdiag(E_i) + Gᵀ diag(c) G, with one factorisation for every case
(solver.operator = "factored"; issue 27, item 3).

Why: with K cases the consistent tangent (models/tangent.py) couples the cases only through ρ, and that
coupling is rank one per quadrature point (p = 1):

    J = blockdiag(E_i) + Gᵀ diag(c) G,   G[q, ·] = |Ω_q| Σ_i w_i P_i(x_q) : Grad φ(x_q),
    c_q = (d s(ρ/ρ*)^n/dρ) (∂ρ/∂ψ̄) / |Ω_q|     (|Ω_q|: quadrature weight × det J at point q)

E_i is case i's elastic tangent at ρ, assembled on one case's own d-vector space W (in the blocked space its
pattern would have K² times the nonzeros); G is a bilinear form whose test space is the density's quadrature
space. Applying J is then K small MatMults and two with G (0.3–0.4 ms on the 4k-per-case humerus against
5.8 ms for the tangent action, tangent_action.py). The preconditioner is one MUMPS factorisation of the mean
of the cases' diagonal blocks (E_i + C_ii, from quadrature coefficients), applied to the K cases as K
right-hand sides of one solve: K separate factorisations cost ~1.6× per solve once they no longer share the
cache, and the coupled matrix is never assembled. GMRES then needs about twice block Jacobi's Krylov
iterations (351 against 168), each far cheaper (docs/benchmarks.md, "The factored operator"). If a case fixes
dofs of its own, the mean block would fix them in every case: then each case's block is factorised on its
own; so it is too where GMRES fails on the shared one (cases too unlike for their mean: the 2-D femur's),
from then on.

Refreshed at every Newton iteration (the operator must be the exact tangent): ρ and c at the quadrature
points, G and the E_i; the factorisation only at a fresh preconditioner (solver.reuse_preconditioner).
Dirichlet rows as dolfinx's assemble_matrix(J, bcs) gives them (identity rows, zero columns). Not for the
power mean (p ≠ 1: the coupling is not symmetric), springs or loads that depend on u (their tangent would
be missing): Model.factored_tangent() says why, and the scene is refused.
"""

import time

from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem as fem
import dolfinx.fem.petsc
import numpy as np
import ufl

__all__ = ["CaseOperator"]


def _elastic(t, rho, i: int, test, trial):
    """w_i s(ρ/ρ*)^n ∂P/∂F(F_i)[Grad δw] : Grad v on one case's space, ρ a quadrature coefficient."""
    a, b, k, n = ufl.indices(4)
    F = ufl.variable(ufl.Identity(t.dim) + t.grad_u[i])
    P = t.elastic_weight(rho) * ufl.diff(t.energy_of_F(F), F)
    return t.weights[i] * ufl.diff(P, F)[a, b, k, n] * ufl.grad(trial)[k, n] * ufl.grad(test)[a, b]


def _mumps(comm):
    ksp = PETSc.KSP().create(comm)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")
    return ksp


class CaseOperator:
    """The operator (`mat`, a MATPYTHON shell) and the preconditioner (`apply`, a PCPYTHON context)."""

    def __init__(self, t, bcs, shared: bool | None = None):
        """`t`: models.tangent.FactoredTangent (Model.factored_tangent()); `shared`: one factorisation for all
        cases (None: where every case fixes the same dofs; False: one per case, as the benchmarks compare)."""
        d, K, comm, V = t.dim, len(t.weights), t.mesh.comm, t.V
        self.K, self.d = K, d
        self.W = W = fem.functionspace(t.mesh, ("Lagrange", t.degree, (d,)))
        # one node numbering: case i's part of a blocked vector is a strided view of it
        if not (np.array_equal(W.dofmap.list, V.dofmap.list)
                and W.dofmap.index_map.local_range == V.dofmap.index_map.local_range):
            raise RuntimeError("the case space and the blocked space number their nodes differently")
        self._quadrature(t)
        self._coupling_matrix(t)
        self._case_matrices(t, bcs, shared)
        owned = [bc.dof_indices() for bc in bcs]  # (local dofs, how many are owned)
        self.fixed = np.unique(np.concatenate([dofs[:n] for dofs, n in owned] + [np.zeros(0, np.int32)]))
        self._vectors(comm, V)
        self.actions = 0  # operator applications (the benchmarks report them)
        self.refresh_s = 0.0

    # --- 1. what the forms need ---------------------------------------------------------------------------
    def _quadrature(self, m):
        """ρ and c at the quadrature points, and |Ω_q|."""
        pts = m.Q.element.interpolation_points()
        # ρ and g' ∂ρ/∂ψ̄ (form coefficients, per unit volume) and c (per quadrature point, for G's product)
        self.rho, self.gc, self.c = fem.Function(m.Q), fem.Function(m.Q), fem.Function(m.Q)
        self._rho_expr = fem.Expression(m.rho, pts)
        r = ufl.variable(m.rho)
        # ∂ρ/∂ψ_0 = w_0 ∂ρ/∂ψ̄ for the linear mean (p = 1)
        c = ufl.diff(m.elastic_weight(r), r) * ufl.diff(m.rho, m.psi) / m.weights[0]
        self._c_expr = fem.Expression(c, pts)
        tau = ufl.TestFunction(m.Q)
        self.measure = dolfinx.fem.petsc.assemble_vector(fem.form(tau * m.dx))
        self.measure.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)

    def _coupling_matrix(self, m):
        """G: the quadrature space × the blocked displacements."""
        tau, du = ufl.TestFunction(m.Q), ufl.TrialFunction(m.V)
        grads = m.trial_gradients(du)
        f = sum(w * ufl.inner(P, g) for w, P, g in zip(m.weights, m.stress, grads, strict=True))
        self._G_form = fem.form(tau * f * m.dx)
        self.G = dolfinx.fem.petsc.create_matrix(self._G_form)

    def _case_matrices(self, m, bcs, shared):
        """E_i on W (the operator) and the preconditioner's matrices on W: the mean of the cases' diagonal
        blocks E_i + C_ii if every case fixes the same dofs (one factorisation), else each block."""
        v, w = ufl.TestFunction(self.W), ufl.TrialFunction(self.W)
        elastic = [_elastic(m, self.rho, i, v, w) for i in range(self.K)]
        self._E_forms = [fem.form(e * m.dx) for e in elastic]
        self.E = [dolfinx.fem.petsc.create_matrix(f) for f in self._E_forms]
        blocks = [e + self.gc * wt * ufl.inner(P, ufl.grad(v)) * wt * ufl.inner(P, ufl.grad(w))
                  for e, P, wt in zip(elastic, m.stress, m.weights, strict=True)]
        self._blocks, self._case_rows, self._dx, self._comm = blocks, self._fixed_rows(bcs), m.dx, m.mesh.comm
        rows = self._case_rows
        same = self._comm.allreduce(all(np.array_equal(r, rows[0]) for r in rows), op=MPI.LAND)
        self.P, self.lu = [], []
        self._factorisations(same if shared is None else (shared and same))

    def _factorisations(self, shared: bool) -> None:
        """The preconditioner's matrices: the mean block for all cases (shared), else one per case."""
        for A in self.P + self.lu:
            A.destroy()
        self.shared = shared
        if shared:
            self._P_forms, self._rows = [fem.form(sum(self._blocks) / self.K * self._dx)], self._case_rows[:1]
        else:  # a case with fixes of its own: the mean block would fix its dofs in every case
            self._P_forms, self._rows = [fem.form(b * self._dx) for b in self._blocks], self._case_rows
        self.P = [dolfinx.fem.petsc.create_matrix(f) for f in self._P_forms]
        self.lu = [_mumps(self._comm) for _ in self.P]

    def unshare(self) -> None:
        """One factorisation per case from now on (the shared one failed: cases too unlike for their mean,
        as on the 2-D femur); the next solve needs a fresh preconditioner."""
        self._factorisations(False)

    def _fixed_rows(self, bcs):
        """Each case's fixed dofs as global rows of W."""
        Kd, d = self.K * self.d, self.d
        imap = self.W.dofmap.index_map
        offset, owned = imap.local_range[0] * d, imap.size_local * d
        rows = [[np.zeros(0, np.int64)] for _ in range(self.K)]
        for bc in bcs:
            dofs, n = bc.dof_indices()
            node, comp = np.divmod(dofs[:n].astype(np.int64), Kd)
            case, local = comp // d, node * d + comp % d
            for i in range(self.K):
                mine = local[(case == i) & (local < owned)]
                rows[i].append(offset + mine)
        return [np.unique(np.concatenate(r)).astype(PETSc.IntType) for r in rows]

    def _vectors(self, comm, V):
        self.q = self.G.createVecLeft()
        self.xz = self.G.createVecRight()  # the direction with its fixed dofs zeroed (mult's work vector)
        self.xw, self.yw = self.E[0].createVecRight(), self.E[0].createVecLeft()
        n = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
        N = V.dofmap.index_map.size_global * V.dofmap.index_map_bs
        nw = self.W.dofmap.index_map.size_local * self.d
        self.B = PETSc.Mat().createDense(((nw, None), (self.K, self.K)), comm=comm)
        self.B.setUp()
        self.B.assemble()
        self.X = self.B.duplicate()
        self.mat = PETSc.Mat().createPython(((n, N), (n, N)), context=self, comm=comm)
        self.mat.setUp()

    # --- 2. every Newton iteration, and at a fresh preconditioner ------------------------------------------
    def refresh(self) -> None:
        """ρ, c, G and the E_i at the current state (after the residual callback's local step)."""
        t0 = time.perf_counter()
        self.rho.interpolate(self._rho_expr)
        self.gc.interpolate(self._c_expr)  # g' ∂ρ/∂ψ̄: the preconditioner's coefficient
        self.c.x.petsc_vec.pointwiseDivide(self.gc.x.petsc_vec, self.measure)  # c = g' ∂ρ/∂ψ̄ / |Ω_q|
        for A, a in [(self.G, self._G_form)] + list(zip(self.E, self._E_forms, strict=True)):
            A.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(A, a)
            A.assemble()
        self.refresh_s += time.perf_counter() - t0

    def setup_preconditioner(self) -> None:
        """The preconditioner's blocks at the current state, factorised."""
        for P, a, rows, ksp in zip(self.P, self._P_forms, self._rows, self.lu, strict=True):
            P.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(P, a)
            P.assemble()
            P.zeroRowsColumns(rows, 1.0)
            ksp.setOperators(P)
            ksp.setUp()

    # --- 3. the Krylov method's calls -----------------------------------------------------------------------
    def mult(self, mat, x, y):
        """y = J x (the fixed dofs: identity rows, zero columns)."""
        K, d, xz = self.K, self.d, self.xz
        x.copy(xz)
        xz.array[self.fixed] = 0.0
        xa, ya = xz.array_r.reshape(-1, K, d), y.array.reshape(-1, K, d)
        for i in range(K):
            self.xw.array[:] = xa[:, i, :].ravel()
            self.E[i].mult(self.xw, self.yw)
            ya[:, i, :] = self.yw.array_r.reshape(-1, d)
        self.G.mult(xz, self.q)
        self.q.pointwiseMult(self.q, self.c.x.petsc_vec)
        self.G.multTransposeAdd(self.q, y, y)
        y.array[self.fixed] = x.array_r[self.fixed]
        self.actions += 1

    def apply(self, pc, x, y):
        """The preconditioner: one MUMPS solve with the K cases as right-hand sides (shared), or one solve
        per case."""
        K, d = self.K, self.d
        xa, ya = x.array_r.reshape(-1, K, d), y.array.reshape(-1, K, d)
        if not self.shared:
            for i in range(K):
                self.xw.array[:] = xa[:, i, :].ravel()
                self.lu[i].solve(self.xw, self.yw)
                ya[:, i, :] = self.yw.array_r.reshape(-1, d)
            return
        B = self.B.getDenseArray()
        for i in range(K):
            B[:, i] = xa[:, i, :].ravel()
        self.lu[0].getPC().getFactorMatrix().matSolve(self.B, self.X)
        X = self.X.getDenseArray()
        for i in range(K):
            ya[:, i, :] = X[:, i].reshape(-1, d)

    def close(self) -> None:
        for A in [self.G, self.B, self.X, self.mat, *self.E, *self.P, *self.lu]:
            A.destroy()
        for v in (self.q, self.xz, self.xw, self.yw, self.measure):
            v.destroy()
