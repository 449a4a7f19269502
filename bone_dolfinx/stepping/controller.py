"""Step control, in plain Python (no dolfinx): the load ramp and hold, step cuts, adaptive Δt, error control
and the equilibrium stop.

The controller owns the clock (step, t, load factor) and decides which step to try next; a :class:`Stepper`
does the numerics of one try. A try that fails is undone by the stepper and retried by the controller as two
half steps (half Δt, half the load increment), recursively, up to `max_cuts` times; then StepFailure. With
time.adaptive the hold steps grow by dt_growth after each step that needed no cut (implicit Euler is
unconditionally stable), up to dt_limit; with time.error_tol as well, Δt follows implicit Euler's local
error estimate instead and a hold step above the tolerance is undone and redone shorter.
"""

import logging
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol

from bone_dolfinx.errors import StepFailure

__all__ = ["Attempt", "StepResult", "Stepper", "StepController", "schedule"]

logger = logging.getLogger(__name__)


@dataclass
class Attempt:
    """What one try of a step gives. On failure the stepper has already restored the state it started from."""

    ok: bool
    newton_iterations: int
    residual_norms: list = field(default_factory=list)
    linear_iterations: int = 0
    problem: str = ""
    max_density_change: float = 0.0
    rate: Any = None  # Δρ/Δt per density value (opaque here; compared by Stepper.max_difference)
    kind: str = ""  # of a failure: "newton", "local", "inversion", "bound" (a spurious bounded state)
    density_at_bound: int = 0  # density values at a bound (active: checked by the stepper)
    bound_mass: float | None = None  # the mass the bounds added (Model.bound_mass; None: not measured)


@dataclass
class StepResult:
    """An accepted step: possibly made of cut sub-steps, possibly redone after an error estimate."""

    step: int
    t: float
    dt: float
    load_factor: float
    newton_iterations: int  # every Newton iteration of the step: failed, cut and rejected tries included
    residual_norms: list
    linear_iterations: int  # the same, of the linear solver
    max_density_change: float
    cuts: int
    rate: Any = None
    error_estimate: float | None = None
    rejected: int = 0
    failures: dict = field(default_factory=dict)  # kind -> failed tries of this step (each cut)
    density_at_bound: int = 0
    bound_mass: float | None = None  # summed over the step's accepted sub-steps


class Stepper(Protocol):
    # rtol: a looser Newton tolerance for this try (None: the scene's solver.rtol); fresh: a fresh
    # preconditioner for its first linear solve (not one reused from a step of another Δt)
    def attempt(self, t0: float, t1: float, load_factor: float, rtol: float | None = None,
                fresh: bool = False) -> Attempt: ...
    def snapshot(self) -> Any: ...  # the model's state, to undo an accepted step
    def restore(self, snapshot: Any) -> None: ...
    def max_difference(self, a: Any, b: Any) -> float: ...  # max |a − b| over every value (every rank)


def schedule(load_steps: int, hold_steps: int, dt: float, load_dt_scale: float = 1.0) -> list:
    """(time, load factor) at the end of each step; the load steps are load_dt_scale × dt long."""
    steps, t = [], 0.0
    for i in range(1, load_steps + hold_steps + 1):
        lf = min(i / load_steps, 1.0) if load_steps > 0 else 1.0
        t += dt * (load_dt_scale if i <= load_steps else 1.0)
        steps.append((t, lf))
    return steps


#: time.mode = "equilibrium": the Δt of the step after the load steps, in units of time.dt (Δt → ∞) ...
EQUILIBRIUM_DT = 1e12
#: ... reached by a pseudo-transient continuation whose steps grow by this factor (30 and 100 measured on the
#: 50k humerus: fewer steps, but the last then took 12 and 9 Newton iterations: 24 and 22 in all, not 19) ...
CONTINUATION_GROWTH = 10.0
#: ... which tries the rest in one step (once) after a part whose max|Δρ| fell below this fraction of ρ*.
JUMP_BELOW = 1e-3
#: The continuation's steps are first one Newton iteration each: converged to this relative residual only
#: (one that halves the residual), as Kelley & Keyes' (1998) pseudo-transient continuation takes them; after
#: a failed one, to CAREFUL_RTOL; the load steps to LOAD_RTOL (each, or the scene's solver.rtol if looser).
#: Only the last state is the answer: the steps before it feed it through ρ_n, which a step of Δt = 1e12 dt
#: forgets to 1e-12, so the equilibrium is the same to the last step's tolerance (docs/benchmarks.md,
#: "Biological equilibrium": the 50k humerus 34 → 19 Newton iterations, the distance to the time history
#: unchanged).
CONTINUATION_RTOL = 0.5
CAREFUL_RTOL = 1e-3
LOAD_RTOL = 0.1
#: A one-iteration continuation step that fails is halved this many times before the continuation falls back
#: (the femur's Δt = 100 dt fails with NaN and its halves pass; the 328k humerus's 1e4 dt fails at any Δt).
LOOSE_HALVINGS = 1


