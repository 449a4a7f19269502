"""The density at the quadrature points as a state: its local Newton at fixed u, the check of the converged
values against their bounded local equations, the initial density, and what is written of it.

A mixin of models.quadrature.QuadratureModel (which builds rho, rho_k, rho_n, psi_neo, J, shell and the
coupling before calling :meth:`LocalDensity.build_local_density`).
"""

from mpi4py import MPI

import dolfinx.fem as fem
import numpy as np

from bone_dolfinx import compat
from bone_dolfinx.errors import SceneError
from bone_dolfinx.image import ImageDensity
from bone_dolfinx.initial import quadrature_density
from bone_dolfinx.loading import describe
from bone_dolfinx.models.base import ModelCase, owned_size
from bone_dolfinx.output import CellAverage
from bone_dolfinx.scene.schema import Image, Regions, ValuesFile

__all__ = ["LocalDensity"]


class LocalDensity:
    """Local Newton, checks, initial values and output of a quadrature density (see the module)."""

    def build_local_density(self, scene) -> None:
        """The Expressions of the local step and of the checks (each built once), the mass form, ρ₀."""
        points = compat.interpolation_points(self.Q)
        self.rho_step = compat.expression(self.rho, points)  # a local Newton step at every quadrature point
        self.mass_form = fem.form(self.rho_k * self.dx)
        self.jacobian_determinant(self.J)
        r, scale = self.law.complementarity(self.rho_k, self.rho_n, self.psi_neo)
        if self.shell is not None:  # a frozen shell solves ρ = ρ_n, not the law
            r = self.shell.freeze(r, 0.0)
        self._check = [(compat.expression(e, points), fem.Function(self.Q)) for e in (r, scale)]
        # staggered and explicit: ρ is a coefficient while u is solved, updated after (finish_local_newton)
        self.before_residual = None if self.coupling.staggered else self.local_newton_step
        self.set_initial_density(scene.density.initial)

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
        if self.coupling.explicit:  # the clipped forward-Euler update: no equation to check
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

    # --- the cases and the output ------------------------------------------------------------------------
    def case_outputs(self) -> None:
        """With load cases: one displacement Function per case on the nodes of the blocked space (for probes,
        output and the metrics), refreshed by load_cases(); a single load: the unknown itself."""
        if not self.scene.cases:
            self._u = [self.unknown]
            return
        d = self.dim
        U = fem.functionspace(self.mesh, ("Lagrange", self.scene.mesh.degree, () if d == 1 else (d,)))
        if not np.allclose(U.tabulate_dof_coordinates(), self.V.tabulate_dof_coordinates()):
            raise RuntimeError("the case displacement space does not share the nodes of the blocked space")
        self._u = [fem.Function(U, name=f"u_{c.name}") for c in self.mechanics]

    def load_cases(self) -> list[ModelCase]:
        """[ModelCase(name, weight, displacement, F, P, loads)] at the current state, one per case (one for a
        single load); the case displacements refreshed from the blocked unknown."""
        if self.scene.cases:
            d, K = self.dim, self.K
            a = self.unknown.x.array.reshape(-1, K * d)
            for i, u in enumerate(self._u):
                u.x.array[:] = a[:, i * d:(i + 1) * d].ravel()
        return [ModelCase(c.name, c.weight, u, c.F, self.stress(i), c.loads)
                for i, (c, u) in enumerate(zip(self.mechanics, self._u, strict=True))]

    def case_summary(self) -> list | None:
        """The load cases for summary.json (None for a scene without [[load_case]] or a phase list); each load
        as summary.json's "loads" describes it (collective)."""
        if not self.scene.cases:
            return None
        return [{"name": c.name, "weight": c.weight,
                 "loads": [describe(ld, self.ds, self.comm, self.mesh) for ld in c.loads]}
                for c in self.mechanics]

    def output_fields(self):
        """u.bp (a single load) or u_<case>.bp per case, and density.bp (the cell average of ρ, DG0:
        quadrature functions cannot be written)."""
        cells = CellAverage(self.rho_k, self.dx)
        if not self.scene.cases:
            return [("u.bp", self.unknown), ("density.bp", cells.out)], cells.update

        def refresh():
            self.load_cases()
            cells.update()

        fields = [(f"u_{c.name}.bp", u) for c, u in zip(self.mechanics, self._u, strict=True)]
        return fields + [("density.bp", cells.out)], refresh
