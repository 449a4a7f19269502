"""The 2-D proximal femur under the three daily load cases of Carter & Beaupré (the lecture; issue 13): each
case alone and the three combined, each run to biological equilibrium, and the mean density of the regions
that name the lecture's features.

The scene is scenes/femur_load_cases.toml as it stands (plane stress, 40 mm thick, distal end fixed, Kuhl's
parameters, 6000 / 2000 / 2000 cycles, adaptive hold steps up to the equilibrium stop max|Δρ|/Δt <
time.equilibrium_rate); `case_1`, `case_2`, `case_3` keep only one of its load cases (its weight normalised
to 1), `combined` keeps all three (p = density.case_exponent as in the scene). The regions (calcar,
principal_compressive, wards_triangle, greater_trochanter, lateral_cortex) are those of
bone_dolfinx/metrics/femur_regions.py, derived from the femur2d parameters; a region's mean is the
area-weighted mean of the cell-average density of the cells whose centroid lies in it, summed over ranks.

Every run's cell densities are checked for element-scale oscillation (bone_dolfinx/metrics/checkerboard.py:
Geary's C over the cells sharing an edge, and the share of interior cells that are isolated extrema) against
OSCILLATION, fixed before the runs.

"Appears only in the combination" (the lecture: "only combination of all load cases predicts profile") is
decided per feature by two stated rules, not by eye: (1) the combined run's region mean lies beyond every
single case's by more than MARGIN (g/cm³) in the direction the lecture names (dense: calcar, principal
compressive, the cortical shaft; low: Ward's triangle; the greater trochanter has no direction in the
lecture: either); (2) the feature is present (its region mean differs from the whole bone's mean by more than
CONTRAST, relative, in that direction) in the combined run and in none of the single cases.

    docker/run mpirun -n 2 python3 demos/femur_load_cases.py [--out DIR] [--quick] [--set KEY=VALUE ...]

--quick: mesh_size 10 and 2 hold steps (the test's cheap mode; not at equilibrium). Writes
femur_load_cases.json (everything printed) and femur_load_cases.png (rank 0).
"""

import argparse
import json
import sys
import time
from pathlib import Path

from mpi4py import MPI

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

NAME = "femur_load_cases"
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
SCENE = REPO / "scenes" / f"{NAME}.toml"
RUNS = {"case_1": [0], "case_2": [1], "case_3": [2], "combined": [0, 1, 2]}
LECTURE = {"case_1": "[1] midstance of gait", "case_2": "[2] extreme range of abduction",
           "case_3": "[3] extreme range of adduction", "combined": "all three, 6000 / 2000 / 2000 cycles"}
#: the lecture's direction of each feature: +1 dense, −1 low density, 0 not stated (either counts)
DIRECTION = {"calcar": +1, "principal_compressive": +1, "wards_triangle": -1, "greater_trochanter": 0,
             "lateral_cortex": +1}
MARGIN = 0.02  # g/cm³: 2 % of ρ0 = ρ* = 1, well above the solver's tolerance, well below the case spread
CONTRAST = 0.10  # a feature is present in a run when its mean differs from the bone's mean by 10 % (its way)
QUICK = ["mesh.mesh_size=10", "time.hold_steps=2"]
#: the features' own tests (bone_dolfinx/metrics/femur_features.py, fixed before the runs)
from bone_dolfinx.metrics.femur_features import STATIONS  # noqa: E402
from bone_dolfinx.metrics.femur_features import TOL as FEATURE_TOL  # noqa: E402

#: no element-scale oscillation (fixed before the runs; bone_dolfinx/metrics/checkerboard.py): Geary's C of
#: the cell densities below half that of uncorrelated values (C = 1; a checkerboard 2; a clean 6.5 mm strip at
#: h = 4 about 0.3), and at most 2 % of the interior cells an isolated extremum (beyond all neighbours by TOL)
OSCILLATION = {"neighbour_contrast": 0.5, "isolated_extrema": 0.02, "tol": 0.02}