def equilibrium_schedule(time) -> list:
    """time.mode = "equilibrium": the load steps as given (Δt = load_dt_scale × dt: the density hardly
    moves, the ramp is Newton's continuation in the load), then one implicit-Euler step of
    Δt = EQUILIBRIUM_DT × dt. Its local equation ρ − ρ_n = Δt c[(ρ/ρ*)^(n−m) ψ_neo − ψ*] is the steady
    state's: the source left is |ρ − ρ_n|/Δt, 1e-12 of ρ/dt; at an active bound the complementarity check of
    every step holds (docs/model.md, "Biological equilibrium directly")."""
    steps = schedule(time.load_steps, 0, time.dt, time.load_dt_scale)
    t = steps[-1][0] if steps else 0.0
    return steps + [(t + EQUILIBRIUM_DT * time.dt, 1.0)]


class StepController:
    """`time`: the scene's time section (dt, load_steps, hold_steps, load_dt_scale, adaptive, dt_growth,
    dt_limit, error_tol, equilibrium_rate, mode); `reference`: ρ*, the scale of time.error_tol."""

    MAX_REJECTIONS = 10

    def __init__(self, time, max_cuts: int, reference: float, stepper: Stepper):
        self.time, self.max_cuts, self.reference, self.stepper = time, max_cuts, reference, stepper
        self.equilibrium = time.mode == "equilibrium"
        self.fixed = equilibrium_schedule(time) if self.equilibrium else \
            schedule(time.load_steps, time.hold_steps, time.dt, time.load_dt_scale)
        self.step, self.t, self.load_factor = 0, 0.0, 0.0
        self.last: StepResult | None = None  # the last accepted step
        self.last_rate = None  # (rate, Δt) of the last uncut hold step, under time.error_tol

    @property
    def total(self) -> int:
        """Steps of the fixed schedule (what a progress bar counts towards)."""
        return len(self.fixed)

    def resume(self, step: int, t: float, load_factor: float, last: StepResult | None,
               last_rate=None) -> None:
        """Continue after `step` (a restart from a checkpoint)."""
        self.step, self.t, self.load_factor, self.last, self.last_rate = step, t, load_factor, last, last_rate

    # --- which step next ------------------------------------------------------------------------------------
    def targets(self) -> Iterator[tuple[float, float]]:
        """(t, load factor) at the end of each next step: the fixed schedule, or with time.adaptive the load
        steps as scheduled and then hold steps of growing Δt until the schedule's end time."""
        tm = self.time
        if not tm.adaptive or self.equilibrium:
            yield from self.fixed[self.step:]  # after a restart: from the checkpoint's step on
            return
        t_end = self.fixed[-1][0]
        while self.step < tm.load_steps:
            yield self.fixed[self.step]
        while self.t < t_end * (1 - 1e-12):
            yield (min(self.t + min(self._next_dt(), tm.dt_limit), t_end), 1.0)

    def _next_dt(self) -> float:
        tm, last = self.time, self.last
        if last is None or last.step <= tm.load_steps:
            return tm.dt
        if last.cuts:
            return last.dt
        if last.error_estimate is not None:  # time.error_tol: the step the estimate allows
            return last.dt * self._dt_factor(last.error_estimate, tm.dt_growth)
        return last.dt * tm.dt_growth

    # --- one step -------------------------------------------------------------------------------------------
    def take(self, t1: float, lf1: float) -> StepResult:
        """Advance to (t1, lf1) with cuts and, for hold steps under time.error_tol, error control."""
        t0, tol = self.t, self.tolerance
        hold = self.step >= self.time.load_steps
        control = tol > 0 and hold and not self.equilibrium
        rejected, newton, linear = 0, 0, 0
        while True:
            snap = (self.stepper.snapshot(), self.t, self.load_factor) if control else None
            if self.equilibrium:  # the load steps only lead to the equilibrium step: LOAD_RTOL
                result = self._continued(t1) if hold else self._advance(t1, lf1, rtol=LOAD_RTOL)
            else:
                result = self._advance(t1, lf1)
            estimate = self._error_estimate(result, t1 - t0) if control else None
            if estimate is None or estimate <= tol:
                break
            if rejected == self.MAX_REJECTIONS:
                logger.warning("step %d: local error estimate %.3g still > time.error_tol × ρ* = %.3g after "
                               "%d shorter retries; accepting it", self.step + 1, estimate, tol, rejected)
                break
            logger.info("step %d: local error estimate %.3g > %.3g; redoing it with a smaller step",
                        self.step + 1, estimate, tol)
            rejected += 1
            newton += result.newton_iterations
            linear += result.linear_iterations
            self.stepper.restore(snap[0])
            self.t, self.load_factor = snap[1], snap[2]
            t1 = t0 + (t1 - t0) * self._dt_factor(estimate, 1.0)
        self.step += 1
        out = StepResult(step=self.step, t=self.t, dt=t1 - t0, load_factor=self.load_factor,
                         newton_iterations=result.newton_iterations + newton,
                         residual_norms=result.residual_norms,
                         linear_iterations=result.linear_iterations + linear,
                         max_density_change=result.max_density_change, cuts=result.cuts, rate=result.rate,
                         error_estimate=estimate, rejected=rejected,
                         failures=dict(sorted(result.failures.items())),
                         density_at_bound=result.density_at_bound, bound_mass=result.bound_mass)
        self.last_rate = (result.rate, t1 - t0) if control and not result.cuts else None
        self.last = out
        return out

    def _advance(self, t1: float, lf1: float, depth: int = 0, rtol: float | None = None,
                 fresh: bool = False):
        """One try; on failure two half steps, recursively. Returns a StepResult-like record (cuts
        counted). `rtol`: the tries' Newton tolerance if looser than the scene's; `fresh`: each try with a
        fresh preconditioner."""
        attempt = self.stepper.attempt(self.t, t1, lf1, rtol, fresh)
        if attempt.ok:
            self.t, self.load_factor = t1, lf1
            return _accepted(attempt)
        if depth >= self.max_cuts:
            raise StepFailure(f"step {self.step + 1} (t = {t1:g}): {attempt.problem} "
                              f"after {depth} step cuts")
        logger.info("step %d: %s; cutting the step", self.step + 1, attempt.problem)
        t_mid, lf_mid = 0.5 * (self.t + t1), 0.5 * (self.load_factor + lf1)
        first = self._advance(t_mid, lf_mid, depth + 1, rtol, fresh)
        second = self._advance(t1, lf1, depth + 1, rtol, fresh)
        return _combined([first, second], lost=[_failed(attempt)], cuts=1 + first.cuts + second.cuts)

    def _continued(self, t1: float):
        """The equilibrium step as a pseudo-transient continuation: steps of Δt = dt, g dt, g² dt, …
        (g = CONTINUATION_GROWTH), the last ending at t1, each with a fresh preconditioner (Δt changes
        tenfold from one to the next: a preconditioner reused across that failed and was redone on 3 of the
        50k humerus's 12 steps).

        Each step is first one Newton iteration — CONTINUATION_RTOL, one pseudo-time step per Newton step as
        in Kelley & Keyes (1998) —, halved LOOSE_HALVINGS times at most. If such a step fails (the
        unconverged iterates left Newton's basin: on the 328k humerus CG failed at Δt = 1e4 dt and at every
        cut; undoing only the loose step before it was not enough there: the converged Δt = 1e3 dt from the
        loose 100 dt state failed at every cut too), the state goes back to the start of the continuation
        and it begins again converged (CAREFUL_RTOL), with the usual cuts: the loose steps' iterations are
        lost, the result is that of the converged continuation. Once a step's max|Δρ| ≤ JUMP_BELOW ρ*, one
        try of the rest (if it fails, the continuation goes on). The step ending at t1 and the jump to the
        scene's tolerance. Its steps count as cuts; the iterations of failed tries and of undone steps count.

        Why no try of the whole Δt first (as before 2026-12-25): where it converged it cost about as much as
        the continuation on the default humerus (phase II 15 Newton iterations against 14, phase III 17
        against 12) and less once on the 328k humerus (19 against the fallen-back continuation's 26), and
        where it failed (the 50k humerus, the femur, the 328k humerus the day before) its iterations were
        lost: docs/benchmarks.md."""
        logger.info("step %d: pseudo-transient continuation to the equilibrium", self.step + 1)
        parts, lost, dt, jumps = [], [], self.time.dt, 0
        loose, start = True, (self.stepper.snapshot(), self.t)
        while self.t < t1:
            end = t1 if self.t + 2 * dt > t1 else self.t + dt  # the rest in one step rather than a sliver
            if loose and end < t1:
                ok, tries = self._loose(end, LOOSE_HALVINGS)
                if not ok:  # back to the start, and from there converged
                    lost += parts + tries
                    parts, loose, dt = [], False, self.time.dt
                    self.stepper.restore(start[0])
                    self.t = start[1]
                    logger.info("step %d: a one-iteration continuation step failed; the continuation "
                                "begins again, converged", self.step + 1)
                    continue
                parts += tries
            else:
                parts.append(self._advance(end, 1.0, rtol=None if end == t1 else CAREFUL_RTOL, fresh=True))
            logger.info("step %d: continuation to t = %g: %d Newton iterations, %d cuts, max|Δρ| = %.3g",
                        self.step + 1, self.t, parts[-1].newton_iterations, parts[-1].cuts,
                        parts[-1].max_density_change)
            dt *= CONTINUATION_GROWTH
            if self.t < t1 and not jumps and parts[-1].max_density_change <= JUMP_BELOW * self.reference:
                jumps += 1  # near the steady state: the rest in one try (once)
                jump = self.stepper.attempt(self.t, t1, 1.0, None, True)
                if jump.ok:
                    self.t = t1
                    parts.append(_accepted(jump))
                else:
                    lost.append(_failed(jump))
        return _combined(parts, lost, cuts=len(parts) + len(lost) + sum(p.cuts for p in parts + lost))

    def _loose(self, end: float, halvings: int) -> tuple[bool, list]:
        """A loose continuation step to `end` (CONTINUATION_RTOL, fresh preconditioner); if it fails, its two
        halves, `halvings` times deep. Returns whether it reached `end`, and every try as a part."""
        attempt = self.stepper.attempt(self.t, end, 1.0, CONTINUATION_RTOL, True)
        if attempt.ok:
            self.t = end
            return True, [_accepted(attempt)]
        if halvings == 0:
            return False, [_failed(attempt)]
        ok, first = self._loose(0.5 * (self.t + end), halvings - 1)
        if not ok:
            return False, [_failed(attempt)] + first
        ok, second = self._loose(end, halvings - 1)
        return ok, [_failed(attempt)] + first + second

    # --- local error control (time.error_tol) ---------------------------------------------------------------
    @property
    def tolerance(self) -> float:
        """Local density error allowed per unit time: time.error_tol × ρ* (0: no control)."""
        return self.time.error_tol * self.reference if self.time.adaptive else 0.0

    def _dt_factor(self, error: float, growth: float) -> float:
        """Error per unit time of a first-order method ∝ Δt, so Δt ∝ tol/e; safety 0.9, within [0.2, growth].
        (Per unit time rather than per step: the final error then stays below about tol × duration.)"""
        if error <= 0.0:
            return growth
        return min(growth, max(0.2, 0.9 * self.tolerance / error))

    def _error_estimate(self, result, dt: float) -> float | None:
        """Implicit Euler's local error per unit time, Δt/2·max|ρ̈|, with
        ρ̈ ≈ 2(r_n − r_{n−1})/(Δt_n + Δt_{n−1}) from this and the previous hold step's rates r = Δρ/Δt;
        None without a previous uncut hold step."""
        if self.last_rate is None or result.cuts:
            return None
        rate0, dt0 = self.last_rate
        return self.stepper.max_difference(result.rate, rate0) * dt / (dt + dt0)

    def at_equilibrium(self, result: StepResult) -> bool:
        """Biological equilibrium: a full-load step with max|Δρ|/Δt below time.equilibrium_rate."""
        rate = self.time.equilibrium_rate
        return rate > 0 and result.load_factor >= 1.0 and result.max_density_change < rate * result.dt \
            and not self.equilibrium  # time.mode = "equilibrium" ends after its one step anyway


