"""The solver plan: one function turns a scene's [solver] section and a model into everything the Newton
solver is built from — the PETSc options (PETSc's own keys only), preconditioner reuse, the predictor, the
operator (assembled matrix or tangent action), the field splits, the near-nullspace and the variable bounds.

    plan = plan_solver(model, scene.solver)
    solver = NewtonSolver(model.residual, model.jacobian, model.unknown, model.bcs, plan, ...)

The measured defaults and why they are what they are: solver.default_parameters and docs/benchmarks.md.
"""

from dataclasses import dataclass, field

from bone_dolfinx.errors import SceneError

__all__ = ["SolverPlan", "plan_solver", "lu_plan", "use_action", "default_parameters", "global_size",
           "REUSE_EXTRA"]

#: Reuse the preconditioner until a linear solve needs more than this many Krylov iterations beyond those of
#: the last fresh one (measured on the humerus and the box: docs/benchmarks.md, "toward the limit").
REUSE_EXTRA = 10

_GAMG = {
    "pc_type": "gamg",
    "pc_gamg_type": "agg",
    "pc_gamg_coarse_eq_limit": 1000,
    # Drop weak couplings when aggregating (docs/benchmarks.md, benchmarks/gamg_options.py).
    "pc_gamg_threshold": 0.02,
    "mg_levels_ksp_type": "chebyshev",
    "mg_levels_pc_type": "jacobi",
    "mg_levels_esteig_ksp_type": "cg",
}


