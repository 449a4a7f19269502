"""Several load cases in one run (issue 13): one displacement per case, one density, the stimulus
ψ̄ = Σ w_i ψ_neo(F_i) (or the power mean) in the local Newton step and its consistent tangent.

The closed form of the homogeneous bar under K tractions t_i (docs/load_cases.md): at biological equilibrium
every case is in mechanical equilibrium at the same ρ, (ρ/ρ*)^n P_11(a_i) = t_i with free lateral faces, and
the density source vanishes, (ρ/ρ*)^(n−m) (Σ w_i ψ_neo(a_i)^p)^(1/p) = ψ*: one scalar equation in ρ
(bars._stretch gives a_i(ρ)), solved with brentq — independent of bone_dolfinx.
"""

from mpi4py import MPI

import numpy as np
import pytest
from bars import _lateral, _neo, _stretch, bar_scene, observed_orders
from scipy.optimize import brentq

from bone_dolfinx.scene import from_dict, validate
from bone_dolfinx.stepping import run_scene


def with_cases(scene, cases, **density):
    """The scene with its [[load]] replaced by load cases [(name, weight, traction vector)]."""
    raw = scene.to_dict()
    load = raw.pop("load")[0]
    raw["load_case"] = [{"name": n, "weight": w, "load": [{"on": load["on"], "traction": list(t)}]}
                        for n, w, t in cases]
    raw["density"] = raw["density"] | density
    return validate(raw)


def bar_cases_equilibrium(d, tractions, weights, p=1.0, psi_s=0.01, n=2.0, m=3.0):
    """(ρ, [a_i]) of the homogeneous bar at biological equilibrium under every case at once."""
    w = np.asarray(weights, float) / np.sum(weights)

    def stretches(rho):
        return [_stretch(t / rho**n, d) for t in tractions]

    def source(rho):
        psi = np.array([_neo(a, _lateral(a, d), d)[0] for a in stretches(rho)])
        return rho ** (n - m) * np.sum(w * psi**p) ** (1 / p) - psi_s

    rho = brentq(source, 0.2, 20.0, xtol=1e-15, rtol=1e-15)
    return rho, stretches(rho)


TWO = [("walk", 6000, 0.5), ("stairs", 2000, 1.0)]


def _axial(t, d):
    return [t] + [0.0] * (d - 1)


@pytest.mark.parametrize("d,p", [(1, 1.0), (3, 1.0), (1, 2.0)])
def test_two_cases_equilibrium_equals_closed_form(d, p):
    scene = bar_scene(d=d, dt=50.0, load_steps=1, hold_steps=25)
    scene = with_cases(scene, [(nm, w, _axial(t, d)) for nm, w, t in TWO], case_exponent=p)
    last = run_scene(scene)["steps"][-1]
    rho, stretch = bar_cases_equilibrium(d, [t for *_, t in TWO], [w for _, w, _ in TWO], p=p)
    assert last["density"]["mean"] == pytest.approx(rho, rel=1e-8)
    assert last["density"]["max"] - last["density"]["min"] < 1e-9 * rho
    for (name, *_), a in zip(TWO, stretch, strict=True):
        assert last["case_probes"][name]["tip"][0] == pytest.approx((a - 1) * 10.0, rel=1e-7)
    # neither case alone: the combined equilibrium lies between the two single-case ones
    single = [bar_cases_equilibrium(d, [t], [1.0])[0] for *_, t in TWO]
    assert min(single) < rho < max(single)


@pytest.mark.mpi
def test_one_case_equals_single_load_scene():
    """K = 1 as a load case is today's scene to round-off, every step (density and tip)."""
    scene = bar_scene(d=3, traction=0.5, dt=1.0, load_steps=3, hold_steps=3)
    single = run_scene(scene, comm=MPI.COMM_WORLD)
    case = run_scene(with_cases(scene, [("only", 6000, _axial(0.5, 3))]), comm=MPI.COMM_WORLD)
    for a, b in zip(single["steps"], case["steps"], strict=True):
        assert b["density"]["mean"] == pytest.approx(a["density"]["mean"], rel=1e-13)
        np.testing.assert_allclose(b["case_probes"]["only"]["tip"], a["probes"]["tip"], rtol=1e-11,
                                   atol=1e-15)
        assert b["newton_iterations"] == a["newton_iterations"]


def cantilever_cases(linear="lu", cells=(12, 3)):
    """A 2-D cantilever under three cases (bending up, down and axial): a non-homogeneous density."""
    return from_dict({
        "name": "cantilever_cases",
        "mesh": {"shape": "rectangle", "size": [10.0, 2.0], "cells": list(cells)},
        "time": {"dt": 5.0, "load_steps": 2, "hold_steps": 2},
        "fix": [{"on": "xmin"}],
        "load_case": [
            {"name": "up", "weight": 6000, "load": [{"on": "xmax", "force": [0.0, 0.3]}]},
            {"name": "down", "weight": 2000, "load": [{"on": "xmax", "force": [0.0, -0.2]}]},
            {"name": "pull", "weight": 2000, "load": [{"on": "xmax", "force": [2.0, 0.0]}]}],
        "probe": [{"name": "tip", "point": [10.0, 1.0]}, {"name": "root", "point": [0.25, 1.9]}],
        "solver": {"linear": linear, "rtol": 1e-11, "atol": 1e-12},
        "output": {"progress": False},
    })


