"""Density growth with mass flux: a nodal density ρ solved together with the displacement u.

    D_t ρ = Div R + R_0,   R = R0 ∇ρ,   R_0 = c [(ρ/ρ*)^(n−m) ψ_neo − ψ*]   (lecture: "mass flux & source")
    Div P = 0,             P = (ρ/ρ*)^n ∂ψ_neo/∂F

Implicit Euler, one monolithic Newton (SNES) on the mixed space (u, ρ), tested with (v, q):

    ∫ (ρ − ρ_n)/Δt q dx + ∫ R0 ∇ρ·∇q dx − ∫ R_0 q dx − Σ ∫ R̄ q ds      = 0
    ∫ (ρ/ρ*)^n ∂ψ_neo/∂F : Grad v dx − λ(t) ∫ t̄·v ds                    = 0

with R̄ = R·N the inflow mass flux prescribed by [[density_bc]] flux = ... (zero flux elsewhere: the natural
condition) and ρ = value on [[density_bc]] value = ... sides. The Jacobian is ufl.derivative of the whole
residual, so Newton converges quadratically. As in the quadrature model, the density enters the constitutive
terms clipped to [density.min, density.max]; density.nodal_bounds = "vi" (the default) also bounds the
unknown itself (variable_bounds), and bound_mass reports the mass that adds.

A scene without mechanics (no [material], loads or fixes) solves the density equation alone on the scalar
space, with ψ_neo = 0: D_t ρ = Div(R0 ∇ρ) − c ψ*; for c ψ* = 0 the heat equation.

The unknown is the mixed function `w` (or the density alone without mechanics); `nodal_density` and
`displacement` are collapsed copies, refreshed after each step, that probes and output read; `rho_k`/`rho_n`
are the collapsed density now / at the last accepted step.
"""

import logging

from mpi4py import MPI
from petsc4py import PETSc

import basix.ufl
import dolfinx.fem as fem
import numpy as np
import ufl

from bone_dolfinx import compat
from bone_dolfinx.image import ImageDensity
from bone_dolfinx.initial import cell_density, dg0_density, point_density
from bone_dolfinx.loading import region_tag
from bone_dolfinx.material import NeoHooke, jacobian_minus_one, plate_lame
from bone_dolfinx.models.base import ModelBase, ModelCase, owned_size
from bone_dolfinx.models.mechanics import SINGLE, build_case, scene_cases
from bone_dolfinx.nullspace import rigid_body_modes
from bone_dolfinx.scene.schema import Image, Profile, Regions, ValuesFile

__all__ = ["NodalModel", "profile_expression"]

logger = logging.getLogger(__name__)


def profile_expression(profile: Profile, x):
    """UFL expression of a density.initial profile in the coordinates x."""
    c, w = profile.center, profile.width
    if profile.profile == "hat":
        inside = 1
        for i, ci in enumerate(c):
            inside = inside * ufl.conditional(ufl.lt(abs(x[i] - ci), w / 2), 1.0, 0.0)
        return profile.base + profile.height * inside
    r2 = sum((x[i] - ci) ** 2 for i, ci in enumerate(c))
    return profile.base + profile.height * ufl.exp(-r2 / (2 * w**2))


