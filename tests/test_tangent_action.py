"""The tangent as an operator (bone_dolfinx/tangent_action.py, solver.operator): its action equals the
assembled consistent tangent (with the Dirichlet rows and columns) to round-off, for one case and for K load
cases; a run on the action (for K cases in 3-D: GMRES + block Jacobi over the cases) gives the
same Newton iterations and the same density to 1e-8 relative as the assembled tangent with LU of the whole
coupled matrix; it is refused where it cannot give the Newton direction. Serially and on 2 ranks."""

from mpi4py import MPI

import dolfinx.fem.petsc
import numpy as np
import pytest
from test_reuse import global_density, rel_diff

from bone_dolfinx.errors import SceneError
from bone_dolfinx.scene import from_dict
from bone_dolfinx.stepping import Simulation, run_scene


def cantilever(operator="auto", cases=2, petsc=None, steps=(2, 2)):
    """A 3-D cantilever (ymin clamped, then xmin too for the second case's own fix) under bending and pull."""
    loads = [("bend", 3, [0.0, -0.05, 0.0]), ("pull", 1, [0.4, 0.0, 0.0]), ("twist", 1, [0.0, 0.0, 0.04])]
    raw = {
        "name": "cantilever_action",
        "mesh": {"shape": "box", "size": [10.0, 1.0, 1.0], "cells": [16, 2, 2]},
        "time": {"dt": 5.0, "load_steps": steps[0], "hold_steps": steps[1]},
        "fix": [{"on": "xmin"}],
        "solver": {"operator": operator, "linear": "lu", "petsc": petsc or {}},
        "output": {"progress": False},
    }
    if cases == 0:  # the single-load model
        raw["load"] = [{"on": "xmax", "traction": loads[0][2]}]
    else:
        raw["load_case"] = [{"name": n, "weight": w, "load": [{"on": "xmax", "traction": t}]}
                            for n, w, t in loads[:cases]]
        raw["load_case"][-1]["fix"] = [{"on": "ymin", "components": ["y"]}]
    return from_dict(raw)


def deformed(sim):
    """A deformed state at full load with a non-uniform density iterate (every term of the tangent is
    non-zero), the local density step taken as in a Newton iteration."""
    s, m = sim.solver, sim.model
    m.load_factor.value, m.dt.value = 1.0, 5.0
    V = m.unknown.function_space
    x = V.tabulate_dof_coordinates()
    comp = np.arange(V.dofmap.index_map_bs)
    m.unknown.x.array[:] = (1e-2 * np.sin(x[:, 0:1] + comp) * (1 + x[:, 1:2] * x[:, 2:3])).ravel()
    s.u.x.petsc_vec.copy(s.x)
    s.form_residual(s.snes, s.x, s.b)


def against_assembled(s, operator) -> tuple[float, float]:
    """(||operator d − J d||, ||J d||) for a fixed direction d, J the consistent tangent assembled with the
    Dirichlet rows and columns (dolfinx's assemble_matrix(J, bcs)): the reference."""
    s.A.zeroEntries()
    dolfinx.fem.petsc.assemble_matrix(s.A, s.J_form, bcs=s.bcs)
    s.A.assemble()
    d = s.x.duplicate()
    d.setArray(np.cos(3.0 * np.arange(d.getLocalSize()) + d.getOwnershipRange()[0]))
    y_matrix, y_operator = d.duplicate(), d.duplicate()
    s.A.mult(d, y_matrix)
    operator.mult(d, y_operator)
    y_operator.axpy(-1.0, y_matrix)
    return y_operator.norm(), y_matrix.norm()


@pytest.mark.mpi
@pytest.mark.parametrize("cases", [0, 3])
def test_action_equals_the_assembled_tangent(cases):
    sim = Simulation(cantilever("action", cases))
    s = sim.solver
    try:
        deformed(sim)
        s.reset_preconditioner()  # a fresh preconditioner: the matrix is assembled
        s.form_jacobian(s.snes, s.x, s.action.mat, s.A)
        diff, ref = against_assembled(s, s.action.mat)
        assert ref > 1.0
        assert diff <= 1e-13 * ref, (diff, ref)
    finally:
        s.destroy()


def run(scene):
    """Run a scene: (summary, the global density, the solver, destroyed — its operators' counters kept)."""
    sim = Simulation(scene)
    try:
        summary = sim.run()
        return summary, global_density(sim.model.rho_k), sim.solver
    finally:
        sim.solver.destroy()


@pytest.mark.mpi
def test_the_action_for_load_cases_gives_the_assembled_result():
    """K = 3 in 3-D: the action with block Jacobi over the cases (the default where the factored operator is
    not the tangent: case_operator.py) against the assembled tangent with MUMPS on the whole coupled
    matrix."""
    auto, rho_auto, solver = run(cantilever("action", 3))
    full, rho_full, assembled = run(cantilever("assembled", 3))
    assert solver.action is not None and assembled.action is None
    assert [s["newton_iterations"] for s in auto["steps"]] == [s["newton_iterations"] for s in full["steps"]]
    assert rel_diff(rho_full, rho_auto) < 1e-8
    assert rho_full.max() - rho_full.min() > 0.05  # a non-uniform density: the check has something to see
    assert sum(s["linear_iterations"] for s in auto["steps"]) > sum(s["newton_iterations"]
                                                                   for s in auto["steps"])


def test_the_action_is_refused_without_a_krylov_method():
    with pytest.raises(SceneError) as e:
        run_scene(cantilever("action", 2, petsc={"ksp_type": "preonly"}), comm=MPI.COMM_SELF)
    message = str(e.value)
    assert "'solver.operator'" in message and "preonly" in message and "\n" not in message