def run_scene(which, overrides, comm):
    """One run: the scene with only the load cases `which`; its numbers and its cells (collective)."""
    from bone_dolfinx.errors import StepFailure
    from bone_dolfinx.metrics.femur_regions import region_means, triangle_cells
    from bone_dolfinx.metrics.model import cell_averages
    from bone_dolfinx.scene import from_dict, load_scene
    from bone_dolfinx.stepping import Simulation

    raw = load_scene(SCENE, overrides).to_dict()
    raw["load_case"] = [raw["load_case"][i] for i in which]
    raw["output"] = dict(raw["output"], vtx=False, progress=False)
    scene = from_dict(raw)
    start = time.perf_counter()
    sim = Simulation(scene, comm=comm)
    try:
        sim.run()
    except StepFailure:
        pass  # sim.status and sim.message say what happened; the last converged state is measured
    wall = time.perf_counter() - start
    model, recs = sim.model, sim.records
    centroids, areas = triangle_cells(model.mesh)
    rho = cell_averages(model.rho_k, model.dx)
    regions = region_means(comm, centroids, areas, rho)
    mass = model.mass()
    lo = scene.density.min * (1 + 1e-9)
    at_min = comm.allreduce(float(areas[rho <= lo].sum()), op=MPI.SUM) / comm.allreduce(float(areas.sum()),
                                                                                        op=MPI.SUM)
    stats = model.density_stats()
    at_eq = sim.status == "completed" and sim.message.startswith("biological equilibrium")
    stop = ("equilibrium" if at_eq else "hold_steps exhausted" if sim.status == "completed" else "failed")
    h = scene.material.thickness
    out = {"cases": [c.name for c in scene.cases], "weights": [c.weight for c in scene.cases],
           "status": sim.status, "stop": stop, "message": sim.message, "steps": len(recs),
           "final_time": sim.t, "last_dt": recs[-1]["dt"] if recs else None,
           "last_rate": recs[-1]["max_density_change"] / recs[-1]["dt"] if recs else None,
           "newton_iterations": sum(r["newton_iterations"] for r in recs),
           "cuts": sum(r["cuts"] for r in recs), "dofs": sim.ndofs, "wall_s": wall,
           "mass_per_thickness": mass, "initial_mass_per_thickness": scene.density.initial * model.volume,
           "mass_g": 1e-3 * mass * h, "mass_change": mass / (scene.density.initial * model.volume) - 1.0,
           "density": stats, "area_share_at_density_min": at_min,
           "regions": {k: v["mean"] for k, v in regions.items()},
           "region_area_mm2": {k: v["area"] for k, v in regions.items()},
           "region_cells": {k: v["cells"] for k, v in regions.items()}}
    snapshot = gather_cells(comm, model.mesh, rho)
    out["oscillation"] = comm.bcast(oscillation(*snapshot) if comm.rank == 0 else None, root=0)
    out["features"] = features(comm, centroids, areas, rho, out["regions"])
    sim.solver.destroy()
    return out, snapshot, scene, (centroids, areas, rho)


def features(comm, centroids, areas, rho, regions) -> dict:
    """The lecture's features, each by its own rule (bone_dolfinx/metrics/femur_features.py; collective)."""
    from bone_dolfinx.metrics import femur_features as ff

    return {"compressive_band": ff.compressive_band(comm, centroids, areas, rho),
            "cortical_shaft": ff.cortical_shaft(comm, centroids, areas, rho),
            "wards_below_bands": ff.wards_below_bands(regions)}


def similarity(comm, local: dict) -> dict:
    """Each run's cell map against the combined one. The runs share their mesh but not its distribution:
    the cells are gathered on rank 0 and matched by their centroids (checked), then compared."""
    from bone_dolfinx.metrics.femur_features import map_similarity

    gathered = {run: comm.gather(cells, root=0) for run, cells in local.items()}
    out = None
    if comm.rank == 0:
        maps = {}
        for run, parts in gathered.items():
            c, a, rho = (np.concatenate([p[i] for p in parts]) for i in range(3))
            order = np.lexsort((np.round(c[:, 1], 6), np.round(c[:, 0], 6)))
            maps[run] = c[order], a[order], rho[order]
        c0, areas, ref = maps["combined"]
        if not all(c.shape == c0.shape and np.allclose(c, c0, atol=1e-9) for c, _, _ in maps.values()):
            raise RuntimeError("the runs' cells differ: the maps cannot be compared cell by cell")
        out = {run: map_similarity(MPI.COMM_SELF, areas, rho, ref) for run, (_, _, rho) in maps.items()
               if run != "combined"}
    return comm.bcast(out, root=0)


def gather_cells(comm, mesh, rho):
    """(triangles (n, 3, 2), densities (n,)) of the owned cells, on rank 0 (the figure)."""
    from bone_dolfinx import compat

    n = mesh.topology.index_map(2).size_local
    tri = mesh.geometry.x[compat.geometry_dofmap(mesh)[:n, :3], :2]
    parts = comm.gather((tri, rho), root=0)
    if comm.rank != 0:
        return None
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def oscillation(triangles, rho) -> dict:
    """The checkerboard measures of the cell densities (all cells, on rank 0) against OSCILLATION."""
    from bone_dolfinx.metrics.checkerboard import (
        extremum_amplitude,
        facet_neighbours,
        isolated_extrema,
        neighbour_contrast,
    )

    pairs, facets = facet_neighbours(triangles)
    c = neighbour_contrast(rho, pairs)
    iso = isolated_extrema(rho, pairs, facets, OSCILLATION["tol"])
    return {"neighbour_contrast": c, "isolated_extrema": iso,
            "extremum_amplitude": extremum_amplitude(rho, pairs, facets, OSCILLATION["tol"]),
            "free": bool(c < OSCILLATION["neighbour_contrast"] and iso <= OSCILLATION["isolated_extrema"])}


