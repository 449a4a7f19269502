"""Density growth with the density at the quadrature points of dx (the paper's model, no mass flux).

The displacement u is the only global unknown (a scalar in 1-D). ρ_n is the last converged density, ρ_k the
current local iterate; the ρ that enters the forms is the UFL expression of one local Newton step from ρ_k
(density.DensityLaw.newton_step), so ufl.derivative of the residual through it gives the consistent tangent
with dρ/dF (the paper's eq. 4). The SNES residual callback performs that step at every quadrature point at
once (one fem.Expression, built once).
"""

import logging

from mpi4py import MPI

import dolfinx.fem as fem
import numpy as np
import ufl

from bone_dolfinx import compat
from bone_dolfinx.cortical import CorticalShell
from bone_dolfinx.errors import SceneError
from bone_dolfinx.image import ImageDensity
from bone_dolfinx.initial import quadrature_density
from bone_dolfinx.material import NeoHooke, displacement_gradient, jacobian_minus_one, plate_lame
from bone_dolfinx.models.base import ModelBase, owned_size, test_gradient
from bone_dolfinx.models.tangent import TangentCase, consistent_tangent
from bone_dolfinx.output import CellAverage
from bone_dolfinx.scene.schema import Image, Regions, ValuesFile
from bone_dolfinx.solver import rigid_body_modes

__all__ = ["QuadratureModel"]

logger = logging.getLogger(__name__)