def default_parameters(ndofs: int, linear: str = "auto", lu_threshold: int = 50_000,
                       symmetric: bool = True, blocks: bool = False, reuse: int = REUSE_EXTRA,
                       case_blocks: int = 0) -> dict:
    """SNES newtonls; MUMPS LU below `lu_threshold` global dofs, CG + GAMG (rigid-body near-nullspace) above.
    `blocks` (the coupled (u, ρ) Jacobian of the nodal density, nonsymmetric): GMRES with a multiplicative
    fieldsplit, GAMG with the rigid-body modes on the displacement block and GAMG on the density block
    (a diffusion-reaction operator), the coupling handled by the block Gauss-Seidel sweep and GMRES.
    PETSc's own options only; what is not a PETSc option (reuse, predictor, operator) is in the solver plan
    (solver_plan.py). `reuse` > 0 (the preconditioner is reused while it works; not with blocks): with LU
    the Krylov method is GMRES to ksp_rtol 1e-10 preconditioned by the (possibly older) factorisation, so
    the Newton direction stays the exact one (one GMRES iteration with fresh factors). `case_blocks` = K
    load cases (with LU and reuse): block Jacobi over the cases (an additive fieldsplit, MUMPS per case), for
    GMRES on the exact tangent action (solver.operator = "auto"; docs/benchmarks.md, "The tangent as an
    operator")."""
    reuse = 0 if blocks else reuse
    opts = {
        "snes_type": "newtonls",
        "snes_linesearch_type": "bt",
        "snes_stol": 1e-14,
        "snes_linesearch_max_it": 8,
        # At least one Newton iteration per step: the residual callback then refreshes the density
        # iterate, so a step whose initial residual is already tiny still checks equilibrium with it.
        "snes_force_iteration": True,
        "snes_divergence_tolerance": -1,  # a growing density may raise the residual early on: no false alarm
    }
    if linear == "lu" or (linear == "auto" and ndofs < lu_threshold):
        opts |= {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"}
        if reuse > 0:
            opts |= {"ksp_type": "gmres", "ksp_rtol": 1e-10, "ksp_max_it": 60, "ksp_gmres_restart": 60}
            if case_blocks > 1:
                opts |= {"pc_type": "fieldsplit", "pc_fieldsplit_type": "additive"}
                for i in range(case_blocks):
                    opts |= {f"fieldsplit_case{i}_ksp_type": "preonly", f"fieldsplit_case{i}_pc_type": "lu",
                             f"fieldsplit_case{i}_pc_factor_mat_solver_type": "mumps"}
    elif blocks:
        opts |= {"ksp_type": "gmres", "ksp_rtol": 1e-10, "ksp_max_it": 1000, "ksp_gmres_restart": 200,
                 "pc_type": "fieldsplit", "pc_fieldsplit_type": "multiplicative"}
        for field in ("u", "rho"):
            opts |= {f"fieldsplit_{field}_ksp_type": "preonly"} | {f"fieldsplit_{field}_{k}": v
                                                                  for k, v in _GAMG.items()}
    else:
        opts |= {
            "ksp_type": "cg" if symmetric else "gmres",
            # 1e-8: the Newton direction to 1e-8 of ||F_k||, so the next residual is ~1e-8 ||F_k|| +
            # O(||F_k||²) and Newton reaches its 1e-10 of the load in as many iterations as with 1e-10
            # (the 300k humerus 21, the physiological box 43 Newton iterations either way, the density
            # 2e-14 apart, 16–21 % fewer CG iterations: docs/benchmarks.md)
            "ksp_rtol": 1e-8,
            "ksp_max_it": 500,
        } | _GAMG
    return opts


def global_size(V) -> int:
    return V.dofmap.index_map.size_global * V.dofmap.index_map_bs


@dataclass(frozen=True)
class SolverPlan:
    """What a NewtonSolver is built from."""

    options: dict  # PETSc options, set under solver.PREFIX (only keys PETSc knows)
    reuse: int = 0  # preconditioner reuse: the extra Krylov iterations tolerated (0: fresh every time)
    predictor: bool = False  # start each step from the safeguarded extrapolation (stepping/predictor.py)
    action: bool = False  # the Krylov method applies the tangent as an operator (tangent_action.py)
    fields: list | None = None  # [(name, PETSc IS of global rows, near-nullspace or None)]: a fieldsplit
    near_nullspace: object = None  # PETSc.NullSpace of the rigid-body modes (GAMG)
    bounds: tuple | None = field(default=None)  # (lower, upper) PETSc Vecs: a variational-inequality SNES
    case_operator: object = None  # case_operator.CaseOperator (solver.operator = "factored"): operator and PC


def lu_plan(ndofs: int) -> SolverPlan:
    """MUMPS with the default reuse: for small auxiliary solves (the homeostatic reference state, tests)."""
    return SolverPlan(default_parameters(ndofs, "lu", reuse=REUSE_EXTRA), reuse=REUSE_EXTRA)


def plan_solver(model, sol) -> SolverPlan:
    """The plan for a model (models.base.Model) and a scene's solver section (scene.schema.Solver)."""
    ndofs = global_size(model.unknown.function_space)
    # K load cases in 3-D: block Jacobi over the cases on the tangent action (measured faster there; on the
    # 2-D femur the cheap assembly and the stronger coupling make it slower: docs/benchmarks.md) — or, where
    # it is the tangent, the factored operator with one factorisation for all cases (faster still: "auto")
    K = max(len(model.scene.cases), 1)
    case_blocks = K if model.dim == 3 and sol.operator in ("auto", "action") else 0
    # reuse: measured (and on) for MUMPS behind GMRES and CG + GAMG, not for the nodal density's fieldsplit
    reuse = 0 if model.blocks else sol.reuse_preconditioner
    # time.mode = "equilibrium": the continuation's one-iteration steps leave unconverged states whose tangent
    # CG could not solve (the 328k humerus: CG diverged at Δt = 1e4 dt and at every cut, and the continuation
    # fell back to converged steps: 34 Newton iterations); GMRES carried it through (26): docs/benchmarks.md
    symmetric = model.symmetric and model.scene.time.mode != "equilibrium"
    options = default_parameters(ndofs, sol.linear, sol.lu_threshold, symmetric=symmetric,
                                 blocks=model.blocks, case_blocks=case_blocks, reuse=reuse) | sol.petsc
    bounds = model.variable_bounds()
    if bounds is not None:  # the reduced-space VI Newton solves on the inactive set: no fixed field split
        # No forced iteration: with every density at an active bound the reduced residual is 0 and there is
        # nothing to solve (an iteration on the empty inactive set fails its line search); the nodal model
        # has no local iterate to refresh.
        options = options | {"snes_type": "vinewtonrsls", "snes_force_iteration": False}
        if options.get("pc_type") == "fieldsplit":
            options = {k: v for k, v in options.items() if not k.startswith(("pc_", "fieldsplit_"))} \
                | {"pc_type": "ilu" if model.comm.size == 1 else "bjacobi"}
        options |= sol.petsc
    cases_on_action = case_blocks > 1 and options.get("pc_type") == "fieldsplit" and reuse > 0
    if sol.operator == "factored" or (sol.operator == "auto" and cases_on_action and bounds is None):
        tangent = model.factored_tangent()  # its parts, or why it would not be the tangent
        if sol.operator == "factored" or _factored_fits(tangent, sol):
            return _factored_plan(tangent, model.bcs, sol, ndofs, reuse, bounds)
    action = use_action(sol.operator, options, bounds is not None, auto=cases_on_action)
    fields = model.field_splits() if options.get("pc_type") == "fieldsplit" else None
    nullspace = model.near_nullspace() if options.get("pc_type") == "gamg" and model.symmetric else None
    return SolverPlan(options, reuse=reuse, predictor=sol.predictor and not model.blocks, action=action,
                      fields=fields, near_nullspace=nullspace, bounds=bounds)


def use_action(operator: str, options: dict, bounds: bool, auto: bool) -> bool:
    """Whether the Krylov method applies the tangent as an operator (solver.operator, tangent_action.py);
    `auto`: the choice of "auto" (where it measured faster: docs/benchmarks.md, "The tangent as an
    operator")."""
    krylov = options.get("ksp_type", "gmres") != "preonly"
    if operator == "auto":
        return auto and krylov and not bounds
    if operator == "action" and not krylov:
        raise SceneError("'solver.operator' = \"action\": needs a Krylov method, but solver.petsc.ksp_type = "
                         "\"preonly\"; expected \"assembled\" or \"auto\"")
    if operator == "action" and bounds:
        raise SceneError("'solver.operator' = \"action\": not with bounded densities (a VI Newton on the "
                         "inactive set); expected \"assembled\" or \"auto\"")
    return operator == "action"


def _factored_fits(tangent, sol) -> bool:
    """"auto": the factored operator where it is the tangent and the scene leaves its PC and Krylov alone
    (the humerus's dominant arm, K = 3: 0.82 of the action's wall time, docs/benchmarks.md)."""
    mine = "pc_type" in sol.petsc or sol.petsc.get("ksp_type") == "preonly"
    return not isinstance(tangent, str) and not mine


def _factored_plan(tangent, bcs, sol, ndofs: int, reuse: int, bounds) -> SolverPlan:
    """solver.operator = "factored": GMRES on the factored K-case tangent (`tangent`:
    Model.factored_tangent()), preconditioned by one MUMPS factorisation for every case (case_operator.py);
    refused in one line where it is not the tangent."""
    from bone_dolfinx.case_operator import CaseOperator

    why = tangent if isinstance(tangent, str) else \
        (None if bounds is None else "no density bounds as variables (a VI Newton)")
    if why is not None:
        raise SceneError(f"'solver.operator' = \"factored\": needs {why}; expected \"auto\", \"action\" or "
                         f"\"assembled\"")
    if sol.petsc.get("ksp_type") == "preonly" or "pc_type" in sol.petsc:
        raise SceneError("'solver.operator' = \"factored\": brings its own preconditioner and needs a Krylov "
                         "method; expected no solver.petsc ksp_type = \"preonly\" or pc_type")
    # the Krylov options of the reused-LU path (GMRES to 1e-10: the exact Newton direction); our own PC
    krylov = default_parameters(ndofs, "lu", symmetric=False, reuse=max(reuse, REUSE_EXTRA))
    # one factorisation for all cases: twice block Jacobi's Krylov iterations (docs/benchmarks.md)
    krylov |= {"ksp_max_it": 200, "ksp_gmres_restart": 200}
    options = {k: v for k, v in krylov.items() if not k.startswith(("pc_", "fieldsplit_"))} | sol.petsc
    return SolverPlan(options, reuse=reuse, predictor=sol.predictor, case_operator=CaseOperator(tangent, bcs))
