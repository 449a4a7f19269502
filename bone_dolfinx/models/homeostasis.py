"""Site-specific homeostasis (Huiskes et al. 1987) for load cases: ψ*(X) from a named habitual case.

`density.reference_case = "NAME"` makes the homeostatic stimulus a field: ψ*(X) = (ρ0/ρ*)^(n−m) ψ_neo(F_ref)
at every quadrature point, F_ref the deformation of case NAME alone at full load with the density held at
its initial value ρ0. Under that case alone the initial bone is then in biological equilibrium everywhere
(the density source vanishes at ρ0), so the density changes only where the other cases change the
stimulus ψ̄ (models/quadrature.py). The reference state is solved once, when the model is built (four load
increments, LU), so a restart recomputes the same field. Its mechanics — loads, springs, fixes on facets and
points — are the case's own, built by models/mechanics.py as for the run.
"""

import dolfinx.fem as fem
import ufl

from bone_dolfinx import compat
from bone_dolfinx.errors import StepFailure
from bone_dolfinx.models.mechanics import build_case
from bone_dolfinx.solver import NewtonSolver
from bone_dolfinx.solver_plan import SolverPlan, global_size, lu_plan

__all__ = ["reference_stimulus"]

INCREMENTS = (0.25, 0.5, 0.75, 1.0)


def reference_stimulus(model, case, out: fem.Function) -> None:
    """Fill `out` (a quadrature Function) with ψ* of `case` (a Scene case) of a QuadratureModel."""
    d = model.dim
    U = fem.functionspace(model.mesh, ("Lagrange", model.scene.mesh.degree, () if d == 1 else (d,)))
    u, v = fem.Function(U), ufl.TestFunction(U)
    index = [c.name for c in model.mechanics].index(case.name)
    factor, saved = model.constant(0.0), model.load_factor
    model.load_factor = factor  # the reference's own load factor, in its external work
    try:
        mech = build_case(model, index, case, u, v, lambda c: U if d == 1 else U.sub(c))
    finally:
        model.load_factor = saved
    F = ufl.inner(model.elastic_weight(model.rho_n) * mech.P_neo, mech.test_gradient) * model.dx \
        - mech.external + mech.springs
    sol = model.scene.solver
    plan: SolverPlan = lu_plan(global_size(U))
    J = ufl.derivative(F, u, ufl.TrialFunction(U))
    solver = NewtonSolver(F, J, u, mech.bcs, plan, load=mech.external)
    solver.set_tolerances(sol.rtol, sol.atol, sol.max_it)
    try:
        for lf in INCREMENTS:
            factor.value = lf
            converged, _, reason = solver.solve()
            if not converged:
                raise StepFailure(f"density.reference_case = {case.name!r}: the reference state did not "
                                  f"converge at load factor {lf} ({reason})")
    finally:
        solver.destroy()
    den = model.scene.density
    stimulus = (model.rho_n / den.reference) ** (den.n - den.m) * mech.psi
    out.interpolate(compat.expression(stimulus, compat.interpolation_points(out.function_space)))