class QuadratureModel(ModelBase):
    symmetric = True
    nodal_density = None

    def __init__(self, geometry, scene):
        super().__init__(geometry, scene)
        d = self.dim
        self.V = fem.functionspace(self.mesh, ("Lagrange", scene.mesh.degree, () if d == 1 else (d,)))
        self.u = self.unknown = self.displacement = fem.Function(self.V, name="displacement")
        self.rho_n = fem.Function(self.Q, name="density_previous")
        self.rho_k = fem.Function(self.Q, name="density")
        lmbda, mu = plate_lame(scene.material, d)
        self.lmbda, self.mu = self.constant(lmbda), self.constant(mu)

        # Kinematics and energy, as in the paper: ψ = (ρ/ρ*)^n ψ_neo(F), P = (ρ/ρ*)^n ∂ψ_neo/∂F, with F = I +
        # H
        # and ψ_neo written in H (material.py: no cancellation at small strains).
        H = ufl.variable(displacement_gradient(self.u, d))
        self.neo = NeoHooke(self.lmbda, self.mu)
        self.psi_neo = ufl.variable(self.neo.energy(H))  # a variable: the tangent takes ∂ρ/∂ψ_neo
        self.shell = CorticalShell(geometry, scene.density.cortical) if scene.density.cortical else None
        self.rho = self._local_step()
        if self.shell is not None:  # density.cortical: ρ = ρ_n in a frozen shell (its tangent: zero)
            self.rho = self.shell.freeze(self.rho, self.rho_n)
        self._P_neo = ufl.diff(self.psi_neo, H)
        self.J = 1 + jacobian_minus_one(H)
        self.F = ufl.Identity(d) + H  # F and the stress at the current state, for the metrics (torsion)
        self.P = self.law.weight(self.rho_k) * self._P_neo
        self._forms()
        self.bcs = self.fixed_displacements(lambda c: self.V if d == 1 else self.V.sub(c))
        # One Expression, built once: a local Newton step at every quadrature point.
        self.rho_step = fem.Expression(self.rho, compat.interpolation_points(self.Q))
        self.mass_form = fem.form(self.rho_k * self.dx)
        self.jacobian_determinant(self.J)
        r, scale = self.law.complementarity(self.rho_k, self.rho_n, self.psi_neo)
        if self.shell is not None:  # a frozen shell solves ρ = ρ_n, not the law
            r = self.shell.freeze(r, 0.0)
        points = compat.interpolation_points(self.Q)
        self._check = [(fem.Expression(e, points), fem.Function(self.Q)) for e in (r, scale)]
        self.staggered = scene.solver.coupling != "monolithic"  # ρ frozen while u is solved
        self.before_residual = None if self.staggered else self.local_newton_step
        self.set_initial_density(scene.density.initial)

    def _local_step(self):
        """The ρ in the forms: one local Newton step from ρ_k (m > n: r is monotone, the plain clipped step;
        m ≤ n with allow_unstable: the bracketed, safeguarded step; density.DensityLaw / HuiskesLaw).
        solver.coupling = "explicit": the forward-Euler update clip(ρ_n + Δt·source(ρ_n, ψ_neo)) at the
        new u."""
        if self.scene.solver.coupling == "explicit":
            return self.law.clip(self.rho_n + self.dt * self.law.source(self.rho_n, self.psi_neo))
        return self.law.local_step(self.rho_k, self.rho_n, self.psi_neo)

    def _forms(self) -> None:
        """Residual ∫ (ρ/ρ*)^n P_neo : Grad v dx − external work, and its Jacobian."""
        v = ufl.TestFunction(self.V)
        gv, external = test_gradient(v, self.dim), self.external_work(v)
        springs = self.spring_work(self.u, v)
        sol = self.scene.solver

        def residual(rho):
            return ufl.inner(self.law.weight(rho) * self._P_neo, gv) * self.dx - external + springs

        staggered = sol.coupling != "monolithic"
        self.residual = residual(self.rho_k if staggered else self.rho)
        du = ufl.TrialFunction(self.V)
        case = TangentCase(1.0, ufl.variable(self.F), self._P_neo, self.psi_neo, gv,
                           test_gradient(du, self.dim))
        # the consistent tangent contains dρ/dF (eq. 4); "frozen": ρ fixed at ρ_k, the inconsistent tangent
        # kept to show what consistency buys; staggered: ρ = ρ_k is a coefficient
        coupled = not staggered and sol.tangent == "consistent"
        self.jacobian = consistent_tangent(self.law, self.neo, self.rho if coupled else self.rho_k, [case],
                                           self.u, du, self.Q, self.dx, coupled=coupled,
                                           rest=springs - external)

    def near_nullspace(self):
        return rigid_body_modes(self.V) if self.dim > 1 else None

    def set_initial_density(self, initial) -> None:
        if isinstance(initial, Image):  # a voxel image sampled at the quadrature points
            den = self.scene.density
            initial = ImageDensity(initial, self.dim, den.min, den.max)(self.Q.tabulate_dof_coordinates())
        elif isinstance(initial, (Regions, ValuesFile)):  # per region, or a file of values (initial.py)
            den = self.scene.density
            initial = quadrature_density(initial, self.geometry, self.Q, (den.min, den.max))
        elif not isinstance(initial, (int, float)):
            raise SceneError("'density.initial': density profiles need a nodal density (density.flux); "
                             "expected a number")
        self.rho_n.x.array[:] = initial
        self.rho_k.x.array[:] = initial
        if self.shell is not None:
            self.shell.set_initial(self.rho_n, self.rho_k)

    # --- the step ---------------------------------------------------------------------------------------
    def local_newton_step(self) -> None:
        """ρ_k ← one Newton step from ρ_k at the current u (called from the SNES residual callback).

        A NaN/Inf iterate (a trial u of the line search with J ≤ 0 at a point) restarts from ρ_n there, so
        that it does not poison the next evaluations; `nonfinite` records it for finish_local_newton.
        """
        self.rho_k.interpolate(self.rho_step)
        a = self.rho_k.x.array
        bad = ~np.isfinite(a)
        self.nonfinite = bool(bad.any())
        if self.nonfinite:
            a[bad] = self.rho_n.x.array[bad]

    def finish_local_newton(self) -> int:
        """Iterate the local Newton at fixed u until max|Δρ| ≤ local_rtol·max|ρ|; returns the iterations."""
        den = self.scene.density
        for it in range(1, den.local_max_it + 1):
            old = self.rho_k.x.array.copy()
            self.local_newton_step()
            if self.comm.allreduce(self.nonfinite, op=MPI.LOR):  # at the converged u: a failure, not a trial
                return -1
            change = self.comm.allreduce(np.max(np.abs(self.rho_k.x.array - old), initial=0.0), op=MPI.MAX)
            scale = self.comm.allreduce(np.max(np.abs(self.rho_k.x.array), initial=0.0), op=MPI.MAX)
            if not np.isfinite(change):
                return -1
            if change <= den.local_rtol * max(scale, 1.0):
                return it
        return -1

    def accept(self) -> None:
        self.rho_n.x.array[:] = self.rho_k.x.array

    def check_density(self) -> tuple[str | None, int]:
        """The converged density against its bounded local equations (density.DensityLaw.complementarity):
        inside the bounds |r| ≤ tol, at ρ_min r ≥ −tol, at ρ_max r ≤ tol, tol = 1e3 × density.local_rtol × the
        round-off scale of r. Returns (the problem, or None; how many values sit at a bound), global."""
        n = owned_size(self.rho_k)
        for expr, values in self._check:
            values.interpolate(expr)
        r, scale = (values.x.array[:n] for _, values in self._check)
        rho, den = self.rho_k.x.array[:n], self.scene.density
        tol = 1e3 * den.local_rtol * scale
        at_lo, at_hi = rho <= den.min * (1 + 1e-12), rho >= den.max * (1 - 1e-12)
        if self.scene.solver.coupling == "explicit":  # the clipped forward-Euler update: no equation to check
            return None, int(self.comm.allreduce(int((at_lo | at_hi).sum()), op=MPI.SUM))
        unsolved = ~(at_lo | at_hi) & (np.abs(r) > tol)
        inactive = (at_lo & (r < -tol)) | (at_hi & (r > tol))
        counts = self.comm.allreduce(np.array([unsolved.sum(), inactive.sum(), (at_lo | at_hi).sum()]),
                                     op=MPI.SUM)
        problems = []
        if counts[1]:
            problems.append(f"{counts[1]} density value(s) held at a bound that is not active (the implicit "
                            "update points back inside the bounds: a spurious state)")
        if counts[0]:
            problems.append(f"{counts[0]} density value(s) do not solve their local equation")
        return ("; ".join(problems) or None), int(counts[2])

    def output_fields(self):
        """u.bp and density.bp (the cell average of ρ, DG0: quadrature functions cannot be written)."""
        cells = CellAverage(self.rho_k, self.dx)
        return [("u.bp", self.u), ("density.bp", cells.out)], cells.update
