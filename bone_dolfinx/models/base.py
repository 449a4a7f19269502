"""What a density-growth model is to the rest of the package: the :class:`Model` protocol, and
:class:`ModelBase`, the code both models share (constants, the density law, measures, loads, Dirichlet BCs).

A model owns its spaces, its UFL residual and Jacobian and its state. The time loop (bone_dolfinx.stepping)
and the observers (output, checkpoints, probes) use only what the protocol names.
"""

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from mpi4py import MPI
from petsc4py import PETSc

import basix.ufl
import dolfinx.fem as fem
import numpy as np
import ufl

from bone_dolfinx import compat
from bone_dolfinx.density import build_law, check_stability
from bone_dolfinx.loading import integrate, region_tag

__all__ = ["Model", "ModelBase", "ModelCase", "test_gradient", "owned_range", "owned_size"]


@dataclass(frozen=True)
class ModelCase:
    """One load case of a model at its current state (one entry for a single load): what probes, output and
    the metrics read."""

    name: str
    weight: float  # normalised: the weights of a model's cases sum to 1
    displacement: fem.Function  # u_i (refreshed by Model.load_cases)
    F: object  # UFL: I + Grad u_i
    P: object  # UFL: (ρ/ρ*)^n ∂ψ_neo/∂F_i
    loads: list  # bone_dolfinx.loading.BoundaryLoad


class Model(Protocol):
    """The interface of a model: what bone_dolfinx.stepping, bone_dolfinx.checkpoint and the output use."""

    scene: object  # the validated Scene it was built from
    geometry: object  # geometry.Geometry: the mesh and its named boundary regions
    mesh: object
    comm: MPI.Comm
    dim: int
    unknown: fem.Function  # what Newton solves for (u, or the mixed (u, ρ))
    residual: ufl.Form
    jacobian: ufl.Form
    bcs: list
    dt: fem.Constant  # Δt of the current step, mutated by the time loop
    load_factor: fem.Constant  # λ(t) of the loads
    time: fem.Constant  # t at the end of the current step (expression tractions), mutated by the time loop
    rho_k: fem.Function  # the density now (the local iterate, or the collapsed nodal density)
    rho_n: fem.Function  # the density at the last accepted step
    displacement: fem.Function | None  # u for probes and output (None: no mechanics, or K ≥ 2 cases)
    nodal_density: fem.Function | None  # the nodal density (None for a quadrature density)
    dx: ufl.Measure
    ds: ufl.Measure
    volume: float
    loads: list  # bone_dolfinx.loading.BoundaryLoad of every case
    external: ufl.Form | None  # the external work Σ λ t·v ds (None: no mechanics)
    symmetric: bool  # the Jacobian is symmetric (CG may be used)
    blocks: bool  # the unknown has blocks (field_splits)
    before_residual: Callable[[], None] | None  # run by the SNES residual callback before assembly

    def load_cases(self) -> list: ...  # [ModelCase] at the current state ([] without mechanics)
    def case_summary(self) -> list | None: ...  # the load cases for summary.json (None: no [[load_case]])
    def near_nullspace(self): ...  # PETSc.NullSpace of the rigid-body modes, or None
    def field_splits(self): ...  # [(name, PETSc.IS, near-nullspace)] of a block Jacobian, or None
    def variable_bounds(self): ...  # (lower, upper) PETSc Vecs of the unknown (a VI Newton), or None
    def finish_local_newton(self) -> int: ...  # after Newton converged: iterations, or -1 on failure
    def bound_mass(self) -> float | None: ...  # before accept: the mass the bounds added this step, or None
    def accept(self) -> None: ...  # the step is accepted: ρ_n ← ρ
    def check_density(self) -> tuple: ...  # (problem or None, values at a bound) of the converged density
    def state_functions(self) -> dict: ...  # what a checkpoint holds (name -> Function)
    def settle(self) -> None: ...  # rebuild derived fields from state_functions after they were set
    def min_jacobian(self) -> float: ...
    def mass(self) -> float: ...
    def density_stats(self) -> dict: ...
    def output_fields(self) -> tuple[list, Callable[[], None]]: ...  # [(file name, Function)], refresh
    # models/tangent.FactoredTangent for solver.operator = "factored", or why the factored operator would not
    # be this model's tangent (a str)
    def factored_tangent(self): ...


