"""Density growth with the density at the quadrature points of dx (the paper's model, no mass flux), under
K ≥ 1 load cases: a single load is the case K = 1.

The displacements are the only global unknown: for K = 1 one Lagrange field u (a scalar in 1-D), for K ≥ 2
one blocked field w of K·d components, u_i = (w[i·d], …, w[i·d + d − 1]). ρ_n is the last converged density,
ρ_k the current local iterate; the ρ that enters the forms is the UFL expression of one local Newton step
from ρ_k (density.DensityLaw.local_step), so the tangent through it contains dρ/dF (the paper's eq. 4). The
SNES residual callback performs that step at every quadrature point at once (one fem.Expression, built once).

The density sees the cases only through the stimulus ψ̄ that replaces ψ_neo in the density law,

    K = 1:            ψ̄ = ψ_neo(F)
    p = 1 (default):  ψ̄ = Σ w_i ψ_neo(F_i)          the cycle-weighted mean of the cases' energies
    p > 1:            ψ̄ = (Σ w_i ψ_neo(F_i)^p)^(1/p) the power mean (density.case_exponent = p)

with the weights w_i (cycles per day) normalised to Σ w_i = 1. The linear mean is the multiple-load-case
strain-energy stimulus of Weinans, Huiskes & Grootenboer (1992) and of Kuhl's open-system models; the power
mean is Carter's daily stress stimulus ψ_b = (Σ n_i σ̄_i^m)^(1/m) (Carter, Fyhrie & Whalen 1987; Beaupré, Orr
& Carter 1990; Jacobs et al. 1995, m ≈ 4) written in energies: with σ̄ = √(2 E U), σ̄^m ∝ U^(m/2), so
p = m/2. Case i's equations are multiplied by w_i, which leaves their roots alone and makes the tangent
symmetric for p = 1 (the coupling block (i, j) is ∝ w_i P_i ⊗ w_j P_j). See docs/load_cases.md.

Each case's mechanics (loads, springs, fixes) comes from models/mechanics.py; how u and ρ are coupled in a
step from models/coupling.py.
"""

from petsc4py import PETSc

import dolfinx.fem as fem
import numpy as np
import ufl

from bone_dolfinx.cortical import CorticalShell
from bone_dolfinx.material import NeoHooke, jacobian_minus_one, plate_lame
from bone_dolfinx.models.base import ModelBase
from bone_dolfinx.models.coupling import Coupling
from bone_dolfinx.models.local import LocalDensity
from bone_dolfinx.models.mechanics import build_case, scene_cases
from bone_dolfinx.models.tangent import FactoredTangent, TangentCase, consistent_tangent
from bone_dolfinx.nullspace import rigid_body_modes
from bone_dolfinx.side_plate import side_plate_factor

__all__ = ["QuadratureModel", "case_stimulus"]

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


