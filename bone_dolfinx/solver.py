"""PETSc SNES for the displacement problem: options under one prefix, monitors, preconditioner reuse; what it
is built from is the solver plan (solver_plan.py)."""

import logging

from petsc4py import PETSc

import dolfinx.fem as fem
import dolfinx.fem.petsc
import numpy as np

from bone_dolfinx import compat
from bone_dolfinx.solver_plan import SolverPlan, default_parameters, global_size
from bone_dolfinx.tangent_action import TangentAction

__all__ = ["NewtonSolver", "PREFIX", "default_parameters", "global_size"]

logger = logging.getLogger(__name__)

PREFIX = "bone_dolfinx_"


class NewtonSolver:
    """SNES on F(u) = 0 with Jacobian J.

    The SNES works on its own vector x; both callbacks copy x into u first (solving straight into
    u.x.petsc_vec breaks the line search in dolfinx 0.9). `before_residual(u)` runs after the copy and
    before assembly: the density model refreshes its local Newton iterate there.
    """

    # A Newton that stops at the round-off floor (the line search can no longer decrease ||F||) after
    # reducing ||F|| by this factor has converged as far as double precision allows.
    STAGNATION_RTOL = 1e-9

    def __init__(self, F, J, u, bcs, plan: SolverPlan, before_residual=None, load=None):
        """`plan`: the PETSc options, reuse, predictor, operator, field splits, near-nullspace and bounds
        (solver_plan.py). `load`: the external-force linear form (at the current load factor): its norm is
        the force scale the relative tolerances refer to, so that they mean the same in any units and at any
        stiffness."""
        self.plan = plan
        self.fields = plan.fields or []
        self.bounds = plan.bounds
        self.predictor = plan.predictor and plan.bounds is None
        self.F_form, self.J_form = fem.form(F), fem.form(J)
        self.load_form = fem.form(load) if load is not None else None
        self.load_norm = 0.0
        self.u, self.bcs = u, bcs
        self.before_residual = before_residual
        self.A = dolfinx.fem.petsc.create_matrix(self.J_form)
        self.action = TangentAction(J, u, bcs) if plan.action else None
        self.case_operator = plan.case_operator  # solver.operator = "factored": operator and preconditioner
        if plan.near_nullspace is not None:
            self.A.setNearNullSpace(plan.near_nullspace)
        self.residual_norms: list[float] = []
        self.scale = 0.0  # largest initial ||F|| seen: the load scale that round-off is measured against
        self.fresh_setups = self.reused_solves = 0  # totals of the solver's life (benchmarks report them)
        # Newton linearisations (tangent + linear solve) of the solver's life, failed tries included: a try
        # that ends in NaN at its first step counts 0 Newton iterations but cost one of these
        self.linearisations = 0
        self.stale_failure = False  # the last solve failed with a reused preconditioner: retry it fresh
        self._options, self._tolerances = plan.options, None
        self._create_snes()

    def _create_snes(self) -> None:
        """The SNES with its residual vector b and solution vector x (again after a PETSc error)."""
        self.b = compat.create_vector(self.F_form)
        self.x = self.u.x.petsc_vec.copy()
        snes = PETSc.SNES().create(self.u.function_space.mesh.comm)
        snes.setOptionsPrefix(PREFIX)
        snes.setFunction(self.form_residual, self.b)
        if self.case_operator is not None:  # its shell is operator and preconditioning matrix (unused)
            snes.setJacobian(self.form_jacobian, self.case_operator.mat, self.case_operator.mat)
        else:
            snes.setJacobian(self.form_jacobian, self.A if self.action is None else self.action.mat, self.A)
        snes.setMonitor(lambda _snes, _it, norm: self.residual_norms.append(float(norm)))
        snes.setConvergenceTest(self._converged)
        self.snes = snes
        if self._options.get("pc_type") == "fieldsplit" and self.fields:
            pc = snes.getKSP().getPC()
            pc.setType("fieldsplit")
            pc.setFieldSplitIS(*[(name, index_set) for name, index_set, _ in self.fields])
            for _, index_set, nullspace in self.fields:
                if nullspace is not None:  # PCFieldSplit gives it to the block's matrix (and so to GAMG)
                    index_set.compose("nearnullspace", nullspace)
        self.set_options(self._options)
        if self.case_operator is not None:
            pc = snes.getKSP().getPC()
            pc.setType(PETSc.PC.Type.PYTHON)
            pc.setPythonContext(self.case_operator)
        if self.bounds is not None:
            snes.setVariableBounds(*self.bounds)
            snes.setConvergenceTest(self._converged)  # the VI type installs its own test: ours again
        if self._tolerances is not None:
            self.set_tolerances(*self._tolerances)

    def set_options(self, options: dict) -> None:
        """PETSc options under PREFIX (only PETSc's own keys)."""
        self._options = options
        self._force_iteration = str(options.get("snes_force_iteration", False)).lower() in ("1", "true")
        # Reuse only where the Krylov solve corrects a stale preconditioner: not with preonly (the direction
        # would be inexact), not in a VI Newton (the reduced system changes with the active set).
        reuse = self.plan.reuse
        self.reuse_extra = reuse if reuse > 0 and options.get("ksp_type", "gmres") != "preonly" \
            and self.bounds is None else 0
        self.reset_preconditioner()
        opts = PETSc.Options()
        try:
            for key, value in options.items():
                opts[PREFIX + key] = value
            self.snes.setFromOptions()
            self.snes.getKSP().setFromOptions()
        finally:
            # Leave the global options database clean for the next solver in this process — but the options
            # of fieldsplit blocks are read when the preconditioner is first set up (in the first solve).
            self._pending = [key for key in options if key.startswith("fieldsplit_")]
            for key in options:
                if key not in self._pending:
                    opts.delValue(PREFIX + key)

    def _clear_pending(self) -> None:
        opts = PETSc.Options()
        for key in self._pending:
            opts.delValue(PREFIX + key)
        self._pending = []

    @property
    def tolerances(self) -> tuple:
        """(rtol, atol, max_it) as set_tolerances set them."""
        if self._tolerances is not None:
            return self._tolerances
        rtol, atol, _, max_it = self.snes.getTolerances()
        return rtol, atol, max_it

    def set_tolerances(self, rtol: float, atol: float, max_it: int) -> None:
        self._tolerances = (rtol, atol, max_it)
        self.snes.setTolerances(rtol=rtol, atol=atol, max_it=max_it)

    def _converged(self, snes, it, norms):
        """||F|| ≤ max(atol, rtol × max(||F_0||, ||f_ext||)), the step test, and a stop at the round-off
        floor.

        Relative to the larger of the step's initial residual and the external force of the step, so a hold
        step (tiny ||F_0||) converges to rtol of the load, in any units and at any stiffness; solver.atol
        (absolute, unit-dependent) is off by default. Once ||F|| is below STAGNATION_RTOL × the load scale
        and no longer halves per iteration, more iterations only burn time.
        """
        xnorm, ynorm, fnorm = norms
        R = PETSc.SNES.ConvergedReason
        rtol, atol, stol, max_it = snes.getTolerances()
        if it == 0:
            self._f0 = fnorm
            self.scale = max(self.scale, fnorm) if np.isfinite(fnorm) else self.scale
            self._prev = np.inf
        if not np.isfinite(fnorm):
            return R.DIVERGED_FNORM_NAN
        reason = R.ITERATING
        if it == 0 and fnorm == 0.0 and self.bounds is not None:
            # a VI whose every bounded entry is active with a zero reduced residual is solved; a forced
            # iteration would ask its line search for a step along a zero direction (and fail)
            return R.CONVERGED_FNORM_ABS
        if it > 0 or not self._force_iteration:
            if fnorm <= atol:
                reason = R.CONVERGED_FNORM_ABS
            elif fnorm <= rtol * max(self._f0, self.load_norm):
                reason = R.CONVERGED_FNORM_RELATIVE
            elif it > 0 and ynorm <= stol * xnorm:
                reason = R.CONVERGED_SNORM_RELATIVE
            elif it > 1 and fnorm <= self.STAGNATION_RTOL * self._load_scale and fnorm > 0.5 * self._prev:
                reason = R.CONVERGED_SNORM_RELATIVE  # round-off floor: no further progress possible
            elif it >= max_it:
                reason = R.DIVERGED_MAX_IT
        self._prev = fnorm
        return reason

    @property
    def _load_scale(self) -> float:
        return max(self.scale, self.load_norm)

    def _measure_load(self) -> None:
        """||f_ext|| at the current load factor, Dirichlet rows excluded (0 without loads)."""
        if self.load_form is None:
            return
        f = dolfinx.fem.petsc.assemble_vector(self.load_form)
        f.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        dolfinx.fem.petsc.set_bc(f, self.bcs, None, 0.0)  # x0 = None, alpha = 0: the rows become 0
        self.load_norm = f.norm()
        f.destroy()

    def _copy_in(self, x):
        x.copy(self.u.x.petsc_vec)
        self.u.x.petsc_vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)

    def form_residual(self, snes, x, b):
        """The SNES residual callback: b = F(x) (after before_residual), lifted and with the BCs applied."""
        self._copy_in(x)
        if self.before_residual is not None:
            self.before_residual()
        with b.localForm() as b_local:
            b_local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(b, self.F_form)
        dolfinx.fem.petsc.apply_lifting(b, [self.J_form], bcs=[self.bcs], x0=[x], alpha=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        dolfinx.fem.petsc.set_bc(b, self.bcs, x, -1.0)

    def residual_norm(self) -> float:
        """||F|| at the current unknown (after before_residual), as the SNES's first residual would be."""
        self.u.x.petsc_vec.copy(self.x)
        self.form_residual(self.snes, self.x, self.b)
        return self.b.norm()

    def form_jacobian(self, snes, x, A, P):
        """The SNES Jacobian callback: whether the next linear solve reuses the preconditioner; P = J(x) with
        the BCs (A is P, or the tangent action, which reads the state just copied in: then P is assembled
        only for a fresh preconditioner)."""
        self._copy_in(x)
        self.linearisations += 1
        fresh = self._choose_preconditioner()
        if self.case_operator is not None:  # its matrices at the state just copied in; the coupled one never
            self.case_operator.refresh()
            if fresh:
                self.case_operator.setup_preconditioner()
            return
        if self.action is None or fresh:
            P.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(P, self.J_form, bcs=self.bcs)
            P.assemble()

    # --- preconditioner reuse (SolverPlan.reuse) ---------------------------------------------------------
    def reset_preconditioner(self) -> None:
        """The next linear solve builds a fresh preconditioner."""
        self._fresh_next, self._last_fresh, self._solved_since, self._fresh_its = True, True, False, 0
        self._fresh_only = False

    def _choose_preconditioner(self) -> bool:
        """Once per Newton iteration, after the previous linear solve (if any): reuse the preconditioner
        unless that solve failed or took more than reuse_extra Krylov iterations beyond the last fresh one's.
        Deterministic (iteration counts, not timings), so a run repeats exactly. Returns whether it is
        fresh."""
        if not self.reuse_extra:
            return True
        ksp = self.snes.getKSP()
        if self._fresh_only:  # the retry after a stale preconditioner failed: fresh every iteration
            compat.set_lag_preconditioner(self.snes, -2)
            self.fresh_setups += 1
            return True
        if self._solved_since:  # a linear solve ran since the last call
            its, ok = ksp.getIterationNumber(), ksp.getConvergedReason() > 0
            if self._last_fresh:
                self._fresh_its = its
            if not ok or its > self._fresh_its + self.reuse_extra:
                self._fresh_next = True
        fresh = self._fresh_next
        self._fresh_next, self._last_fresh, self._solved_since = False, fresh, True
        if fresh:
            self.fresh_setups += 1
        else:
            self.reused_solves += 1
        # SNESComputeJacobian sets the KSP's reuse flag after this callback from its lag: -2 = rebuild once,
        # -1 = reuse
        compat.set_lag_preconditioner(self.snes, -2 if fresh else -1)
        return fresh

    def solve(self, fresh: bool = False) -> tuple[bool, int, str]:
        """Newton from the current u. Returns (converged, iterations, PETSc reason name). `fresh`: a fresh
        preconditioner at every Newton iteration (the retry after a reused one failed, stale_failure)."""
        self.residual_norms = []
        self._measure_load()
        self.u.x.petsc_vec.copy(self.x)
        reused0, self.stale_failure, self._fresh_only = self.reused_solves, False, fresh
        try:
            self.snes.solve(None, self.x)
            self._clear_pending()
        except PETSc.Error as e:
            # E.g. MUMPS on a singular or NaN tangent (a density weight (ρ/ρ*)^n that underflows to 0):
            # a failed step, which the caller cuts, not an exception out of the run.
            # The SNES leaves its vectors locked read-only after an error: the next solve gets new ones.
            lines = [s.strip().removeprefix("[0] ") for s in str(e).splitlines() if s.strip()]
            its = self.snes.getIterationNumber()
            self._create_snes()
            return False, its, f"PETSc error {e.ierr}: {lines[-1] if lines else e}"
        reason = self.snes.getConvergedReason()
        self._copy_in(self.x)
        names = {v: k for k, v in PETSc.SNES.ConvergedReason.__dict__.items() if isinstance(v, int)}
        norms = self.residual_norms
        finite = bool(norms) and all(np.isfinite(norms))
        converged = reason > 0 and finite
        name = names.get(reason, str(reason))
        shared = self.case_operator is not None and self.case_operator.shared
        linear_failure = reason == PETSc.SNES.ConvergedReason.DIVERGED_LINEAR_SOLVE
        if linear_failure and (self.reused_solves > reused0 or shared):
            # a reused preconditioner that no longer works, or one factorisation for all load cases that does
            # not do (the cases too unlike for their mean): the caller retries the step with a fresh one, one
            # factorisation per case from now on
            if shared:
                logger.info("GMRES failed on the load cases' shared factorisation: one per case from now on")
                self.case_operator.unshare()
            self.stale_failure = True
            self.reset_preconditioner()
        stalled = reason in (PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH,
                             PETSc.SNES.ConvergedReason.DIVERGED_MAX_IT)
        if not converged and finite and stalled and norms[-1] <= max(self.STAGNATION_RTOL * self._load_scale,
                                                                     self.snes.getTolerances()[1]):
            converged, name = True, f"CONVERGED_AT_ROUNDOFF ({name} at ||F|| = {norms[-1]:.2e})"
            logger.info("Newton stopped at the round-off floor: %s", name)
        return converged, self.snes.getIterationNumber(), name

    @property
    def linear_iterations(self) -> int:
        return self.snes.getLinearSolveIterations()

    def destroy(self):
        self._clear_pending()  # fieldsplit options of a solver that never solved: not for the next one
        if self.action is not None:
            self.action.close()
        if self.case_operator is not None:
            self.case_operator.close()
        self.snes.destroy()
        self.A.destroy()
        self.b.destroy()
        self.x.destroy()
