"""The torque a section of the shaft carries, from the residual: the reaction of the weak form to a rigid
rotation about the shaft axis of the part of the body on one side of the section.

Axis p0 + s e_a (bone_dolfinx.metrics.axis); u the displacement in a Lagrange space U (the model's degree),
x = X + u. The rigid rotation of the deformed body about the axis, w = e_a × (x − p0), lies in U (its
nodal values are w at the nodes, and e_a × u is in U). The cut-off φ_s is 1 at the nodes with
s = (X − p0)·e_a > s and 0 at the others, and v_s = φ_s w node by node: v_s is the rotation above the
section, zero below, and differs from both only on the one layer of cells that the plane s cuts. Then

    T(s) = ∫ P : Grad v_s dx = Σ_i φ_s,i b_i · w_i,      b = ∫ P : Grad δv dx (the internal-force vector)

is the torque (N·mm) that the part above exerts on the part below, about the axis. Where all nodes of a
cell lie above, Grad v_s = W F (W the skew matrix of e_a ×) and P : W F = P Fᵀ : W = 0, since P Fᵀ is
symmetric for any objective isotropic energy (so for (ρ/ρ*)^n ψ_neo) at every quadrature point: only the
cut layer contributes, and T(s) is the internal virtual work of that layer. By the discrete equilibrium
b_i = f_i + r_i (f the loads, r the support reactions, zero at the free nodes), so

    T(s) = Σ_i φ_s,i f_i · w_i + Σ_supports above φ_s,i r_i · w_i
         = the moment about the axis (deformed positions) of the loads above the section
           + that of the supports above it,

to the tolerance of the solve, for P1 and P2 alike (tests/test_section_torque.py): the torque balances
the loads exactly, whatever the element, where the stress-based section integral (torsion.py) carries the
O(h²) error of P in the section. A load patch that the cut layer touches counts with its nodal weights φ,
i.e. partly.

One assembly of b (and of the load vector f) gives the torque at every section.
"""

from mpi4py import MPI

import dolfinx.fem as fem
import dolfinx.la
import numpy as np
import ufl

from bone_dolfinx import compat

__all__ = ["SectionTorque"]


class SectionTorque:
    """The section torques T(s) of one stress state and their share from the loads (collective)."""

    def __init__(self, mesh, degree: int, u, P, dx, axis):
        self.mesh, self.axis = mesh, axis
        self.U = U = fem.functionspace(mesh, ("Lagrange", degree, (mesh.geometry.dim,)))
        self.test = ufl.TestFunction(U)
        uh = u if isinstance(u, fem.Function) and u.function_space == U else self._interpolate(u)
        n = U.dofmap.index_map.size_local
        X = U.tabulate_dof_coordinates()[:n]
        x = X + uh.x.array.reshape(-1, 3)[:n]
        self.s = (X - axis.point) @ axis.direction
        self.w = np.cross(axis.direction, x - axis.point)  # the rigid rotation about the axis at the nodes
        self.internal = self._nodal(self._vector(ufl.inner(P, ufl.grad(self.test)) * dx))

    def _interpolate(self, u):
        f = fem.Function(self.U)
        f.interpolate(compat.expression(u, compat.interpolation_points(self.U)))
        return f

    def _vector(self, form) -> np.ndarray:
        b = fem.assemble_vector(fem.form(form))
        b.scatter_reverse(dolfinx.la.InsertMode.add)
        n = self.U.dofmap.index_map.size_local
        return b.array.reshape(-1, 3)[:n]

    def _nodal(self, b) -> np.ndarray:
        """Σ over the block of b_i · w_i: each owned node's share of the virtual work of the rotation."""
        return np.einsum("ij,ij->i", b, self.w)

    def _above(self, nodal, sections) -> np.ndarray:
        sections = np.asarray(sections, dtype=float)
        local = np.array([nodal[self.s > s].sum() for s in sections])
        return self.mesh.comm.allreduce(local, op=MPI.SUM)

    def torques(self, sections) -> np.ndarray:
        """T(s) (N·mm) at each s: the torque the part above s exerts on the part below."""
        return self._above(self.internal, sections)

    def applied(self, loads, load_factor: float, ds, sections) -> np.ndarray:
        """The loads' part of T(s): the moment about the axis (deformed positions) of the loads above s, with
        the same cut-off (bone_dolfinx.loading.BoundaryLoad: value and tag)."""
        if not loads:
            return np.zeros(len(sections))
        work = sum(ufl.inner(ld.value, self.test) * ds(ld.tag) for ld in loads)
        return load_factor * self._above(self._nodal(self._vector(work)), sections)
