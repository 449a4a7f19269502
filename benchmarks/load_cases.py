"""The `cases` group of the benchmarks (issue 13, item 8): the cost of a step with K load cases.

Issue 13's goal: a step with K cases costs at most 1.3·K times one case's step at equal DOFs per case.
Measured on the 2-D proximal femur (scenes/femur_load_cases.toml: K = 1 the midstance case alone, K = 2
midstance + abduction, K = 3 all three, the scene's 6000 / 2000 / 2000 cycles) and on the humerus
(scenes/humerus_serve.toml: K = 1 phase II, K = 2 phases II + III, K = 3 II + III + a third case, phase II's
forces at half their size "phaseII_half" — a case for the cost, not physiology), at a fixed mesh, serially
and on 2 ranks. Every K runs as load cases ([[load_case]], models/quadrature.py), K = 1 included (equal to the
single-load model to round-off: tests/test_load_cases.py). Reported per (bone, ranks): time per step, per
Newton iteration, the Newton counts, cost_ratio = t_step(K) / (K t_step(1)), the same per Newton iteration
and for the isolated residual (t_F), Jacobian (t_J) and linear solve (t_lin).

The driver (run.py) imports this module without dolfinx or mpi4py; only cases_scene (called in the worker)
loads scenes.
"""

__all__ = ["FEMUR_MESH", "HUMERUS_MESH", "STEPS", "GOAL", "plan_cases", "cases_scene", "analyse_cases",
           "print_cases"]

FEMUR_MESH = 2.0    # mm: scenes/femur_load_cases.toml at mesh_size 2 (its default is 4)
HUMERUS_MESH = 6.0  # mm: the humerus group's 4k mesh (4 062 DOFs per case)
STEPS = (2, 2)      # 2 load + 2 hold steps, fixed Δt (the femur's adaptive steps off)
GOAL = 1.3          # t_step(K) ≤ GOAL · K · t_step(1)


def plan_cases(add, quick: bool = False) -> None:
    """add(group, label, spec, ranks) for K = 1, 2, 3 on both bones, 1 and 2 ranks."""
    for bone, h in (("femur", 4.0 if quick else FEMUR_MESH), ("humerus", 8.0 if quick else HUMERUS_MESH)):
        for K in (1, 2, 3):
            spec = {"kind": "cases", "bone": bone, "K": K, "mesh_size": h, "linear": "auto",
                    "load_steps": STEPS[0], "hold_steps": STEPS[1], "isolated": True, "repeats": 2}
            for ranks in (1, 2):
                add("cases", f"{bone}-K{K}", spec, ranks)


def cases_scene(spec: dict):
    """The Scene of one case of the group (in the worker)."""
    from pathlib import Path

    from bone_dolfinx import muscles
    from bone_dolfinx.scene import load_scene, validate

    scenes = Path(__file__).resolve().parents[1] / "scenes"
    common = [f"mesh.mesh_size={spec['mesh_size']}", f"time.load_steps={spec['load_steps']}",
              f"time.hold_steps={spec['hold_steps']}", f"solver.linear=\"{spec['linear']}\"",
              "output.vtx=false", "output.progress=false"]
    K = spec["K"]
    if spec["bone"] == "femur":
        femur = scenes / "femur_load_cases.toml"
        # P1, as when the group's table was measured (the scene's P2 came later: docs/load_cases.md)
        raw = load_scene(femur, overrides=common + ["time.adaptive=false", "mesh.degree=1"]).to_dict()
        raw["load_case"] = raw["load_case"][:K]
        return validate(raw)
    raw = load_scene(scenes / "humerus_serve.toml", overrides=common).to_dict()
    raw["muscles"] = {k: v for k, v in raw["muscles"].items() if k not in ("phase", "weights")}
    forces = [("phaseII", muscles.phase_forces("II")), ("phaseIII", muscles.phase_forces("III")),
              ("phaseII_half", muscles.phase_forces("II", 0.5))]
    raw["load_case"] = [{"name": name, "weight": 1.0,
                         "load": [{"on": g, "force": list(f)} for g, f in fs.items()]}
                        for name, fs in forces[:K]]
    return validate(raw)


