"""StepController (bone_dolfinx.stepping.controller) on a fake stepper: pure Python, no dolfinx.

The fake model is the 0-D relaxation dρ/dt = k (λ ρ_eq − ρ) integrated by implicit Euler, whose step "fails"
(like a Newton divergence) when Δt exceeds `fail_above`; every expected number below is worked out by hand
from the cut and growth rules, not read off the controller.
"""

import math

import pytest

from bone_dolfinx.errors import StepFailure
from bone_dolfinx.scene.schema import Time
from bone_dolfinx.stepping.controller import (
    CAREFUL_RTOL,
    CONTINUATION_RTOL,
    EQUILIBRIUM_DT,
    LOAD_RTOL,
    Attempt,
    StepController,
    schedule,
)


class Relaxation:
    def __init__(self, k=1.0, rho_eq=2.0, fail_above=math.inf, fail_change=math.inf):
        self.k, self.rho_eq, self.fail_above, self.fail_change = k, rho_eq, fail_above, fail_change
        self.rho = 1.0
        self.tries = []  # (t0, t1, load factor) of every attempt
        self.rtols = []  # the Newton tolerance each attempt was asked for (None: the scene's)
        self.fresh = []  # whether each attempt was asked for a fresh preconditioner

    def attempt(self, t0, t1, load_factor, rtol=None, fresh=False):
        self.tries.append((t0, t1, load_factor))
        self.rtols.append(rtol)
        self.fresh.append(fresh)
        dt = t1 - t0
        if dt > self.fail_above * (1 + 1e-12):
            return Attempt(ok=False, newton_iterations=3, problem="Newton did not converge (fake)")
        new = (self.rho + dt * self.k * load_factor * self.rho_eq) / (1 + dt * self.k)
        if abs(new - self.rho) > self.fail_change:  # like Newton on a step that changes too much
            return Attempt(ok=False, newton_iterations=3, problem="Newton did not converge (fake)")
        rate, self.rho = (new - self.rho) / dt, new
        return Attempt(ok=True, newton_iterations=2, linear_iterations=1, rate=rate,
                       max_density_change=abs(rate) * dt)

    def snapshot(self):
        return self.rho

    def restore(self, snapshot):
        self.rho = snapshot

    def max_difference(self, a, b):
        return abs(a - b)


def run(controller):
    results = []
    for t1, lf1 in controller.targets():
        results.append(controller.take(t1, lf1))
        if controller.at_equilibrium(results[-1]):
            break
    return results


def test_fixed_schedule_is_followed_exactly():
    tm = Time(dt=2.0, load_steps=4, hold_steps=3, load_dt_scale=0.25)
    fake = Relaxation()
    results = run(StepController(tm, 4, 1.0, fake))
    assert [(r.t, r.load_factor) for r in results] == schedule(4, 3, 2.0, 0.25)
    assert [r.t for r in results] == pytest.approx([0.5, 1.0, 1.5, 2.0, 4.0, 6.0, 8.0])
    assert [lf for _, _, lf in fake.tries] == [0.25, 0.5, 0.75, 1.0, 1.0, 1.0, 1.0]
    assert all(r.cuts == 0 and r.error_estimate is None for r in results)


def test_a_step_that_fails_above_a_dt_is_cut_into_halves():
    """Δt = 1 fails, 0.5 fails, 0.25 passes: the step becomes 4 quarters, cuts = 1 + 2 × (1 + 0 + 0) = 3,
    the load factor is interpolated linearly at each sub-step."""
    tm = Time(dt=1.0, load_steps=1, hold_steps=0)
    fake = Relaxation(fail_above=0.3)
    (r,) = run(StepController(tm, 4, 1.0, fake))
    assert r.cuts == 3 and r.t == 1.0 and r.dt == 1.0 and r.load_factor == 1.0
    ok = [(t0, t1, lf) for t0, t1, lf in fake.tries if t1 - t0 < 0.3]
    assert ok == [(0.0, 0.25, 0.25), (0.25, 0.5, 0.5), (0.5, 0.75, 0.75), (0.75, 1.0, 1.0)]
    # every try's iterations: the four accepted quarters' and the three failed tries' (Δt 1, 0.5, 0.5)
    assert r.newton_iterations == 4 * 2 + 3 * 3 and r.linear_iterations == 4 * 1
    exact = 1.0
    for _, _, lf in ok:  # the same four implicit Euler steps, done by hand
        exact = (exact + 0.25 * lf * 2.0) / 1.25
    assert fake.rho == pytest.approx(exact, rel=1e-15)


def test_too_many_cuts_stop_the_run_naming_the_step():
    tm = Time(dt=1.0, load_steps=2, hold_steps=0)
    fake = Relaxation(fail_above=0.1)  # Δt 1 → 0.5 → 0.25 all fail; a third cut is not allowed
    controller = StepController(tm, 2, 1.0, fake)
    with pytest.raises(StepFailure,
                       match=r"^step 1 \(t = 0\.25\): Newton did not converge \(fake\) after 2 step"):
        run(controller)
    assert controller.step == 0 and controller.t == 0.0  # nothing accepted


