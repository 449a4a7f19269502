"""One try of a step on a model with the Newton solver: the numerics behind StepController (controller.py).

A try fails — and is undone — when Newton does not converge, when the local density Newton fails or gives
NaN/Inf, or when an element is inverted (min J ≤ 0) at the converged state.
"""

from mpi4py import MPI

import numpy as np

from bone_dolfinx.models.base import owned_size
from bone_dolfinx.stepping.controller import Attempt
from bone_dolfinx.stepping.predictor import Predictor

__all__ = ["ModelStepper"]


class ModelStepper:
    """Implements controller.Stepper for a model (models.base.Model) and its NewtonSolver."""

    def __init__(self, model, solver):
        self.model, self.solver, self.comm = model, solver, model.comm
        self.predictor = Predictor(model, solver)

    def forget(self) -> None:
        """Start the next step as a fresh run would (after a checkpoint): no extrapolation from earlier
        steps, a fresh preconditioner — so a restart from here repeats the run bitwise."""
        self.predictor.forget()
        self.solver.reset_preconditioner()

    def attempt(self, t0: float, t1: float, load_factor: float, rtol: float | None = None,
                fresh: bool = False) -> Attempt:
        if fresh:
            self.solver.reset_preconditioner()
        if rtol is None or rtol <= self.solver.tolerances[0]:
            return self._attempt(t0, t1, load_factor)
        scene = self.solver.tolerances
        self.solver.set_tolerances(rtol, *scene[1:])
        try:
            return self._attempt(t0, t1, load_factor)
        finally:
            self.solver.set_tolerances(*scene)

    def _attempt(self, t0: float, t1: float, load_factor: float) -> Attempt:
        m = self.model
        m.dt.value = t1 - t0
        m.load_factor.value = load_factor
        m.time.value = t1  # expression tractions: at the end of the step (implicit Euler)
        u_old = m.unknown.x.array.copy()
        m.rho_k.x.array[:] = m.rho_n.x.array
        self.predictor.apply(t0, t1, load_factor)
        converged, its, reason = self.solver.solve()
        if not converged and self.solver.stale_failure:
            # The linear solve failed with a reused preconditioner (SolverPlan.reuse): the same try again
            # with a fresh one, from the same start — not a step cut, which would change the time steps.
            m.unknown.x.array[:] = u_old
            m.rho_k.x.array[:] = m.rho_n.x.array
            converged, more, reason = self.solver.solve(fresh=True)
            its += more
        norms = list(self.solver.residual_norms)
        kind, problem, at_bound = "newton", None, 0
        if not converged:
            problem = self._newton_problem(reason)
        else:
            kind, problem, at_bound = self._state_problem()
        if problem is not None:
            m.unknown.x.array[:] = u_old
            m.rho_k.x.array[:] = m.rho_n.x.array
            return Attempt(ok=False, newton_iterations=its, residual_norms=norms, problem=problem, kind=kind)
        n = owned_size(m.rho_k)
        delta = m.rho_k.x.array[:n] - m.rho_n.x.array[:n]
        change = np.max(np.abs(delta), initial=0.0)
        bound_mass = m.bound_mass()  # before ρ_n ← ρ: it compares the two
        m.accept()
        self.predictor.accepted(t1, load_factor)
        return Attempt(ok=True, newton_iterations=its, residual_norms=norms,
                       linear_iterations=self.solver.linear_iterations, rate=delta / (t1 - t0),
                       max_density_change=self.comm.allreduce(float(change), op=MPI.MAX),
                       density_at_bound=at_bound, bound_mass=bound_mass)

    def _newton_problem(self, reason: str) -> str:
        """Why Newton failed; says so when its last iterate is inverted or NaN."""
        problem = f"Newton did not converge ({reason})"
        J = self.model.min_jacobian()
        if not np.isfinite(J):
            problem += f"; its last iterate has NaN/Inf (min J = {J:g})"
        elif J <= 0.0:
            problem += f"; its last iterate is inverted (element inversion, min J = {J:.3g} <= 0)"
        return problem

    def _state_problem(self) -> tuple[str, str | None, int]:
        """After Newton converged: finish the local density Newton, then check the state (finite, not
        inverted, every density value solving its bounded equation). Returns (kind, problem, at bound)."""
        m = self.model
        local_its = m.finish_local_newton()
        finite = bool(np.all(np.isfinite(m.rho_k.x.array)))
        if local_its < 0 or not self.comm.allreduce(finite, op=MPI.LAND):
            return "local", "local density Newton did not converge or gave NaN/Inf", 0
        J = m.min_jacobian()
        if J <= 0.0 or not np.isfinite(J):
            return "inversion", f"element inversion (min J = {J:.3g} <= 0)", 0
        problem, at_bound = m.check_density()
        return "bound", problem, at_bound

    # --- undo (error control) -------------------------------------------------------------------------------
    def snapshot(self):
        """The state a checkpoint holds (Model.state_functions), in memory."""
        return [(f, f.x.array.copy()) for f in self.model.state_functions().values()]

    def restore(self, snapshot) -> None:
        for f, a in snapshot:
            f.x.array[:] = a
        self.model.settle()
        self.predictor.forget()

    def max_difference(self, a, b) -> float:
        return self.comm.allreduce(float(np.max(np.abs(a - b), initial=0.0)), op=MPI.MAX)