def added(*masses):
    """The sum of sub-steps' bound masses; None when no sub-step measured one."""
    known = [m for m in masses if m is not None]
    return sum(known) if known else None


def _accepted(a: Attempt) -> "_Advance":
    return _Advance(a.newton_iterations, a.residual_norms, a.linear_iterations, a.max_density_change, a.rate,
                    0, {}, a.density_at_bound, a.bound_mass)


def _combined(parts: list, lost: list, cuts: int) -> "_Advance":
    """One step made of accepted `parts` (in order) and `lost` tries (failed, or undone): every try's Newton
    and linear iterations and failures count (the work done); the density change, bound mass and end state
    are the accepted parts'."""
    last = parts[-1]
    failures = sum((Counter(p.failures) for p in parts + lost), Counter())
    return _Advance(sum(p.newton_iterations for p in parts + lost), last.residual_norms,
                    sum(p.linear_iterations for p in parts + lost), sum(p.max_density_change for p in parts),
                    last.rate, cuts, dict(failures), last.density_at_bound,
                    added(*(p.bound_mass for p in parts)))


def _failed(a: Attempt) -> "_Advance":
    """A failed try as a part that changed nothing: its iterations and its failure count."""
    return _Advance(a.newton_iterations, a.residual_norms, a.linear_iterations, 0.0, None, 0,
                    {a.kind or "other": 1}, 0, None)


@dataclass
class _Advance:
    newton_iterations: int
    residual_norms: list
    linear_iterations: int
    max_density_change: float
    rate: Any
    cuts: int
    failures: dict
    density_at_bound: int
    bound_mass: float | None
