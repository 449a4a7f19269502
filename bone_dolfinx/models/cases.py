"""K load cases on one bone (issue 13): one displacement field per case, one quadrature density for all.

The unknown is one blocked Lagrange function w with K·d components, u_i = (w[i·d], …, w[i·d + d − 1]). The
density sees the cases only through the stimulus ψ̄ that replaces ψ_neo in the density law,

    p = 1 (default):  ψ̄ = Σ w_i ψ_neo(F_i)          the cycle-weighted mean of the cases' energies
    p > 1:            ψ̄ = (Σ w_i ψ_neo(F_i)^p)^(1/p) the power mean (density.case_exponent = p)

with the weights w_i (cycles per day) normalised to Σ w_i = 1. The linear mean is the multiple-load-case
strain-energy stimulus of Weinans, Huiskes & Grootenboer (1992) and of Kuhl's open-system models; the power
mean is Carter's daily stress stimulus ψ_b = (Σ n_i σ̄_i^m)^(1/m) (Carter, Fyhrie & Whalen 1987; Beaupré, Orr
& Carter 1990; Jacobs et al. 1995, m ≈ 4) written in energies: with σ̄ = √(2 E U), σ̄^m ∝ U^(m/2), so
p = m/2 (the normalisation of the weights only rescales ψ*). See docs/load_cases.md.

ψ̄ enters the one local Newton step of the density (as in quadrature.py), so ufl.derivative of the residual
gives the consistent tangent with dρ/dF_i for every case: one monolithic SNES couples all cases through ρ.
Case i's equations are multiplied by w_i, which leaves their roots alone and makes the tangent symmetric
for p = 1 (the coupling block (i, j) is ∝ w_i P_i ⊗ w_j P_j): CG + GAMG with the 3K (2-D) / 6K (3-D) rigid-
body modes of all cases. The load factor scales every case's loads together.
"""

from petsc4py import PETSc

import dolfinx.fem as fem
import numpy as np
import ufl

from bone_dolfinx import compat
from bone_dolfinx.errors import SceneError
from bone_dolfinx.loading import boundary_loads, external_work
from bone_dolfinx.material import NeoHooke, jacobian_minus_one, plate_lame
from bone_dolfinx.models.base import ModelBase
from bone_dolfinx.models.quadrature import QuadratureModel
from bone_dolfinx.models.tangent import TangentCase, consistent_tangent
from bone_dolfinx.output import CellAverage
from bone_dolfinx.solver import rigid_body_modes

__all__ = ["CaseModel", "case_stimulus", "case_rigid_body_modes"]

_FLOOR = 1e-300  # keeps s^(1/p) differentiable at s = 0 (the unloaded first Newton iterate)


def case_stimulus(psi, weights, p: float):
    """Σ w_i ψ_i (p = 1) or (Σ w_i max(ψ_i, 0)^p)^(1/p)."""
    if p == 1.0:
        return sum(w * s for w, s in zip(weights, psi, strict=True))
    total = sum(w * ufl.max_value(s, 0.0) ** p for w, s in zip(weights, psi, strict=True))
    return ufl.max_value(total, _FLOOR) ** (1.0 / p)


def _block(f, i: int, d: int):
    """Case i's part of the blocked function (or test/trial function) f: a scalar in 1-D, else a d-vector."""
    return f[i] if d == 1 else ufl.as_vector([f[i * d + a] for a in range(d)])


def _block_gradient(f, i: int, d: int):
    return ufl.as_matrix([[f[i * d + a].dx(b) for b in range(d)] for a in range(d)])


def case_rigid_body_modes(V, K: int, d: int) -> PETSc.NullSpace | None:
    """The translations and rotations of every case (3K in 2-D, 6K in 3-D), orthonormalised."""
    return None if d == 1 else rigid_body_modes(V, blocks=K, dim=d)