def only_in_combination(runs: dict) -> dict:
    """Per feature: the combined mean against the single cases', and the verdict of the rule (docstring)."""
    singles = [k for k in RUNS if k != "combined"]
    out = {}
    for name, sign in DIRECTION.items():
        comb = runs["combined"]["regions"][name]
        vals = [runs[k]["regions"][name] for k in singles]
        above, below = comb - max(vals), min(vals) - comb
        if sign > 0:
            appears, by = above > MARGIN, above
        elif sign < 0:
            appears, by = below > MARGIN, below
        else:
            appears, by = max(above, below) > MARGIN, max(above, below)
        where = ("above every single case" if above > 0 else "below every single case" if below > 0
                 else "within the single cases' range")
        out[name] = {"direction": {1: "dense", -1: "low", 0: "either"}[sign], "combined": comb,
                     "single_min": min(vals), "single_max": max(vals), "beyond_by": by, "where": where,
                     "appears_only_in_combination": bool(appears)}
    return out


def features_present(runs: dict) -> dict:
    """The second rule: per run and feature the contrast ρ_region / ρ̄_bone − 1 and whether it exceeds
    CONTRAST in the lecture's direction (either way for the greater trochanter); a feature appears only in
    the combination when it is present in `combined` and in no single case."""
    table = {}
    for run, r in runs.items():
        mean = r["density"]["mean"]
        table[run] = {}
        for name, sign in DIRECTION.items():
            c = r["regions"][name] / mean - 1.0
            table[run][name] = {"contrast": c,
                                "present": bool((sign * c if sign else abs(c)) > CONTRAST)}
    only = [n for n in DIRECTION if table["combined"][n]["present"]
            and not any(table[k][n]["present"] for k in RUNS if k != "combined")]
    return {"runs": table, "only_in_combination": only}


def statement(verdicts: dict) -> str:
    yes = [k for k, v in verdicts.items() if v["appears_only_in_combination"]]
    parts = [f"{k}: combined {v['combined']:.3f}, single cases {v['single_min']:.3f}–{v['single_max']:.3f} "
             f"({v['where']})" for k, v in verdicts.items()]
    head = (f"Features that appear only in the combination (combined mean beyond every single case by more "
            f"than {MARGIN:g} g/cm³ in the lecture's direction): {', '.join(yes) if yes else 'none'}.")
    return head + " " + "; ".join(parts) + "."


