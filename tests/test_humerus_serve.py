"""The serve as one history and the dominant / non-dominant arm (issue 13, items 6 and 7; docs/humerus.md).

- The scenes: scenes/humerus_dominant.toml's serve cases are Table 1 (bone_dolfinx.muscles.phase_forces) to
  the 0.01 N of the file, its daily case is 0.25 × the mean of the two phases' force vectors, the same in
  scenes/humerus_nondominant.toml, and the weights are the documented cycles per day.
- The non-dominant arm, the daily case alone with ψ*(X) from it, keeps the initial density (by construction:
  ψ*(X) is its own stimulus at ρ0), on a coarse humerus.
- The per-case torsion metrics of a load-case run (bone_dolfinx.metrics.torsion.case_torsion): with one case
  they equal the single-load model's torsion metrics (the separately coded path), and the combined share of
  one case is that case's.
"""

from pathlib import Path

from mpi4py import MPI

import numpy as np
import pytest

from bone_dolfinx import muscles
from bone_dolfinx.metrics.model import bone_metrics
from bone_dolfinx.metrics.record import BoneMetrics
from bone_dolfinx.scene import load_scene
from bone_dolfinx.stepping import Simulation

SCENES = Path(__file__).resolve().parents[1] / "scenes"
QUIET = ["output.progress=false", "output.vtx=false"]


def test_dominant_scenes_are_the_documented_cases():
    dom = load_scene(SCENES / "humerus_dominant.toml")
    non = load_scene(SCENES / "humerus_nondominant.toml")
    assert [c.name for c in dom.cases] == ["daily", "phaseII", "phaseIII"]
    assert [c.name for c in non.cases] == ["daily"]
    assert dom.density.reference_case == non.density.reference_case == "daily"
    assert [c.weight for c in dom.cases] == pytest.approx(np.array([10000, 200, 200]) / 10400, rel=1e-14)
    forces = {c.name: {ld.on: np.array(ld.force) for ld in c.loads} for c in dom.cases}
    for phase in ("II", "III"):
        table = muscles.phase_forces(phase)
        assert set(forces[f"phase{phase}"]) == set(table)
        for group, f in table.items():
            np.testing.assert_allclose(forces[f"phase{phase}"][group], f, atol=0.005)
    for group in muscles.GROUPS:
        two = [np.array(muscles.phase_forces(phase)[group]) for phase in ("II", "III")]
        mean = 0.5 * (two[0] + two[1])
        np.testing.assert_allclose(forces["daily"][group], 0.25 * mean, atol=0.005)
        np.testing.assert_array_equal(forces["daily"][group], [ld.force for ld in non.cases[0].loads
                                                               if ld.on == group][0])
    assert dom.to_dict()["mesh"] == non.to_dict()["mesh"] and dom.time == non.time


def test_nondominant_arm_keeps_the_initial_density():
    """The daily case alone with ψ*(X) from it: ρ = ρ0 everywhere after long hold steps. The one load step
    is negligibly short (load_dt_scale 1e-12: the density cannot move while the load ramps up); what is left
    is round-off and the Newton tolerance of the reference state and of the run."""
    scene = load_scene(SCENES / "humerus_nondominant.toml", overrides=[
        "mesh.mesh_size=14", "time.load_steps=1", "time.load_dt_scale=1e-12", "time.hold_steps=2",
        "time.adaptive=false", "time.equilibrium_rate=0", "time.dt=1000", *QUIET])
    sim = Simulation(scene, None, MPI.COMM_WORLD)
    steps = sim.run()["steps"]
    sim.solver.destroy()
    assert len(steps) == 3 and steps[-1]["time"] == pytest.approx(2000.0, rel=1e-9)
    for step in steps:
        assert step["density"]["min"] == pytest.approx(1.0, abs=1e-11)  # measured: 6e-13 after 2 hold steps
        assert step["density"]["max"] == pytest.approx(1.0, abs=1e-11)


def _torsion(scene_file, overrides):
    sim = Simulation(load_scene(scene_file, overrides=overrides), None, MPI.COMM_WORLD)
    initial = BoneMetrics(sim).rho_initial
    sim.run()
    out = bone_metrics(sim.model, initial)
    sim.solver.destroy()
    return out


def test_one_load_case_gives_the_single_load_torsion():
    sets = ["mesh.mesh_size=14", "time.load_steps=2", "time.hold_steps=1", *QUIET]
    single = _torsion(SCENES / "humerus_phase2.toml", sets)
    case = _torsion(SCENES / "humerus_serve.toml", [*sets, 'muscles.phase=["II"]', "muscles.weights=[1.0]"])
    one, combined = case["load_cases"]["phaseII"]["torsion"], case["torsion"]
    ref = single["torsion"]
    for key in ("shaft_torque_Nmm", "rms_torque_Nmm", "energy_share", "shaft_energy_Nmm"):
        assert one[key] == pytest.approx(ref[key], rel=1e-7), key
    np.testing.assert_allclose(one["slab_torque_Nmm"], ref["slab_torque_Nmm"], rtol=1e-7, atol=1e-6)
    for group, t in ref["applied_torque_Nmm"].items():
        assert one["applied_torque_Nmm"][group] == pytest.approx(t, rel=1e-7), group
    assert combined["energy_share"] == pytest.approx(ref["energy_share"], rel=1e-7)
    assert combined["rms_torque_Nmm"] == pytest.approx(ref["rms_torque_Nmm"], rel=1e-7)
    assert case["mass"]["formed"] == pytest.approx(single["mass"]["formed"], rel=1e-7)
    assert case["dxa"]["roi_ratio"] == pytest.approx(single["dxa"]["roi_ratio"], rel=1e-9)


@pytest.mark.mpi
def test_serve_metrics_do_not_depend_on_the_number_of_ranks():
    """The serve's metrics.json numbers (per case and combined) on all ranks = on one."""
    from test_humerus import assert_pairs_close, numbers

    sets = ["mesh.mesh_size=14", "time.load_steps=1", "time.hold_steps=1", *QUIET]

    def metrics(comm):
        sim = Simulation(load_scene(SCENES / "humerus_serve.toml", overrides=sets), None, comm)
        initial = BoneMetrics(sim).rho_initial
        sim.run()
        out = bone_metrics(sim.model, initial)
        sim.solver.destroy()
        return out

    comm = MPI.COMM_WORLD
    world = metrics(comm)
    serial = metrics(MPI.COMM_SELF) if comm.rank == 0 else None
    report = None
    if comm.rank == 0:
        a, b = numbers(world), numbers(serial)
        assert sorted(a) == sorted(b) and any(k.startswith("load_cases.phaseIII.torsion.") for k in a)
        report = {k: (a[k], b[k]) for k in a}
    report = comm.bcast(report, root=0)
    assert_pairs_close(report)
    assert report["torsion.energy_share"][0] > 0.05 and report["mass.formed"][0] > 1e-3