def _iso(r, key):
    iso = r.get("isolated")
    return min(iso[key]) if iso else None


def analyse_cases(results: list[dict]) -> list[dict]:
    """Per (bone, ranks, K): the times and their ratios to K × the K = 1 case (see the module)."""
    ok = {(r["spec"]["bone"], r["ranks"], r["spec"]["K"]): r for r in results
          if r["group"] == "cases" and "error" not in r and r.get("run", {}).get("status") == "completed"}
    rows = []
    for (bone, ranks, K), r in sorted(ok.items()):
        one = ok.get((bone, ranks, 1))
        run = r["run"]
        row = {"bone": bone, "ranks": ranks, "K": K, "dofs": r["dofs"], "pc_type": r["pc_type"],
               "matrix_nonzeros": r.get("matrix_nonzeros"),
               "newton_per_step": run["newton_per_step"], "time_per_step_s": run["time_per_step_s"],
               "time_per_newton_s": run["time_per_newton_s"], "t_F": _iso(r, "residual_s"),
               "t_J": _iso(r, "jacobian_s"), "t_lin": _iso(r, "linear_solve_s"),
               "cpu_share": run.get("cpu_share"), "loadavg_start": r.get("loadavg_start")}
        if one is not None:
            o = one["run"]
            row["cost_ratio"] = run["time_per_step_s"] / (K * o["time_per_step_s"])
            # the same in CPU seconds (wall × cpu_share): less sensitive to a loaded machine when serial;
            # on 2 ranks Open MPI's spinning waits count as CPU time too
            if run.get("cpu_share") and o.get("cpu_share"):
                row["cpu_cost_ratio"] = row["cost_ratio"] * run["cpu_share"] / o["cpu_share"]
            row["newton_ratio"] = run["time_per_newton_s"] / (K * o["time_per_newton_s"])
            for k, key in (("F", "residual_s"), ("J", "jacobian_s"), ("lin", "linear_solve_s")):
                a, b = _iso(r, key), _iso(one, key)
                row[f"ratio_{k}"] = a / (K * b) if a is not None and b else None
            row["meets_goal"] = row["cost_ratio"] <= GOAL
            nz, nz1 = r.get("matrix_nonzeros"), one.get("matrix_nonzeros")
            row["nonzeros_ratio"] = nz / nz1 if nz and nz1 else None  # K² for fully coupled cases
        rows.append(row)
    return rows


def print_cases(rows: list[dict], fmt) -> None:
    if not rows:
        return
    print(f"\nIssue 13: K load cases ({STEPS[0]} load + {STEPS[1]} hold steps); cost = t_step(K) / "
          f"(K t_step(1)), goal ≤ {GOAL}; cpu$ the same in CPU time")
    head = ["bone", "np", "K", "DOFs", "pc", "newton/step", "t/step", "t/newton", "t_F", "t_J", "t_lin",
            "cost", "cpu$", "/newt", "F", "J", "lin", "nnz", "cpu"]
    w = [7, 2, 1, 6, 5, 12, 7, 8, 7, 7, 7, 5, 5, 5, 5, 5, 5, 4, 4]
    print("  ".join(h.rjust(n) for h, n in zip(head, w, strict=True)))
    for r in rows:
        nps = ",".join(map(str, r["newton_per_step"]))
        cols = [r["bone"], r["ranks"], r["K"], r["dofs"], r["pc_type"], nps,
                fmt(r["time_per_step_s"]), fmt(r["time_per_newton_s"]), fmt(r["t_F"]), fmt(r["t_J"]),
                fmt(r["t_lin"]), fmt(r.get("cost_ratio"), 2), fmt(r.get("cpu_cost_ratio"), 2),
                fmt(r.get("newton_ratio"), 2),
                fmt(r.get("ratio_F"), 2), fmt(r.get("ratio_J"), 2), fmt(r.get("ratio_lin"), 2),
                fmt(r.get("nonzeros_ratio"), 2), fmt(r.get("cpu_share"), 2)]
        print("  ".join(str(c).rjust(n) for c, n in zip(cols, w, strict=True)))