class CaseModel(QuadratureModel):
    """QuadratureModel with K displacement fields (Scene.cases) and the stimulus ψ̄ of all of them."""

    nodal_density = None
    displacement = None  # K of them: case_displacements()

    def __init__(self, geometry, scene):
        # QuadratureModel.__init__ builds one case: only ModelBase's set-up is shared, the rest is here.
        ModelBase.__init__(self, geometry, scene)
        d, self.cases = self.dim, scene.cases
        K = self.K = len(self.cases)
        self.p = float(scene.density.case_exponent)
        self.symmetric = self.p == 1.0
        self.V = fem.functionspace(self.mesh, ("Lagrange", scene.mesh.degree, (K * d,)))
        self.w = self.unknown = fem.Function(self.V, name="displacements")
        self.rho_n = fem.Function(self.Q, name="density_previous")
        self.rho_k = fem.Function(self.Q, name="density")
        lmbda, mu = plate_lame(scene.material, d)
        self.lmbda, self.mu = self.constant(lmbda), self.constant(mu)
        self.weights = [self.constant(c.weight) for c in self.cases]
        self.psi_star = None
        self.shell = None  # no cortical shell with load cases (the scene refuses the combination)
        if scene.density.reference_case is not None:  # site-specific homeostasis: ψ*(X), filled in _finish
            self.psi_star = self.law.stimulus = fem.Function(self.Q, name="homeostatic_stimulus")
        H = [ufl.variable(_block_gradient(self.w, i, d)) for i in range(K)]
        neo = self.neo = NeoHooke(self.lmbda, self.mu)
        self.psi_cases = [ufl.variable(neo.energy(h)) for h in H]  # variables: the tangent takes ∂ρ/∂ψ_i
        self.psi_neo = case_stimulus(self.psi_cases, self.weights, self.p)  # what the density law sees
        self.rho = self._local_step()
        self._P_cases = [ufl.diff(s, h) for s, h in zip(self.psi_cases, H, strict=True)]
        J = [1 + jacobian_minus_one(h) for h in H]
        self.J = J[0]
        for j in J[1:]:
            self.J = ufl.min_value(self.J, j)
        self._case_forms()
        self.bcs = self._case_bcs()
        self._finish(scene)

    def _finish(self, scene) -> None:
        """What QuadratureModel.__init__ does after its forms: the local step Expression, checks, ρ₀."""
        points = compat.interpolation_points(self.Q)
        self.rho_step = fem.Expression(self.rho, points)
        self.mass_form = fem.form(self.rho_k * self.dx)
        self.jacobian_determinant(self.J)
        r, scale = self.law.complementarity(self.rho_k, self.rho_n, self.psi_neo)
        self._check = [(fem.Expression(e, points), fem.Function(self.Q)) for e in (r, scale)]
        self.staggered = scene.solver.coupling == "staggered"
        self.before_residual = None if self.staggered else self.local_newton_step
        self.set_initial_density(scene.density.initial)
        self._outputs()
        if self.psi_star is not None:
            from bone_dolfinx.models.homeostasis import reference_stimulus

            names = [c.name for c in self.cases]
            reference_stimulus(self, names.index(scene.density.reference_case), self.psi_star)

    def _case_loads(self, i: int, case):
        try:
            return boundary_loads(case.loads, self.geometry, self.ds, self.comm, self.time,
                                  self.scene.material.thickness)
        except SceneError as e:
            if not self.scene.load_case:
                raise
            raise SceneError(str(e).replace("'load[", f"'load_case[{i}].load[")) from None

    def _case_forms(self) -> None:
        """Σ_i w_i [∫ (ρ/ρ*)^n P_i : Grad v_i dx − external work of case i], and its Jacobian."""
        d, v = self.dim, ufl.TestFunction(self.V)
        self.case_loads = [self._case_loads(i, c) for i, c in enumerate(self.cases)]
        self.loads = [ld for loads in self.case_loads for ld in loads]
        external = [external_work(loads, self.load_factor, _block(v, i, d), self.ds, self.mesh)
                    for i, loads in enumerate(self.case_loads)]
        self.external = sum(w * e for w, e in zip(self.weights, external, strict=True))

        def residual(rho):
            inner = sum(w * ufl.inner(P, _block_gradient(v, i, d)) for i, (w, P) in
                        enumerate(zip(self.weights, self._P_cases, strict=True)))
            return self.law.weight(rho) * inner * self.dx - self.external

        sol = self.scene.solver
        staggered = sol.coupling == "staggered"
        self.residual = residual(self.rho_k if staggered else self.rho)
        dw = ufl.TrialFunction(self.V)
        tangent = [TangentCase(w, ufl.variable(ufl.Identity(d) + _block_gradient(self.w, i, d)), P, psi,
                               _block_gradient(v, i, d), _block_gradient(dw, i, d))
                   for i, (w, P, psi) in enumerate(zip(self.weights, self._P_cases, self.psi_cases,
                                                       strict=True))]
        coupled = not staggered and sol.tangent == "consistent"  # dρ/dF_i of every case
        self.jacobian = consistent_tangent(self.law, self.neo, self.rho if coupled else self.rho_k, tangent,
                                           self.w, dw, self.Q, self.dx, coupled=coupled, rest=-self.external)

    def _case_bcs(self) -> list:
        """Each case's fixes (the top-level [[fix]] first, then its [[load_case.fix]]) on its components."""
        bcs, top = [], len(self.scene.fix)
        for i, case in enumerate(self.cases):
            for j, fix in enumerate(case.fix):
                where = f"fix[{j}].on" if j < top else f"load_case[{i}].fix[{j - top}].on"
                facets = self.region_facets(fix.on, where)
                for c in fix.indices:
                    W = self.V.sub(i * self.dim + c)
                    dofs = fem.locate_dofs_topological(W, self.dim - 1, facets)
                    bcs.append(fem.dirichletbc(PETSc.ScalarType(0.0), dofs, W))
        return bcs

    def near_nullspace(self):
        return case_rigid_body_modes(self.V, self.K, self.dim)

    def field_splits(self):
        """[(case name, IS of its owned global rows, None)]: one block per case, for a block-Jacobi
        (additive fieldsplit) preconditioner that leaves the cases' coupling through ρ to the Krylov method
        (solver.default_parameters with cases > 1)."""
        imap, bs, d = self.V.dofmap.index_map, self.V.dofmap.index_map_bs, self.dim
        nodes = np.arange(imap.local_range[0], imap.local_range[1], dtype=np.int64)[:, None] * bs
        return [(f"case{i}", PETSc.IS().createGeneral((nodes + i * d + np.arange(d)).ravel()
                                                      .astype(PETSc.IntType), comm=self.comm), None)
                for i in range(self.K)]

    def case_mechanics(self, i: int):
        """(u_i, F_i, P_i) of case i in UFL at the current state (P_i = (ρ/ρ*)^n ∂ψ_neo/∂F_i), for the
        metrics (torsion per case), as QuadratureModel's displacement, F and P."""
        d = self.dim
        return (_block(self.w, i, d), ufl.Identity(d) + _block_gradient(self.w, i, d),
                self.law.weight(self.rho_k) * self._P_cases[i])

    # --- output ---------------------------------------------------------------------------------------
    def _outputs(self) -> None:
        d = self.dim
        U = fem.functionspace(self.mesh, ("Lagrange", self.scene.mesh.degree, () if d == 1 else (d,)))
        if not np.allclose(U.tabulate_dof_coordinates(), self.V.tabulate_dof_coordinates()):
            raise RuntimeError("the case displacement space does not share the nodes of the blocked space")
        self._u = [fem.Function(U, name=f"u_{c.name}") for c in self.cases]

    def case_displacements(self) -> list:
        """[(case name, its displacement Function)], refreshed from the blocked unknown."""
        d, K = self.dim, self.K
        a = self.w.x.array.reshape(-1, K * d)
        for i, u in enumerate(self._u):
            u.x.array[:] = a[:, i * d:(i + 1) * d].ravel()
        return [(c.name, u) for c, u in zip(self.cases, self._u, strict=True)]

    def case_summary(self) -> list:
        return [{"name": c.name, "weight": c.weight,
                 "loads": [{"on": ld.on, "area": ld.area, "force": [float(f) for f in ld.force]}
                           for ld in loads]} for c, loads in zip(self.cases, self.case_loads, strict=True)]

    def output_fields(self):
        """u_<case>.bp per case and density.bp (the cell average of ρ)."""
        cells = CellAverage(self.rho_k, self.dx)

        def refresh():
            self.case_displacements()
            cells.update()

        fields = [(f"u_{c.name}.bp", u) for c, u in zip(self.cases, self._u, strict=True)]
        return fields + [("density.bp", cells.out)], refresh