def test_gradient(v, d: int):
    return ufl.as_matrix([[v.dx(0)]]) if d == 1 else ufl.grad(v)


def owned_size(f) -> int:
    """Number of owned dof values of a Function (ghosts excluded)."""
    dofmap = f.function_space.dofmap
    return dofmap.index_map.size_local * dofmap.index_map_bs


def owned_range(f) -> tuple[float, float]:
    """Global (min, max) of a Function's owned dofs (ghosts excluded, so every value counts once)."""
    a = f.x.array[: owned_size(f)]
    comm = f.function_space.mesh.comm
    return (float(comm.allreduce(np.min(a, initial=np.inf), op=MPI.MIN)),
            float(comm.allreduce(np.max(a, initial=-np.inf), op=MPI.MAX)))


class ModelBase:
    """Set-up and measures both models share. Subclasses build the spaces and forms."""

    def factored_tangent(self):
        return "the quadrature density's K load cases only (not the nodal density)"

    def __init__(self, geometry, scene):
        self.geometry, self.scene = geometry, scene
        self.mesh = mesh = geometry.mesh
        self.comm = mesh.comm
        self.dim = mesh.topology.dim
        den = scene.density
        if scene.mechanics:
            check_stability(den)
        self.dt = self.constant(scene.time.dt)
        self.load_factor = self.constant(0.0)
        self.time = self.constant(0.0)
        # density.DensityLaw (Kuhl), RelativeLaw or HuiskesLaw
        self.law = build_law(den, self.constant, self.dt)
        qdeg = scene.mesh.quadrature_degree
        self.dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": qdeg})
        self.ds = ufl.Measure("ds", domain=mesh, subdomain_data=geometry.facet_tags)
        self.volume = integrate(self.comm, 1.0 * self.dx)
        self.Q = fem.functionspace(mesh, basix.ufl.quadrature_element(mesh.basix_cell(), value_shape=(),
                                                                      degree=qdeg))
        self.loads = []
        self.blocks = False  # the unknown has blocks (field_splits) a fieldsplit preconditioner can use
        self.external = None  # the external work (a linear form), once a model has built it
        self.before_residual = None

    def constant(self, value) -> fem.Constant:
        return fem.Constant(self.mesh, PETSc.ScalarType(value))

    # --- pieces of the forms ------------------------------------------------------------------------------
    def region_facets(self, name: str, where: str):
        return self.geometry.facet_tags.find(region_tag(self.geometry, name, where))

    def jacobian_determinant(self, J) -> None:
        """det F at the quadrature points, for min_jacobian (one Expression, built once)."""
        self._J_expr = compat.expression(J, compat.interpolation_points(self.Q))
        self._J_values = fem.Function(self.Q)

    # --- the protocol's shared part -------------------------------------------------------------------------
    def near_nullspace(self):
        return None

    def field_splits(self):
        return None

    def variable_bounds(self):
        """(lower, upper) PETSc Vecs of the unknown for a variational-inequality Newton, or None."""
        return None

    def bound_mass(self) -> float | None:
        """The mass the density bounds added in the step just solved (None: not measured by this model)."""
        return None

    def min_jacobian(self) -> float:
        if getattr(self, "_J_expr", None) is None:  # no mechanics: nothing can invert
            return 1.0
        self._J_values.interpolate(self._J_expr)
        return owned_range(self._J_values)[0]

    def mass(self) -> float:
        return self.comm.allreduce(fem.assemble_scalar(self.mass_form), op=MPI.SUM)

    def density_stats(self) -> dict:
        """Min/max over the owned density values (quadrature points or nodes) and the mean ∫ρ dx / volume."""
        lo, hi = owned_range(self.rho_k)
        return {"min": lo, "max": hi, "mean": float(self.mass() / self.volume)}

    def state_functions(self) -> dict:
        """What defines the state after an accepted step: the unknown and ρ_n."""
        return {"u": self.unknown, "rho_n": self.rho_n}

    def settle(self) -> None:
        """Rebuild the derived fields (ρ_k and the like) from state_functions."""
        self.rho_k.x.array[:] = self.rho_n.x.array
        self.accept()
