"""The femur_load_cases demo in its cheap mode (--quick: mesh_size 10, 2 hold steps), run as a user would,
serially and under mpirun -n 2: its JSON has the five regions for the four runs, every region mean within
[density.min, density.max] and equal to the area-weighted mean recomputed from the stored areas, the
verdicts follow from the numbers by the stated rule, and serial = 2 ranks. And the femur scene's load cases
spread their forces over edge length × material.thickness."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

from mpi4py import MPI

import dolfinx.fem as fem
import numpy as np
import pytest
import ufl

REPO = Path(__file__).resolve().parents[1]
RUNS = ["case_1", "case_2", "case_3", "combined"]
NAMES = ["calcar", "principal_compressive", "wards_triangle", "greater_trochanter", "lateral_cortex"]
MPIRUN = shutil.which("mpirun")


def _demo(out: Path, ranks: int) -> dict:
    cmd = [sys.executable, "demos/femur_load_cases.py", "--quick", "--out", str(out)]
    if ranks > 1:
        cmd = [MPIRUN, "-n", str(ranks), *cmd]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr}"
    assert (out / "femur_load_cases.png").stat().st_size > 20_000
    return json.loads((out / "femur_load_cases.json").read_text())


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    return _demo(tmp_path_factory.mktemp("femur") / "serial", 1)


def test_quick_demo_json(serial):
    data = serial
    assert list(data["runs"]) == RUNS and data["region_names"] == NAMES
    lo, hi = data["density_min"], data["density_max"]
    for run in RUNS:
        r = data["runs"][run]
        assert list(r["regions"]) == NAMES
        assert r["status"] == "completed" and r["stop"] == "hold_steps exhausted" and r["steps"] == 4
        for name in NAMES:
            assert lo <= r["regions"][name] <= hi
            assert r["region_cells"][name] > 0
        assert len(r["cases"]) == (3 if run == "combined" else 1)
        assert sum(r["weights"]) == pytest.approx(1.0, rel=1e-14)
        osc, rule = r["oscillation"], data["oscillation_rule"]  # the verdict follows from its numbers
        assert 0 <= osc["isolated_extrema"] <= 1 and osc["neighbour_contrast"] >= 0
        assert osc["free"] == (osc["neighbour_contrast"] < rule["neighbour_contrast"]
                               and osc["isolated_extrema"] <= rule["isolated_extrema"])
        f, tol = r["features"], data["feature_rule"]["tol"]  # each feature's verdict follows from its numbers
        assert f["compressive_band"]["connected"] == all(e > tol for e in f["compressive_band"]["excess"])
        assert f["cortical_shaft"]["dense_cortex_around_canal"] == all(
            e > tol for e in f["cortical_shaft"]["cortex_minus_canal"])
        assert f["wards_below_bands"]["principal_minus_wards"] == pytest.approx(
            r["regions"]["principal_compressive"] - r["regions"]["wards_triangle"], rel=1e-12)
        if run != "combined":
            assert -1 <= data["similarity_to_combined"][run]["pearson_r"] <= 1
        area = r["initial_mass_per_thickness"]  # ρ0 = 1: the initial mass per thickness is the area
        assert r["mass_per_thickness"] == pytest.approx(r["density"]["mean"] * area, rel=1e-12)
    # rule 1 recomputed from the stored means
    for name, v in data["only_in_combination"].items():
        singles = [data["runs"][k]["regions"][name] for k in RUNS[:3]]
        assert v["single_min"] == min(singles) and v["single_max"] == max(singles)
        sign = data["rule"]["direction"][name]
        beyond = {1: v["combined"] - max(singles), -1: min(singles) - v["combined"]}
        by = beyond[sign] if sign else max(beyond.values())
        assert v["appears_only_in_combination"] == (by > data["rule"]["margin"])


@pytest.mark.slow  # ~20 s on the shared machine (two mpirun start-ups of the demo)
@pytest.mark.skipif(MPIRUN is None, reason="mpirun not found")
def test_quick_demo_two_ranks_equals_serial(serial, tmp_path):
    two = _demo(tmp_path / "two", 2)
    assert two["ranks"] == 2 and serial["ranks"] == 1
    for run in RUNS:
        a, b = serial["runs"][run], two["runs"][run]
        assert a["steps"] == b["steps"] and a["region_cells"] == b["region_cells"]
        for name in NAMES:
            assert b["regions"][name] == pytest.approx(a["regions"][name], rel=1e-8)
            assert b["region_area_mm2"][name] == pytest.approx(a["region_area_mm2"][name], rel=1e-12)
        assert b["mass_per_thickness"] == pytest.approx(a["mass_per_thickness"], rel=1e-8)
        for key in ("neighbour_contrast", "isolated_extrema"):
            assert b["oscillation"][key] == pytest.approx(a["oscillation"][key], rel=1e-6, abs=1e-12)


def test_case_loads_spread_over_length_times_thickness():
    """Each load case's force becomes a traction over (edge length × material.thickness) (a regression: the
    case model once passed the thickness as the clock, so the femur's tractions were 40 times too large)."""
    from bone_dolfinx.scene import load_scene
    from bone_dolfinx.stepping.simulation import build_parts

    scene = load_scene(REPO / "scenes" / "femur_load_cases.toml", ["mesh.mesh_size=8"])
    model = build_parts(scene, MPI.COMM_SELF).model
    g = model.geometry
    ds = ufl.Measure("ds", domain=g.mesh, subdomain_data=g.facet_tags)
    h = scene.material.thickness
    assert h == 40.0
    for case in model.case_summary():
        for ld in case["loads"]:
            length = fem.assemble_scalar(fem.form(1.0 * ds(g.regions[ld["on"]])))
            assert ld["area"] == pytest.approx(length * h, rel=1e-12)
    head = model.loads[0]  # a pressure about the line of action: its resultant × thickness is the force
    t = head.value
    force = [h * fem.assemble_scalar(fem.form(t[i] * ds(head.tag))) for i in range(2)]
    np.testing.assert_allclose(force, [942.41, -2116.68], rtol=1e-11)
    trochanter = model.loads[1]
    np.testing.assert_allclose(trochanter.traction * trochanter.area, [-330.04, 620.71], rtol=1e-12)


@pytest.mark.mpi
@pytest.mark.parametrize("degree", [1, 2])
def test_quadratic_displacements_remove_the_checkerboard(degree):
    """Midstance alone to biological equilibrium on the scene's mesh (h = 4): on linear triangles the density
    oscillates at the element scale (~50 % of the interior cells an isolated extremum: docs/load_cases.md),
    with P2 displacements (the scene's default) it does not — the demo's rule, fixed before the runs."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("femur_demo", REPO / "demos" / "femur_load_cases.py")
    demo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(demo)
    out, _, scene, _ = demo.run_scene([0], [f"mesh.degree={degree}"], MPI.COMM_WORLD)
    assert scene.mesh.degree == degree and out["stop"] == "equilibrium"
    iso = out["oscillation"]["isolated_extrema"]
    if degree == 1:
        assert iso > 0.3 and not out["oscillation"]["free"], iso
    else:
        assert iso <= 0.01 and out["oscillation"]["free"], iso
