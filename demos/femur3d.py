"""A real 3-D femur under walking loads, to biological equilibrium (issue 25, item 4).

scenes/femur3d_gait.toml (the OpenSim femur, Heller et al.'s walking loads at 750 N body weight, the knee
clamped, `time.mode = "equilibrium"`) run with `bone-dolfinx run` under mpirun on each mesh asked for; per
mesh its metrics.json. Prints and writes OUT/femur3d.json: formed / resorbed mass, the synthetic DXA of
the shaft, the femoral neck and the total hip (bone_dolfinx/metrics/hip.py), the neck's aBMD beside the
young-adult reference of NHANES III (Looker et al. 1998: white women aged 20-29, femoral neck 0.858 ± 0.120
g/cm², men 0.934 ± 0.137; as quoted by several independent implementations of the T-score, the paper's
tables not read), as a T-score against each. Draws OUT/femur3d.png (the density on the frontal section
through the head centre and the shaft axis, and the synthetic DXA with the two hip regions) for the first
mesh.

    docker/run python3 demos/femur3d.py [--meshes 8 6] [--ranks 2] [--out results/demos/femur3d] [--set K=V]
    docker/run python3 demos/femur3d.py --cheap     # mesh 14, 2 load steps (a test)

The scene is quadratic (P2, 4-point quadrature density); the linear-tet rows of docs/load_cases.md come
from `--set mesh.degree=1 --set mesh.quadrature_degree=1 --out results/demos/femur3d_p1`.

Runs already done (DIR/metrics.json) are reused.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

SCENE = REPO / "scenes" / "femur3d_gait.toml"
#: NHANES III young-adult femoral neck aBMD (g/cm², mean, SD), white women and men aged 20-29 (above)
NHANES_NECK = {"women 20-29": (0.858, 0.120), "men 20-29": (0.934, 0.137)}
COMMON = ["output.vtx=false", "output.progress=false"]


def run(out: Path, h: float, ranks: int, sets) -> dict:
    d = out / f"h{h:g}"
    if not (d / "metrics.json").is_file():
        cmd = ["mpirun", "-n", str(ranks), "bone-dolfinx", "run", str(SCENE), "--out", str(d),
               *[a for s in [*COMMON, f"mesh.mesh_size={h}", *sets] for a in ("--set", s)]]
        proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
        if proc.returncode != 0 or not (d / "metrics.json").is_file():
            tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
            return {"mesh_size": h, "status": "failed", "message": tail, "command": " ".join(cmd)}
    m = json.loads((d / "metrics.json").read_text())
    s = json.loads((d / "summary.json").read_text())
    x = m["dxa"]
    row = {"mesh_size": h, "dofs": m["dofs"], "dir": str(d), "steps": len(s["steps"]),
           "newton_total": sum(t["newton_iterations"] for t in s["steps"]),
           "formed": m["mass"]["formed"], "resorbed": m["mass"]["resorbed"], "net": m["mass"]["net"],
           "density": s["steps"][-1]["density"], "loads_resultant_N": m["loads"]["resultant"]}
    for name, roi in (("shaft", x), ("neck", x["neck"]), ("total_hip", x["total_hip"])):
        keys = ("roi_abmd_initial", "roi_abmd_final", "roi_ratio", "roi_area_cm2", "roi_bmc_final_g")
        row[name] = {k: roi[k] for k in keys}
    neck = row["neck"]["roi_abmd_final"]
    row["neck_t_score"] = {who: (neck - mu) / sd for who, (mu, sd) in NHANES_NECK.items()}
    return row


def section_figure(row: dict, path: Path) -> None:
    """Density on the frontal section (cells within 5 mm of the plane through the head centre and the shaft
    axis) and the final synthetic DXA with the neck and total-hip regions outlined."""
    import matplotlib

    matplotlib.use("Agg")
    from mpi4py import MPI

    import matplotlib.pyplot as plt

    from bone_dolfinx.metrics.dxa import Image
    from bone_dolfinx.metrics.hip import hip_masks
    from bone_dolfinx.metrics.model import model_cells
    from bone_dolfinx.metrics.record import load_run

    _, model, rho0, _ = load_run(row["dir"], MPI.COMM_SELF)
    cells = model_cells(model, rho0)
    m = json.loads((Path(row["dir"]) / "metrics.json").read_text())
    axis = np.array(m["axis"]["direction"])
    # the plane through the origin (the head centre) and the shaft axis
    normal = np.cross(axis, np.array(m["axis"]["point_mm"]))
    normal /= np.linalg.norm(normal)
    c = cells.centroid
    near = np.abs(c @ normal) < 5.0
    img = np.load(Path(row["dir"]) / "dxa.npz")
    ext = img["extent_mm"]
    final = Image(abmd=img["abmd_final"], origin=(ext[0], ext[2]), pixel_mm=float(img["pixel_mm"]), beam="ap")
    masks = hip_masks(final)
    fig, axes = plt.subplots(1, 2, figsize=(12, 9), constrained_layout=True)
    sc = axes[0].scatter(c[near, 2], c[near, 1], c=cells.rho1[near], s=6, cmap="viridis", vmin=0.0,
                         vmax=1.74)
    axes[0].set_aspect("equal")
    axes[0].set_title(f"density, frontal section (±5 mm), mesh {row['mesh_size']:g}")
    axes[0].set_xlabel("z (lateral), mm")
    axes[0].set_ylabel("y (proximal), mm")
    fig.colorbar(sc, ax=axes[0], shrink=0.6, label="ρ, g/cm³")
    shown = np.where(img["abmd_initial"] > 0, final.abmd, np.nan)
    im = axes[1].imshow(shown, origin="lower", extent=list(ext), cmap="bone", interpolation="nearest")
    for name, style in (("neck", "r"), ("total_hip", "y")):
        axes[1].contour(masks[name] & (img["abmd_initial"] > 0), levels=[0.5], colors=style, extent=list(ext),
                        origin="lower", linewidths=1.0)
    axes[1].set_title(f"DXA (AP), aBMD g/cm²: neck (red) {row['neck']['roi_abmd_final']:.3f},\n"
                      f"total hip (yellow) {row['total_hip']['roi_abmd_final']:.3f}")
    axes[1].set_xlabel("z (lateral), mm")
    fig.colorbar(im, ax=axes[1], shrink=0.6, label="aBMD, g/cm²")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", type=float, nargs="+", default=[8.0, 6.0])
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--out", default=str(REPO / "results" / "demos" / "femur3d"))
    ap.add_argument("--cheap", action="store_true", help="mesh 14, 2 load steps (a test)")
    ap.add_argument("--no-figure", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="a scene key for every run (repeatable)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meshes, sets = ([14.0], ["time.load_steps=2", *args.set]) if args.cheap else (args.meshes, args.set)
    rows = [run(out, h, args.ranks, sets) for h in meshes]
    summary = {"scene": str(SCENE), "sets": sets, "nhanes_neck": NHANES_NECK, "meshes": rows}
    (out / "femur3d.json").write_text(json.dumps(summary, indent=1))
    print("mesh DOFs | formed resorbed | shaft aBMD (ratio) | neck aBMD initial -> final (area cm²) | "
          "total hip aBMD (area) | neck T-score (women / men 20-29) | Newton")
    for r in rows:
        if "status" in r:
            print(f"{r['mesh_size']:4g} failed: {r['message']}")
            continue
        n, t = r["neck"], r["neck_t_score"]
        s, th = r["shaft"], r["total_hip"]
        print(f"{r['mesh_size']:4g} {r['dofs']:6d} | {100 * r['formed']:+.1f} % "
              f"{100 * r['resorbed']:+.1f} % | "
              f"{s['roi_abmd_final']:.3f} ({s['roi_ratio']:.3f}) | {n['roi_abmd_initial']:.3f} -> "
              f"{n['roi_abmd_final']:.3f} ({n['roi_area_cm2']:.2f}) | {th['roi_abmd_final']:.3f} "
              f"({th['roi_area_cm2']:.2f}) | {t['women 20-29']:+.2f} / {t['men 20-29']:+.2f} | "
              f"{r['newton_total']}")
    ok = [r for r in rows if "status" not in r]
    if ok and not args.no_figure:
        section_figure(ok[0], out / "femur3d.png")
        print(f"figure: {out / 'femur3d.png'}")
    print(f"JSON: {out / 'femur3d.json'}")
    return 0 if len(ok) == len(rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