def test_adaptive_hold_steps_grow_and_stop_at_the_schedule_end():
    tm = Time(dt=1.0, load_steps=1, hold_steps=20, load_dt_scale=0.5, adaptive=True, dt_growth=2.0,
              dt_max=5.0)
    results = run(StepController(tm, 4, 1.0, Relaxation()))
    dts = [r.dt for r in results]
    # load step 0.5, first hold step dt, then ×2 up to dt_max; the last one is cut at t_end = 20.5
    assert dts == pytest.approx([0.5, 1.0, 2.0, 4.0, 5.0, 5.0, 3.0])
    assert results[-1].t == pytest.approx(20.5)


def test_after_a_cut_the_adaptive_step_does_not_grow():
    tm = Time(dt=1.0, load_steps=1, hold_steps=10, adaptive=True, dt_growth=2.0)
    fake = Relaxation(fail_above=1.5)
    results = run(StepController(tm, 4, 1.0, fake))
    dts, cuts = [r.dt for r in results], [r.cuts for r in results]
    # 1 (load), 1, 2 → cut (1 + 0 + 0), then stays 2 → cut ..., until the end t = 11
    assert dts[:4] == pytest.approx([1.0, 1.0, 2.0, 2.0]) and cuts[:4] == [0, 0, 1, 1]
    assert results[-1].t == pytest.approx(11.0)


def test_error_control_keeps_every_estimate_below_the_tolerance():
    """Each accepted hold step's estimate Δt/(Δt + Δt₀)·|r − r₀| is at most error_tol·ρ*, steps above it
    are redone (rejected > 0 somewhere), and the estimates are the formula's, recomputed here."""
    tol = 1e-3
    tm = Time(dt=0.5, load_steps=1, hold_steps=40, load_dt_scale=0.01, adaptive=True, error_tol=tol,
              dt_growth=2.0)
    results = run(StepController(tm, 4, 2.0, Relaxation(k=1.0, rho_eq=2.0)))
    est = [r for r in results if r.error_estimate is not None]
    assert est and all(r.error_estimate <= tol * 2.0 for r in est)
    assert sum(r.rejected for r in results) > 0
    for prev, r in zip(results, results[1:], strict=False):
        if r.error_estimate is not None:
            assert r.error_estimate == pytest.approx(abs(r.rate - prev.rate) * r.dt / (r.dt + prev.dt),
                                                     rel=1e-12)


def test_equilibrium_stop():
    tm = Time(dt=10.0, load_steps=1, hold_steps=1000, equilibrium_rate=1e-8)
    results = run(StepController(tm, 4, 1.0, Relaxation(k=1.0, rho_eq=2.0)))
    last = results[-1]
    assert last.max_density_change / last.dt < 1e-8 and len(results) < 1000
    # implicit Euler contracts |ρ − ρ_eq| by 1/(1 + kΔt) = 1/11 per step: the stop comes when the rate
    # |Δρ|/Δt falls below the threshold, which a geometric series predicts to the step
    expected = next(n for n in range(2, 100) if (1.0 / 11 ** (n - 1)) * (10 / 11) / 10 < 1e-8)
    assert len(results) == expected


def test_resume_continues_where_the_checkpoint_left_off():
    tm = Time(dt=1.0, load_steps=2, hold_steps=4)
    whole = run(StepController(tm, 4, 1.0, Relaxation()))
    first = StepController(tm, 4, 1.0, Relaxation())
    targets = first.targets()
    part = [first.take(*next(targets)) for _ in range(3)]
    fake = Relaxation()
    fake.rho = first.stepper.rho
    again = StepController(tm, 4, 1.0, fake)
    again.resume(first.step, first.t, first.load_factor, part[-1])
    rest = run(again)
    assert [r.t for r in part + rest] == [r.t for r in whole]
    assert fake.rho == whole_rho(tm)


def whole_rho(tm):
    fake = Relaxation()
    run(StepController(tm, 4, 1.0, fake))
    return fake.rho


