"""The iterative path (CG + GAMG with the rigid-body near-nullspace, used above solver.lu_threshold) gives
the LU result and keeps the consistent tangent's quadratic Newton convergence, serially and on 2 ranks."""

from mpi4py import MPI

import numpy as np
import pytest

from bone_dolfinx.scene import from_dict
from bone_dolfinx.stepping import Simulation, run_scene


def cantilever(linear, **time):
    return from_dict({
        "name": f"cantilever_{linear}",
        "mesh": {"shape": "box", "size": [10.0, 1.0, 1.0], "cells": [20, 2, 2]},
        "time": {"dt": 5.0, "load_steps": 2, "hold_steps": 2, **time},
        "fix": [{"on": "xmin"}],
        "load": [{"on": "xmax", "traction": [0.0, -0.05, 0.0]}],
        "probe": [{"name": "tip", "point": [10.0, 0.5, 0.5]}],
        "solver": {"linear": linear, "rtol": 1e-11, "atol": 1e-12,
                   "petsc": {"snes_linesearch_type": "basic"}},
        "output": {"progress": False},
    })


@pytest.mark.mpi
def test_gamg_equals_lu():
    lu, gamg = run_scene(cantilever("lu")), run_scene(cantilever("gamg"))
    for a, b in zip(lu["steps"], gamg["steps"], strict=True):
        assert b["density"]["mean"] == pytest.approx(a["density"]["mean"], rel=1e-9)
        assert b["density"]["max"] == pytest.approx(a["density"]["max"], rel=1e-9)
        np.testing.assert_allclose(b["probes"]["tip"], a["probes"]["tip"], rtol=1e-7, atol=1e-10)
        assert b["newton_iterations"] == a["newton_iterations"]
    # bending, not uniform
    assert lu["steps"][-1]["density"]["max"] - lu["steps"][-1]["density"]["min"] > 0.05
    assert max(s["linear_iterations"] for s in gamg["steps"]) > max(
        s["linear_iterations"] for s in lu["steps"])
    # quadratic: once in the asymptotic range, log r_{k+1} / log r_k ≈ 2 (relative residuals of a hold step)
    r = np.array(gamg["steps"][-2]["residual_norms"])
    r = r / r[0]
    ks = [k for k in range(1, len(r) - 1) if 1e-9 < r[k] < 1e-2 and r[k + 1] > 1e-14]
    assert ks, r
    orders = [np.log(r[k + 1]) / np.log(r[k]) for k in ks]
    assert max(orders) > 1.8, (r, orders, MPI.COMM_WORLD.size)


@pytest.mark.mpi
def test_the_equilibrium_mode_solves_with_gmres_to_the_lu_result():
    """time.mode = "equilibrium" on the iterative path: GMRES (not CG: an unconverged continuation state's
    tangent may be indefinite), and the LU equilibrium to 1e-9."""
    runs = {}
    for linear in ("lu", "gamg"):
        sim = Simulation(cantilever(linear, mode="equilibrium"))
        try:
            runs[linear] = (sim.run(), sim.solver.snes.getKSP().getType())
        finally:
            sim.solver.destroy()
    (lu, _), (gamg, ksp) = runs["lu"], runs["gamg"]
    assert ksp == "gmres"
    assert gamg["steps"][-1]["density"]["mean"] == pytest.approx(lu["steps"][-1]["density"]["mean"], rel=1e-9)
    assert gamg["steps"][-1]["density"]["max"] == pytest.approx(lu["steps"][-1]["density"]["max"], rel=1e-9)
    assert lu["steps"][-1]["density"]["max"] - lu["steps"][-1]["density"]["min"] > 0.05