def test_three_cases_newton_order():
    """One large-strain step with three cases: the monolithic consistent tangent converges quadratically.
    In 2-D: the cases' code is the same in every dimension, and the 3-D three-case tangent took ~50 s to
    compile (a cold form cache)."""
    scene = bar_scene(d=2, dt=0.02, load_steps=1, hold_steps=0, cells=[2, 1])
    cases = [("a", 3, _axial(100.0, 2)), ("b", 2, _axial(60.0, 2)), ("c", 1, _axial(-20.0, 2))]
    scene = with_cases(scene, cases)
    raw = scene.to_dict()
    raw["solver"] |= {"rtol": 1e-14, "atol": 1e-13, "max_it": 100, "max_cuts": 0}
    step = run_scene(validate(raw))["steps"][0]
    p = observed_orders(step["residual_norms"])
    assert step["case_probes"]["a"]["tip"][0] > 1.0  # > 10 % strain
    assert len(p) >= 2 and p[-2:].min() >= 1.8, (p, step["residual_norms"])


def _numbers(summary):
    out = []
    for s in summary["steps"]:
        d = s["density"]
        out += [d["min"], d["max"], d["mean"], s["mass"], s["newton_iterations"]]
        out += [v for case in s["case_probes"].values() for p in case.values() for v in p]
    return np.array(out)


@pytest.mark.mpi
def test_three_cases_distributed_equals_serial_and_gamg_equals_lu():
    world = run_scene(cantilever_cases("lu"), comm=MPI.COMM_WORLD)
    serial = run_scene(cantilever_cases("lu"), comm=MPI.COMM_SELF)
    dens = world["steps"][-1]["density"]
    assert dens["max"] - dens["min"] > 0.05  # really non-homogeneous
    np.testing.assert_allclose(_numbers(world), _numbers(serial), rtol=1e-10, atol=1e-14)
    gamg = run_scene(cantilever_cases("gamg"), comm=MPI.COMM_WORLD)
    np.testing.assert_allclose(_numbers(gamg), _numbers(world), rtol=1e-7, atol=1e-10)
    assert max(s["linear_iterations"] for s in gamg["steps"]) > 1
    assert [c["name"] for c in world["load_cases"]] == ["up", "down", "pull"]
    assert world["load_cases"][0]["weight"] == pytest.approx(0.6)


def test_scene_round_trip_and_humerus_phase_list():
    scene = cantilever_cases()
    assert validate(scene.to_dict()) == scene
    assert [c.weight for c in scene.cases] == pytest.approx([0.6, 0.2, 0.2])
    h = from_dict({"mesh": {"shape": "humerus"}, "fix": [{"on": "distal"}],
                   "muscles": {"phase": ["II", "III"], "weights": [3.0, 1.0]}})
    assert [c.name for c in h.cases] == ["phaseII", "phaseIII"] and h.loads == ()
    assert validate(h.to_dict()) == h
    assert len(h.cases[0].loads) == 4 and h.cases[1].weight == pytest.approx(0.25)


def test_example_scenes_validate():
    """The femur and the serve: their cases, weights and loads as documented (no run)."""
    from pathlib import Path

    from bone_dolfinx.scene import load_scene

    root = Path(__file__).resolve().parents[1] / "scenes"
    femur = load_scene(root / "femur_load_cases.toml")
    assert [c.name for c in femur.cases] == ["midstance", "abduction", "adduction"]
    assert [c.weight for c in femur.cases] == pytest.approx([0.6, 0.2, 0.2])
    joint = np.array(femur.cases[0].loads[0].force)
    assert np.linalg.norm(joint) == pytest.approx(2317.0, abs=0.01)
    assert np.degrees(np.arctan2(joint[0], -joint[1])) == pytest.approx(24.0, abs=1e-3)
    assert femur.material.plane == "stress" and femur.dim == 2
    serve = load_scene(root / "humerus_serve.toml")
    assert [c.name for c in serve.cases] == ["phaseII", "phaseIII"]
    assert validate(serve.to_dict()) == serve


def test_the_issue_spelling_of_the_reference_case_is_the_same_scene():
    """density.stimulus = {reference_case = "up"} (issue 13's spelling) = density.reference_case = "up"."""
    raw = cantilever_cases().to_dict()
    table = raw | {"density": raw["density"] | {"stimulus": {"reference_case": "up"}}}
    key = raw | {"density": raw["density"] | {"reference_case": "up"}}
    assert validate(table).density.reference_case == "up"
    assert validate(table).density == validate(key).density


def test_site_specific_homeostasis_keeps_the_habitual_density():
    """density.reference_case: under the habitual case alone the non-homogeneous bone stays at ρ0 everywhere
    (ψ*(X) is its stimulus at ρ0); adding a second case changes the density only through ψ̄."""
    raw = cantilever_cases().to_dict()
    # one load step of negligible length (the density cannot move during it), then long hold steps
    raw["time"] |= {"dt": 100.0, "load_steps": 1, "hold_steps": 4, "load_dt_scale": 1e-9}
    raw["density"] |= {"reference_case": "up", "initial": 0.8}
    alone = validate(raw | {"load_case": raw["load_case"][:1]})
    for step in run_scene(alone)["steps"]:
        dens = step["density"]
        assert dens["min"] == pytest.approx(0.8, rel=1e-9) and dens["max"] == pytest.approx(0.8, rel=1e-9)
    plain = run_scene(validate(raw | {"density": {k: v for k, v in raw["density"].items()
                                                  if k != "reference_case"}}))
    both = run_scene(validate(raw))["steps"][-1]["density"]
    assert both["max"] - both["min"] > 0.01  # the other cases do change it ...
    # ... less than ψ*
    assert plain["steps"][-1]["density"]["max"] - plain["steps"][-1]["density"]["min"] > 0.1