def test_equilibrium_mode_is_the_load_steps_and_a_pseudo_transient_continuation():
    """time.mode = "equilibrium": the load steps as scheduled (to LOAD_RTOL), then steps of Δt = dt, 10 dt,
    100 dt, … (one Newton iteration each: CONTINUATION_RTOL; a fresh preconditioner each) until one changes
    ρ by at most JUMP_BELOW ρ*, then the rest to EQUILIBRIUM_DT × dt in one (to the scene's tolerance). By
    hand, with ρ ← (ρ + Δt k ρ_eq)/(1 + Δt k): the load steps give 1 and 4/3, then Δt = 2, 20, 200, 2000
    change ρ by 0.44, 0.21, 0.011, 5.3e-5 — below 1e-3 —, and the rest ends at ρ_eq to 1e-12."""
    tm = Time(dt=2.0, load_steps=2, hold_steps=50, load_dt_scale=0.25, mode="equilibrium")
    fake = Relaxation()
    results = run(StepController(tm, 4, 1.0, fake))
    dts = [t1 - t0 for t0, t1, _ in fake.tries]
    assert dts[:6] == pytest.approx([0.5, 0.5, 2.0, 20.0, 200.0, 2000.0])
    assert len(dts) == 7 and fake.tries[-1][1] == pytest.approx(1.0 + EQUILIBRIUM_DT * 2.0, rel=1e-15)
    assert [lf for _, _, lf in fake.tries] == [0.5] + [1.0] * 6
    assert len(results) == 3 and results[-1].cuts == 5  # the continuation's steps: 4 and the rest
    assert fake.rho == pytest.approx(2.0, rel=1e-11)
    assert fake.rtols == [LOAD_RTOL] * 2 + [CONTINUATION_RTOL] * 4 + [None]  # the answer: the scene's
    assert fake.fresh == [False] * 2 + [True] * 5  # the load steps reuse the preconditioner, Δt ≥ dt not


def test_a_failed_loose_step_is_halved():
    """Where a step fails (here: any step that changes ρ by more than 0.35): from ρ = 4/3 after the load
    step, the one-iteration try of Δt = 2 would change ρ by 0.44 and fails; its halves pass (5/3, 11/6), then
    20, 200, 2000 and the rest, all loose; the state ends at ρ_eq."""
    tm = Time(dt=2.0, load_steps=1, hold_steps=0, load_dt_scale=0.25, mode="equilibrium")
    fake = Relaxation(fail_change=0.35)
    results = run(StepController(tm, 4, 1.0, fake))
    tries = [t1 - t0 for t0, t1, _ in fake.tries]
    assert tries[:7] == pytest.approx([0.5, 2.0, 1.0, 1.0, 20.0, 200.0, 2000.0]) and len(tries) == 8
    assert results[-1].t == pytest.approx(0.5 + EQUILIBRIUM_DT * 2.0, rel=1e-15)
    assert len(results) == 2 and results[-1].cuts == 7  # every try of the continuation, the failed one too
    assert fake.rho == pytest.approx(2.0, rel=1e-12)
    assert fake.rtols == [LOAD_RTOL] + [CONTINUATION_RTOL] * 6 + [None]
    assert not fake.fresh[0] and all(fake.fresh[1:])
    assert results[-1].newton_iterations == 3 + 5 * 2 + 2  # the failed try's iterations count


class LooseFailure(Relaxation):
    """Fails every one-iteration (loose) try of a Δt ≥ fail_dt, as Newton from an unconverged iterate may."""

    def __init__(self, fail_dt):
        super().__init__()
        self.fail_dt, self.starts = fail_dt, []

    def attempt(self, t0, t1, load_factor, rtol=None, fresh=False):
        self.starts.append((t0, self.rho))
        if rtol == CONTINUATION_RTOL and t1 - t0 >= self.fail_dt * (1 - 1e-12):
            self.tries.append((t0, t1, load_factor))
            self.rtols.append(rtol)
            self.fresh.append(fresh)
            return Attempt(ok=False, newton_iterations=1, problem="Newton did not converge (fake)")
        return super().attempt(t0, t1, load_factor, rtol, fresh)


def test_a_failed_loose_step_sends_the_continuation_back_to_its_start():
    """The loose steps Δt = 2, 20 pass, the loose 200 fails and so does its first half: the state goes back
    to the start of the continuation (its t and ρ) and it begins again converged: 2, 20, 200, 2000 to
    CAREFUL_RTOL, then the rest. The undone steps' and the failed tries' iterations count."""
    tm = Time(dt=2.0, load_steps=1, hold_steps=0, load_dt_scale=0.25, mode="equilibrium")
    fake = LooseFailure(fail_dt=100.0)
    results = run(StepController(tm, 4, 1.0, fake))
    tries = [t1 - t0 for t0, t1, _ in fake.tries]
    assert tries[:9] == pytest.approx([0.5, 2.0, 20.0, 200.0, 100.0, 2.0, 20.0, 200.0, 2000.0])
    assert len(tries) == 10
    assert fake.rtols == [LOAD_RTOL] + [CONTINUATION_RTOL] * 4 + [CAREFUL_RTOL] * 4 + [None]
    assert fake.starts[5] == fake.starts[1]  # the converged Δt = 2 starts where the loose one did
    assert fake.starts[1] == (pytest.approx(0.5), pytest.approx(4 / 3))
    assert fake.rho == pytest.approx(2.0, rel=1e-12)
    # 2 + 2 (undone) + 1 + 1 (failed) + 4 × 2 + 2 (the rest); 5 steps, 2 undone, 2 failed tries as cuts
    assert results[-1].newton_iterations == 16 and results[-1].cuts == 5 + 4