def figure(out: Path, runs: dict, cells: dict, vmax: float):
    """Four panels, one colour scale, the region outlines."""
    from bone_dolfinx.metrics.femur_regions import femur_regions

    regions = femur_regions()
    fig, axes = plt.subplots(1, 4, figsize=(16, 8.5), constrained_layout=True)
    for ax, (name, r) in zip(axes, runs.items(), strict=True):
        tri, rho = cells[name]
        pc = PolyCollection(tri, array=rho, cmap="viridis", edgecolors="face", linewidths=0.1)
        pc.set_clim(0.0, vmax)
        ax.add_collection(pc)
        for shape in regions.values():
            o = shape.outline()
            ax.plot(o[:, 0], o[:, 1], color="w", lw=0.9)
        ax.text(-26, -198, "\n".join(f"{k.replace('_', ' ')} {v:.3f}" for k, v in r["regions"].items()),
                fontsize=8, va="bottom", family="monospace")
        ax.set_xlim(-28, 70)
        ax.set_ylim(-205, 28)
        ax.set_aspect("equal")
        ax.set_title(f"{name}: {LECTURE[name]}\n{r['steps']} steps to t = {r['final_time']:.4g} "
                     f"({r['stop']}), mean ρ {r['density']['mean']:.3f}", fontsize=9)
        ax.set_xlabel("x lateral [mm]")
    axes[0].set_ylabel("y proximal [mm]")
    fig.colorbar(pc, ax=axes, shrink=0.7, extend="max",
                 label="cell-average density ρ [g/cm³] (one scale: 0 to the 99th percentile of all runs)")
    reached = all(r["stop"] == "equilibrium" for r in runs.values())
    state = "at biological equilibrium" if reached else "NOT all at equilibrium"
    fig.suptitle("2-D proximal femur (plane stress, 40 mm) under the load cases of Carter & Beaupré: each "
                 "alone and combined, " + state
                 + "\noutlines: the regions of bone_dolfinx.metrics.femur_regions, their mean ρ bottom left")
    return fig


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "results" / "demos" / NAME)
    parser.add_argument("--quick", action="store_true", help="coarse mesh, 2 hold steps (tests)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a scene override, as bone-dolfinx run --set")
    args = parser.parse_args()
    comm = MPI.COMM_WORLD
    overrides = (QUICK if args.quick else []) + args.set
    runs, cells, local, scene = {}, {}, {}, None
    start = time.perf_counter()
    for name, which in RUNS.items():
        runs[name], cells[name], scene, local[name] = run_scene(which, overrides, comm)
        r = runs[name]
        if comm.rank == 0:
            print(f"{name:>9}: {r['steps']:>3} steps, t = {r['final_time']:<9.5g} "
                  f"Newton {r['newton_iterations']:>4}"
                  f"  {r['stop']:<20} mean ρ {r['density']['mean']:.4f}  "
                  + "  ".join(f"{k} {v:.3f}" for k, v in r["regions"].items())
                  + f"  checkerboard C {r['oscillation']['neighbour_contrast']:.3f}, isolated "
                  f"{r['oscillation']['isolated_extrema']:.1%} by "
                  f"{r['oscillation']['extremum_amplitude']:.3f} g/cm³ "
                  f"({'no oscillation' if r['oscillation']['free'] else 'OSCILLATES'})", flush=True)
    verdicts = only_in_combination(runs)
    present = features_present(runs)
    similar = similarity(comm, local)
    from bone_dolfinx.metrics.femur_regions import RATIOS, REGION_NAMES, femur_regions

    data = {"scene": str(SCENE.relative_to(REPO)), "overrides": overrides, "ranks": comm.size,
            "mesh_size": scene.mesh.mesh_size, "equilibrium_rate": scene.time.equilibrium_rate,
            "case_exponent": scene.density.case_exponent, "density_min": scene.density.min,
            "density_max": scene.density.max, "region_names": list(REGION_NAMES), "region_ratios": RATIOS,
            "region_exact_area_mm2": {k: s.area for k, s in femur_regions().items()},
            "rule": {"margin": MARGIN, "contrast": CONTRAST, "direction": DIRECTION},
            "oscillation_rule": OSCILLATION, "runs": runs,
            "only_in_combination": verdicts, "features_present": present, "similarity_to_combined": similar,
            "feature_rule": {"stations": STATIONS, "tol": FEATURE_TOL},
            "statement": statement(verdicts) + " By contrast against the bone's mean (more than "
            f"{CONTRAST:.0%} in the lecture's direction), features present only in the combination: "
            + (", ".join(present["only_in_combination"]) or "none") + ".",
            "wall_s": time.perf_counter() - start}
    if comm.rank == 0:
        print(data["statement"])
        for run, row in present["runs"].items():
            print(f"{run:>9} contrast vs the bone's mean: " + "  ".join(
                f"{k} {v['contrast']:+.0%}{'*' if v['present'] else ''}" for k, v in row.items()))
        for run, r in runs.items():
            f = r["features"]
            band, shaft, wards = f["compressive_band"], f["cortical_shaft"], f["wards_below_bands"]
            sim = similar.get(run)
            joined = "connected" if band["connected"] else "NOT connected"
            print(f"{run:>9} features: compressive band {joined}"
                  f" ({band['stations_above']}/{band['stations']} stations denser than the flanks by "
                  f"> {FEATURE_TOL:g}), cortical shaft "
                  f"{'dense around a low canal' if shaft['dense_cortex_around_canal'] else 'NOT'}"
                  f" ({shaft['stations_above']}/{shaft['stations']}), Ward's triangle "
                  f"{'below' if wards['below'] else 'NOT below'} the band "
                  f"({wards['principal_minus_wards']:+.3f})"
                  + (f"; against combined: r = {sim['pearson_r']:.3f}, L2 {sim['relative_l2']:.3f}"
                     if sim else ""))
        args.out.mkdir(parents=True, exist_ok=True)
        vmax = float(np.percentile(np.concatenate([c[1] for c in cells.values()]), 99))
        fig = figure(args.out, runs, cells, vmax)
        fig.savefig(args.out / f"{NAME}.png", dpi=110)
        plt.close(fig)
        (args.out / f"{NAME}.json").write_text(json.dumps(data, indent=1) + "\n")
        print(f"wrote {args.out / NAME}.png and {NAME}.json ({data['wall_s']:.0f} s on {comm.size} rank(s))")


if __name__ == "__main__":
    main()