class QuadratureModel(LocalDensity, ModelBase):
    """u (K = 1) or K blocked displacements; ρ at the quadrature points, one local Newton step in the
    forms."""

    nodal_density = None

    def __init__(self, geometry, scene):
        ModelBase.__init__(self, geometry, scene)
        d, cases = self.dim, scene_cases(scene)
        K = self.K = len(cases)
        self.coupling = Coupling.of(scene.solver)
        self.p = float(scene.density.case_exponent)
        self.symmetric = K == 1 or self.p == 1.0
        shape = () if (K == 1 and d == 1) else ((d,) if K == 1 else (K * d,))
        self.V = fem.functionspace(self.mesh, ("Lagrange", scene.mesh.degree, shape))
        self.unknown = fem.Function(self.V, name="displacement" if K == 1 else "displacements")
        self.displacement = self.unknown if K == 1 else None  # K ≥ 2: one per case (load_cases)
        self.rho_n = fem.Function(self.Q, name="density_previous")
        self.rho_k = fem.Function(self.Q, name="density")
        lmbda, mu = plate_lame(scene.material, d)
        self.lmbda, self.mu = self.constant(lmbda), self.constant(mu)
        self.neo = NeoHooke(self.lmbda, self.mu)
        self.plate = side_plate_factor(self.mesh, scene.material)  # 1, or s(X) with a side plate
        self.psi_star = None
        if scene.density.reference_case is not None:  # site-specific homeostasis: ψ*(X), filled below
            self.psi_star = self.law.stimulus = fem.Function(self.Q, name="homeostatic_stimulus")
        self.mechanics = self._cases(cases)
        self.weights = [c.weight for c in self.mechanics] if K == 1 else \
            [self.constant(c.weight) for c in self.mechanics]
        self.loads = [ld for c in self.mechanics for ld in c.loads]
        self.bcs = [bc for c in self.mechanics for bc in c.bcs]
        # what the density law sees: ψ_neo of the one case, or the cases' stimulus ψ̄
        self.psi_neo = self.mechanics[0].psi if K == 1 else \
            case_stimulus([c.psi for c in self.mechanics], self.weights, self.p)
        self.shell = CorticalShell(geometry, scene.density.cortical) if scene.density.cortical else None
        self.rho = self._local_step()
        if self.shell is not None:  # density.cortical: ρ = ρ_n in a frozen shell (its tangent: zero)
            self.rho = self.shell.freeze(self.rho, self.rho_n)
        J = [1 + jacobian_minus_one(c.H) for c in self.mechanics]
        self.J = J[0]
        for j in J[1:]:
            self.J = ufl.min_value(self.J, j)
        self._forms()
        self.build_local_density(scene)
        self.case_outputs()
        if self.psi_star is not None:
            from bone_dolfinx.models.homeostasis import reference_stimulus

            names = [c.name for c in cases]
            reference_stimulus(self, cases[names.index(scene.density.reference_case)], self.psi_star)

    def _cases(self, cases) -> list:
        """Each case's mechanics (models/mechanics.py) on its part of the unknown."""
        d, v = self.dim, ufl.TestFunction(self.V)
        if self.K == 1:
            return [build_case(self, 0, cases[0], self.unknown, v,
                               lambda c: self.V if d == 1 else self.V.sub(c))]
        return [build_case(self, i, case, _block(self.unknown, i, d), _block(v, i, d),
                           lambda c, i=i: self.V.sub(i * d + c),
                           gradients=(_block_gradient(self.unknown, i, d), _block_gradient(v, i, d)))
                for i, case in enumerate(cases)]

    def _local_step(self):
        """The ρ in the forms: one local Newton step from ρ_k (m > n: r is monotone, the plain clipped step;
        m ≤ n with allow_unstable: the bracketed, safeguarded step; density.DensityLaw / HuiskesLaw).
        solver.coupling = "explicit": the forward-Euler update clip(ρ_n + Δt·source(ρ_n, ψ̄)) at the new u."""
        if self.coupling.explicit:
            return self.law.clip(self.rho_n + self.dt * self.law.source(self.rho_n, self.psi_neo))
        return self.law.local_step(self.rho_k, self.rho_n, self.psi_neo)

    # --- the residual, one term each ---------------------------------------------------------------------
    def _weighted(self, terms):
        """Σ w_i term_i over the cases (the one term for K = 1)."""
        if self.K == 1:
            return terms[0]
        return sum(w * t for w, t in zip(self.weights, terms, strict=True))

    def elastic_weight(self, rho):
        """s (ρ/ρ*)^n: the weight of the elastic energy and stress (s the side plate's factor, side_plate.py,
        else 1): the one definition the residual, the tangent, the stress and the reference state use."""
        return self.plate * self.law.weight(rho)

    def internal_work(self, rho):
        """Σ_i w_i ∫ s (ρ/ρ*)^n P_i : Grad v_i dx."""
        if self.K == 1:
            c = self.mechanics[0]
            return ufl.inner(self.elastic_weight(rho) * c.P_neo, c.test_gradient) * self.dx
        inner = self._weighted([ufl.inner(c.P_neo, c.test_gradient) for c in self.mechanics])
        return self.elastic_weight(rho) * inner * self.dx

    def _forms(self) -> None:
        """Residual: internal work − external work + springs, and its tangent."""
        self.external = self._weighted([c.external for c in self.mechanics])
        springs = self._weighted([c.springs for c in self.mechanics]) if self.scene.spring else 0
        coupled = self.coupling.coupled_tangent
        internal = self.internal_work(self.rho_k if self.coupling.staggered else self.rho)
        self.residual = internal - self.external + springs
        rest = springs - self.external
        du = ufl.TrialFunction(self.V)
        tangent = [TangentCase(w, ufl.variable(c.F if self.K == 1 else ufl.Identity(self.dim) + c.grad_u),
                               c.P_neo, c.psi, c.test_gradient, self._trial_gradient(du, i))
                   for i, (w, c) in enumerate(zip(self.weights, self.mechanics, strict=True))]
        # the consistent tangent contains dρ/dF_i (eq. 4); "frozen": ρ fixed at ρ_k, the inconsistent tangent
        # kept to show what consistency buys; staggered: ρ = ρ_k is a coefficient
        self.jacobian = consistent_tangent(self.elastic_weight, self.neo, self.rho if coupled else self.rho_k,
                                           tangent, self.unknown, du, self.Q, self.dx, coupled=coupled,
                                           rest=rest)

    def _trial_gradient(self, du, i: int):
        d = self.dim
        return ufl.as_matrix([[du.dx(0)]]) if (self.K == 1 and d == 1) else \
            (ufl.grad(du) if self.K == 1 else _block_gradient(du, i, d))

    def stress(self, i: int):
        """P_i = s (ρ/ρ*)^n ∂ψ_neo/∂F_i at the current state (UFL), for the metrics."""
        return self.elastic_weight(self.rho_k) * self.mechanics[i].P_neo

    def factored_tangent(self):
        """The parts of the factored K-case tangent (case_operator.py), or why it would not be the tangent."""
        if self.K < 2:
            return "K ≥ 2 load cases ([[load_case]])"
        if self.p != 1.0:
            return "density.case_exponent = 1 (the power mean's coupling is not symmetric)"
        if not self.coupling.coupled_tangent:
            return "the monolithic coupling with the consistent tangent"
        if self.scene.spring:
            return "no [[spring]] (their tangent is not in the factored operator)"
        if self.shell is not None:
            return "no density.cortical shell"
        if isinstance(self.external, ufl.Form) and self.unknown in self.external.coefficients():
            return "loads that do not depend on the displacement"
        return FactoredTangent(
            mesh=self.mesh, dim=self.dim, degree=self.scene.mesh.degree, V=self.V, Q=self.Q, dx=self.dx,
            rho=self.rho, psi=self.mechanics[0].psi, weights=self.weights,
            grad_u=[c.grad_u for c in self.mechanics], stress=[c.P_neo for c in self.mechanics],
            trial_gradients=lambda du: [self._trial_gradient(du, i) for i in range(self.K)],
            elastic_weight=self.elastic_weight, energy_of_F=self.neo.energy_of_F)

    def near_nullspace(self):
        return None if self.dim == 1 else rigid_body_modes(self.V, blocks=self.K, dim=self.dim)

    def field_splits(self):
        """K ≥ 2: [(case name, IS of its owned global rows, None)], one block per case, for a block-Jacobi
        (additive fieldsplit) preconditioner that leaves the cases' coupling through ρ to the Krylov method
        (solver_plan with case blocks); None for K = 1."""
        if self.K == 1:
            return None
        imap, bs, d = self.V.dofmap.index_map, self.V.dofmap.index_map_bs, self.dim
        nodes = np.arange(imap.local_range[0], imap.local_range[1], dtype=np.int64)[:, None] * bs
        return [(f"case{i}", PETSc.IS().createGeneral((nodes + i * d + np.arange(d)).ravel()
                                                      .astype(PETSc.IntType), comm=self.comm), None)
                for i in range(self.K)]