class NodalModel(ModelBase):
    symmetric = False  # the coupled Jacobian is not symmetric (GMRES above the LU threshold)

    def __init__(self, geometry, scene):
        super().__init__(geometry, scene)
        self.mechanics = self.blocks = scene.mechanics  # (u, ρ) blocks for a fieldsplit
        self._spaces()
        self.w = self.unknown = fem.Function(self.V, name="w")
        self.w_n = fem.Function(self.V, name="w_previous")
        self.rho_k = self.nodal_density = fem.Function(self.R, name="density")
        self.rho_n = fem.Function(self.R, name="density_previous")
        self.displacement = fem.Function(self.U, name="displacement") if self.mechanics else None
        self.R0 = self.constant(scene.density.flux)
        self.case = self._case() if self.mechanics else None
        self.residual = self._mass_balance()
        if self.mechanics:
            self.residual += self._momentum_balance()
        self.jacobian = ufl.derivative(self.residual, self.w, ufl.TrialFunction(self.V))
        self.bcs = self._dirichlet()
        self.mass_form = fem.form(self.rho * self.dx)
        # The mass balance tested with q = 1 is Σ of the density rows: zero where the nodal equations hold, so
        # Δt times it is the mass the bounds added (the VI's reaction). Not measured with [[density_bc]]
        # value = ...: their rows let an unknown flux in.
        values = any(bc.value is not None for bc in scene.density_bc)
        self._bound_form = None if values else fem.form(self._mass_balance(self.constant(1.0)))
        if self.mechanics:
            self.jacobian_determinant(self.J)
        self.set_initial_density(scene.density.initial)

    def _spaces(self) -> None:
        cell, d = self.mesh.basix_cell(), self.dim
        Re = basix.ufl.element("Lagrange", cell, self.scene.density.degree or self.scene.mesh.degree)
        if self.mechanics:
            Ue = basix.ufl.element("Lagrange", cell, self.scene.mesh.degree, shape=() if d == 1 else (d,))
            self.V = fem.functionspace(self.mesh, basix.ufl.mixed_element([Ue, Re]))
            self.U, self.u_dofs = self.V.sub(0).collapse()
            self.R, self.rho_dofs = self.V.sub(1).collapse()
            self.V_rho = self.V.sub(1)
        else:
            self.V = self.R = self.V_rho = fem.functionspace(self.mesh, Re)
            self.U, self.u_dofs = None, None
            imap = self.R.dofmap.index_map
            self.rho_dofs = np.arange(imap.size_local + imap.num_ghosts)

    def _fields(self):
        """(u, ρ, ρ_n, v, q) as UFL: the parts of w, or (None, w, w_n, None, q) without mechanics."""
        if self.mechanics:
            u, rho = ufl.split(self.w)
            _, rho_n = ufl.split(self.w_n)
            v, q = ufl.TestFunctions(self.V)
            return u, rho, rho_n, v, q
        return None, self.w, self.w_n, None, ufl.TestFunction(self.V)

    def _mass_balance(self, q=None):
        """Transient, flux, source, prescribed boundary fluxes, tested with q (default: the test function).
        density.lumped: the transient and the source at the vertices (trapezoidal rule, P1 only), i.e. a
        diagonal mass matrix: no ringing of the nodal rates at sharp profiles when the flux is small; the mass
        is still exact."""
        u, rho, rho_n, _, test = self._fields()
        q = test if q is None else q
        self.rho = rho
        dxm = self.dx
        if self.scene.density.lumped:
            dxm = ufl.Measure("dx", domain=self.mesh,
                              metadata={"quadrature_rule": "vertex", "quadrature_degree": 1})
        F = (rho - rho_n) / self.dt * q * dxm + self.R0 * ufl.inner(ufl.grad(rho), ufl.grad(q)) * self.dx
        if self.mechanics:
            self.psi_neo = self.case.psi
            F -= self.law.source(self.law.clip(rho), self.psi_neo) * q * dxm
        elif self.scene.density.law == "relative":  # ψ_neo = 0: the source is −c ρ
            F -= self.law.source(self.law.clip(rho), 0.0) * q * dxm
        else:  # ψ_neo = 0: the source is the constant −c ψ*
            F += self.law.rate * self.law.stimulus * q * dxm
        for i, bc in enumerate(self.scene.density_bc):
            if bc.flux is not None:
                tag = region_tag(self.geometry, bc.on, f"density_bc[{i}].on")
                F -= self.constant(bc.flux) * q * self.ds(tag)
        return F

    def _case(self):
        """The mechanics of the one load (models/mechanics.py) on the displacement part of w."""
        lmbda, mu = plate_lame(self.scene.material, self.dim)
        self.lmbda, self.mu = self.constant(lmbda), self.constant(mu)
        self.neo = NeoHooke(self.lmbda, self.mu)
        u, _, _, v, _ = self._fields()
        d = self.dim
        case = build_case(self, 0, scene_cases(self.scene)[0], u, v,
                          lambda c: self.V.sub(0) if d == 1 else self.V.sub(0).sub(c))
        self.loads, self.external = case.loads, case.external
        return case

    def _momentum_balance(self):
        """P = (ρ/ρ*)^n ∂ψ_neo/∂F tested with Grad v, minus the external work, plus the springs."""
        c = self.case
        self.P = self.law.weight(self.law.clip(self.rho)) * c.P_neo  # for the metrics (torsion)
        self.J = 1 + jacobian_minus_one(c.H)
        return ufl.inner(self.P, c.test_gradient) * self.dx - c.external + c.springs

    def _dirichlet(self):
        d = self.dim
        bcs = list(self.case.bcs) if self.mechanics else []
        self.density_bcs = []
        for i, bc in enumerate(self.scene.density_bc):
            if bc.value is None:
                continue
            facets = self.region_facets(bc.on, f"density_bc[{i}].on")
            dofs = fem.locate_dofs_topological(self.V_rho, d - 1, facets)
            bcs.append(fem.dirichletbc(PETSc.ScalarType(bc.value), dofs, self.V_rho))
            self.density_bcs.append(bcs[-1])
        return bcs

    def set_initial_density(self, initial) -> None:
        """A number, or a profile: L2-projected onto the density space (method = "project", the default:
        the mass is exact, and for a hat whose jumps lie on mesh facets the projection is exact too), or
        interpolated at the nodes (method = "interpolate")."""
        r = self.nodal_density
        if isinstance(initial, Image):  # a voxel image sampled at the nodes
            den = self.scene.density
            image = ImageDensity(initial, self.dim, den.min, den.max)
            r.x.array[:] = image(self.R.tabulate_dof_coordinates())
        elif isinstance(initial, (Regions, ValuesFile)):  # per region / a file (bone_dolfinx.initial)
            self._initial_on_mesh(initial, r)
        elif not isinstance(initial, Profile):
            r.x.array[:] = initial
        else:
            expr = profile_expression(initial, ufl.SpatialCoordinate(self.mesh))
            if initial.method == "interpolate":
                r.interpolate(compat.expression(expr, compat.interpolation_points(self.R)))
            else:
                self._project(expr, r)
            r.x.scatter_forward()
        self.rho_n.x.array[:] = r.x.array
        self.w.x.array[self.rho_dofs] = r.x.array
        self.w_n.x.array[:] = self.w.x.array

    def _initial_on_mesh(self, initial, r) -> None:
        """Regions or a file's cell values: their L2 projection (the mass exact); point values: interpolated
        at the nodes."""
        bounds = (self.scene.density.min, self.scene.density.max)
        per_cell = cell_density(initial, self.geometry, bounds)
        if per_cell is None:
            r.x.array[:] = point_density(initial, self.dim, bounds, self.R.tabulate_dof_coordinates())
        else:
            self._project(dg0_density(per_cell, self.mesh), r)
            r.x.scatter_forward()

    def _project(self, expr, r) -> None:
        p, q = ufl.TrialFunction(self.R), ufl.TestFunction(self.R)
        deg = self.scene.density.degree or self.scene.mesh.degree
        dxm = ufl.Measure("dx", domain=self.mesh, metadata={"quadrature_degree": 2 * deg})
        dxf = ufl.Measure("dx", domain=self.mesh, metadata={"quadrature_degree": 2 * deg + 6})
        problem = compat.linear_problem(
            p * q * dxm, expr * q * dxf, u=r, petsc_options_prefix="bone_dolfinx_projection_",
            petsc_options={"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"})
        problem.solve()

    # --- the step -----------------------------------------------------------------------------------------
    def sync(self) -> None:
        """Collapsed copies (density, displacement) of the current mixed function."""
        self.nodal_density.x.array[:] = self.w.x.array[self.rho_dofs]
        if self.displacement is not None:
            self.displacement.x.array[:] = self.w.x.array[self.u_dofs]

    def finish_local_newton(self) -> int:
        """Nothing to iterate (the density is a global unknown): refresh the collapsed copies."""
        self.sync()
        return 1

    def bound_mass(self) -> float | None:
        """Before accept: Δt ∫ [(ρ − ρ_n)/Δt − R_0] dx − Δt Σ ∫ R̄ ds, the mass the bounds added this step
        (0 to round-off where none is active, ≥ 0 at density.min); None with [[density_bc]] values."""
        if self._bound_form is None:
            return None
        return float(self.dt.value) * self.comm.allreduce(fem.assemble_scalar(self._bound_form), op=MPI.SUM)

    def accept(self) -> None:
        self.sync()
        self.w_n.x.array[:] = self.w.x.array
        self.rho_n.x.array[:] = self.nodal_density.x.array

    def field_splits(self):
        """[(name, IS of the owned global rows, near-nullspace)] of the u and ρ blocks (with mechanics).

        PETSc wants each IS sorted; the rigid-body modes of the collapsed displacement space are permuted
        into that order."""
        if not self.mechanics:
            return None
        imap = self.V.dofmap.index_map  # a mixed space: block size 1

        def rows(dofs, space):
            n = space.dofmap.index_map.size_local * space.dofmap.index_map_bs  # owned dofs come first
            rows = imap.local_to_global(np.ascontiguousarray(np.ravel(dofs)[:n], dtype=np.int32))
            order = np.argsort(rows)
            return PETSc.IS().createGeneral(rows[order].astype(PETSc.IntType), comm=self.comm), order

        u_rows, order = rows(self.u_dofs, self.U)
        rho_rows, _ = rows(self.rho_dofs, self.R)
        modes = None
        if self.dim > 1:
            vecs = [PETSc.Vec().createWithArray(v.getArray(readonly=True)[order].copy(), comm=self.comm)
                    for v in rigid_body_modes(self.U).getVecs()]
            modes = PETSc.NullSpace().create(vectors=vecs, comm=self.comm)
        return [("u", u_rows, modes), ("rho", rho_rows, None)]

    def variable_bounds(self):
        """density.nodal_bounds = "vi": (lower, upper) of w for PETSc's reduced-space VI Newton
        (vinewtonrsls): [density.min, density.max] on the density dofs, ±∞ on the displacement dofs (their
        Dirichlet rows too: the BC rows are x − g = 0 and stay free). Where a bound is active the nodal mass
        balance is replaced by ρ = bound, so mass is no longer conserved there (docs/flux.md)."""
        den = self.scene.density
        if den.nodal_bounds != "vi":
            return None
        lower, upper = self.w.x.petsc_vec.duplicate(), self.w.x.petsc_vec.duplicate()
        lower.set(PETSc.NINFINITY)
        upper.set(PETSc.INFINITY)
        owned = self.V.dofmap.index_map.size_local * self.V.dofmap.index_map_bs
        rho = np.asarray(self.rho_dofs)
        rho = rho[rho < owned]  # local (owned) indices of the density dofs in the mixed vector
        lower.array[rho], upper.array[rho] = den.min, den.max
        return lower, upper

    def check_density(self) -> tuple[str | None, int]:
        """The nodal density solves the global mass balance (SNES converged); its bounds act in the
        constitutive terms, and with density.nodal_bounds = "vi" on the unknown itself (the VI Newton).
        Returns (None, how many nodal values lie at or beyond a bound), global."""
        rho, den = self.nodal_density.x.array[: owned_size(self.nodal_density)], self.scene.density
        count = int(((rho <= den.min * (1 + 1e-12)) | (rho >= den.max * (1 - 1e-12))).sum())
        return None, self.comm.allreduce(count, op=MPI.SUM)

    def load_cases(self) -> list:
        """[ModelCase] of the one load (the collapsed displacement refreshed), [] without mechanics."""
        if not self.mechanics:
            return []
        self.sync()
        c = self.case
        return [ModelCase(SINGLE, 1.0, self.displacement, c.F, self.P, c.loads)]

    def case_summary(self) -> None:
        return None  # load cases need the quadrature density (the scene refuses them here)

    def output_fields(self):
        """u.bp (collapsed displacement, with mechanics) and density.bp (nodal ρ)."""
        fields = [("density.bp", self.nodal_density)]
        if self.displacement is not None:
            fields.insert(0, ("u.bp", self.displacement))
        return fields, self.sync
