"""time.mode = "equilibrium": the biological equilibrium solved directly (the load steps, then one implicit
Euler step with Δt → ∞, or a pseudo-transient continuation where Newton fails on it;
stepping/controller.py), against the closed-form equilibrium of the
homogeneous bar (one and two load cases), against the time history run to equilibrium on a 2-D scene with
active bounds, and its refusals."""

import copy

import bars
import numpy as np
import pytest
from scipy.optimize import brentq
from test_combinations import BASE, LOAD

from bone_dolfinx.errors import SceneError, StepFailure
from bone_dolfinx.scene import from_dict
from bone_dolfinx.stepping.simulation import Simulation, run_scene


@pytest.mark.mpi
@pytest.mark.parametrize("d", [1, 2, 3])
def test_bar_equals_the_closed_form_equilibrium(d):
    scene = bars.edit(bars.bar_scene(d=d, traction=0.5, load_steps=2), time={"mode": "equilibrium"})
    summary = run_scene(scene)
    rho, a, _ = bars.equilibrium(d, 0.5)
    last = summary["steps"][-1]
    assert last["density"]["min"] == pytest.approx(rho, rel=1e-10)
    assert last["density"]["max"] == pytest.approx(rho, rel=1e-10)
    assert last["probes"]["tip"][0] == pytest.approx(10.0 * (a - 1.0), rel=1e-9)
    assert len(summary["steps"]) == 3 and "biological equilibrium" in summary["message"]
    # no try failed here: every tangent built and solved is one counted Newton iteration
    assert summary["linearisations"] == sum(s["newton_iterations"] for s in summary["steps"])


def two_case_equilibrium(d, t1, t2, w1, w2, ref=1.0, psi_s=0.01, n=2.0, m=3.0):
    """ρ with (ρ/ρ*)^(n−m) (w1 ψ_1 + w2 ψ_2) = ψ*, each case's stretch from (ρ/ρ*)^n P_11(a_i) = t_i."""
    def psi(t, rho):
        a = bars._stretch(t / (rho / ref) ** n, d)
        return bars._neo(a, bars._lateral(a, d), d)[0]

    def source(rho):
        return (rho / ref) ** (n - m) * (w1 * psi(t1, rho) + w2 * psi(t2, rho)) / (w1 + w2) - psi_s

    return brentq(source, 0.05, 3.0, xtol=1e-15, rtol=1e-14)


@pytest.mark.parametrize("d", [1, 3])
def test_bar_with_two_load_cases_equals_the_closed_form(d):
    raw = bars.bar_scene(d=d, traction=0.5, load_steps=2).to_dict()
    load = raw.pop("load")[0]
    raw["load_case"] = [{"name": "a", "weight": 3.0, "load": [load]},
                        {"name": "b", "weight": 1.0, "load": [load | {"traction": [0.3] + [0.0] * (d - 1)}]}]
    raw["time"] = raw["time"] | {"mode": "equilibrium"}
    summary = run_scene(from_dict(raw))
    expected = two_case_equilibrium(d, 0.5, 0.3, 3.0, 1.0)
    rho = summary["steps"][-1]["density"]
    assert rho["min"] == pytest.approx(expected, rel=1e-10)
    assert rho["max"] == pytest.approx(expected, rel=1e-10)


def bounded_scene(mode: dict) -> dict:
    """The 2-D cantilever of test_combinations with bounds that the equilibrium reaches on both sides."""
    raw = copy.deepcopy(BASE)
    raw["load"] = [copy.deepcopy(LOAD) | {"traction": [0.0, 0.3]}]
    raw["density"] = raw["density"] | {"initial": 0.6, "min": 0.3, "max": 0.9}
    raw["time"] = {"dt": 1.0, "load_steps": 2, "hold_steps": 0} | mode
    return raw


def final_density(raw):
    sim = Simulation(from_dict(raw))
    try:
        sim.run()
        return sim.model.rho_k.x.array.copy(), sim
    finally:
        sim.solver.destroy()


def test_equals_the_time_history_to_equilibrium_with_active_bounds():
    """The same density as the adaptive time history run until max|Δρ|/Δt < 1e-11, to 1e-6 in L2, and both
    bounds are active in it."""
    eq, sim = final_density(bounded_scene({"mode": "equilibrium"}))
    hist, _ = final_density(bounded_scene({"hold_steps": 3000, "adaptive": True, "dt_max": 1e4,
                                           "equilibrium_rate": 1e-11}))
    den = sim.scene.density
    comm = sim.comm
    assert comm.allreduce(int(np.sum(eq <= den.min * (1 + 1e-12)))) > 0
    assert comm.allreduce(int(np.sum(eq >= den.max * (1 - 1e-12)))) > 0
    # the quadrature points are equally weighted on this uniform mesh of degree-1 quadrature
    err = (comm.allreduce(float(np.sum((eq - hist) ** 2))) / comm.allreduce(float(np.sum(hist**2)))) ** 0.5
    assert err < 1e-6


@pytest.mark.parametrize("extra, needle", [
    ({"density": {"law": "huiskes", "n": 0.5, "lazy_zone": 0.1}}, "huiskes"),
    ({"density": {"law": "relative"}}, "relative"),
    ({"density": {"flux": 0.5}}, "quadrature density"),
    ({"density": {"n": 3.0, "m": 2.0, "allow_unstable": True}}, "m > n"),
    ({"solver": {"coupling": "staggered"}}, "monolithic"),
])
def test_refused_in_one_line(extra, needle):
    raw = bounded_scene({"mode": "equilibrium"})
    for key, value in extra.items():
        raw[key] = raw[key] | value if key in raw else value
    with pytest.raises(SceneError) as e:
        from_dict(raw)
    assert "'time.mode'" in str(e.value) and needle in str(e.value) and "\n" not in str(e.value)


def test_an_equilibrium_not_reached_is_reported_not_looped():
    """A Newton that cannot reach the equilibrium (two iterations allowed) fails the step after its cuts
    with a message, instead of stepping on."""
    raw = bounded_scene({"mode": "equilibrium"})
    raw["solver"] = {"max_it": 2, "max_cuts": 2}
    sim = Simulation(from_dict(raw))
    try:
        with pytest.raises(StepFailure, match="step cuts"):
            sim.run()
        assert sim.status == "failed" and len(sim.records) <= 2
    finally:
        sim.solver.destroy()
