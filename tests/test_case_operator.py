"""K load cases on the factored tangent (bone_dolfinx/case_operator.py, solver.operator = "factored"): the
operator blockdiag(E_i) + Gᵀ diag(c) G equals the assembled consistent tangent (Dirichlet rows and columns
included) to round-off at a deformed state with a non-uniform density; a run on it gives the Newton iterations
and the density of the assembled tangent with LU of the whole coupled matrix (to 1e-8 relative); it is refused
in one line where it would not be the tangent. Serially and on 2 ranks."""

from mpi4py import MPI

import pytest
from test_reuse import rel_diff
from test_tangent_action import against_assembled, cantilever, deformed, run

from bone_dolfinx.case_operator import CaseOperator
from bone_dolfinx.errors import SceneError
from bone_dolfinx.scene import from_dict
from bone_dolfinx.stepping import Simulation, run_scene


@pytest.mark.mpi
def test_the_factored_operator_equals_the_assembled_tangent():
    sim = Simulation(cantilever("factored", 3))
    s = sim.solver
    try:
        deformed(sim)
        s.reset_preconditioner()
        s.form_jacobian(s.snes, s.x, s.case_operator.mat, s.case_operator.mat)  # refresh + factorisation
        diff, ref = against_assembled(s, s.case_operator.mat)
        assert ref > 1.0
        assert diff <= 1e-13 * ref, (diff, ref)
    finally:
        s.destroy()


def _run(scene):
    summary, density, solver = run(scene)
    return summary, density, solver.case_operator


def _shared_fixes(scene):
    """The cantilever without the last case's fix of its own: every case fixes the same dofs."""
    raw = scene.to_dict()
    raw["load_case"][-1].pop("fix")
    return from_dict(raw)


@pytest.mark.mpi
@pytest.mark.parametrize("own_fix", [False, True])
def test_a_run_on_the_factored_operator_gives_the_assembled_result(own_fix):
    """K = 3 in 3-D: the same Newton iterations and density as MUMPS on the whole coupled matrix; GMRES
    iterates. Every case with the same fixes: one factorisation for all cases; the last case with a fix of
    its own: one per case."""
    scene = (lambda s: s) if own_fix else _shared_fixes
    fac, rho_fac, op = _run(scene(cantilever("factored", 3)))
    full, rho_full, none = _run(scene(cantilever("assembled", 3)))
    assert op is not None and op.actions > 0 and none is None
    assert op.shared == (not own_fix)
    assert [s["newton_iterations"] for s in fac["steps"]] == [s["newton_iterations"] for s in full["steps"]]
    assert rel_diff(rho_full, rho_fac) < 1e-8
    assert rho_full.max() - rho_full.min() > 0.05
    assert sum(s["linear_iterations"] for s in fac["steps"]) > sum(s["newton_iterations"]
                                                                  for s in fac["steps"])


@pytest.mark.mpi
def test_a_shared_factorisation_that_fails_falls_back_to_one_per_case(monkeypatch):
    """Where GMRES fails on the cases' shared factorisation (here: made useless, y = x), the solver retries
    the try with one factorisation per case, and the run ends as the assembled tangent's: no step cut."""
    apply = CaseOperator.apply

    def useless_when_shared(self, pc, x, y):
        if self.shared:
            x.copy(y)
        else:
            apply(self, pc, x, y)

    monkeypatch.setattr(CaseOperator, "apply", useless_when_shared)
    fac, rho_fac, op = _run(_shared_fixes(cantilever("factored", 3)))
    full, rho_full, _ = _run(_shared_fixes(cantilever("assembled", 3)))
    assert not op.shared
    assert all(s["cuts"] == 0 for s in fac["steps"])
    assert rel_diff(rho_full, rho_fac) < 1e-8


@pytest.mark.parametrize("operator, petsc, expected", [
    ("auto", {}, "factored"),                # K = 3 in 3-D with MUMPS: the default
    ("auto", {"pc_type": "lu"}, "assembled"),  # a scene's own preconditioner: the assembled tangent
    ("action", {}, "action"),
])
def test_which_operator_a_scene_gets(operator, petsc, expected):
    sim = Simulation(cantilever(operator, 3, petsc=petsc), comm=MPI.COMM_SELF)
    try:
        s = sim.solver
        got = "factored" if s.case_operator is not None else "action" if s.action is not None else "assembled"
        assert got == expected
    finally:
        sim.solver.destroy()


def _with(scene, **sections):
    raw = scene.to_dict()
    for key, value in sections.items():
        section, name = key.split("__")
        raw.setdefault(section, {})[name] = value
    return from_dict(raw)


@pytest.mark.parametrize("change, words", [
    ({"density__case_exponent": 2.0}, "case_exponent"),
    ({"solver__coupling": "staggered"}, "monolithic"),
])
def test_the_factored_operator_is_refused_where_it_is_not_the_tangent(change, words):
    with pytest.raises(SceneError) as e:
        run_scene(_with(cantilever("factored", 2), **change), comm=MPI.COMM_SELF)
    message = str(e.value)
    assert "'solver.operator' = \"factored\"" in message and words in message and "\n" not in message


def test_the_factored_operator_is_refused_for_one_case():
    with pytest.raises(SceneError, match="K ≥ 2 load cases"):
        run_scene(cantilever("factored", 0), comm=MPI.COMM_SELF)
