"""Biological equilibrium three ways on one scene, in one process: the time history with fixed steps, the
time history with adaptive steps (both to their equilibrium stop), and time.mode = "equilibrium". Prints one
JSON object: per mode the steps, Newton iterations, wall time (and its ratio to the equilibrium mode's, as
measured in this run), and the relative L2 distance of its final density from the equilibrium mode's.

    docker/run python3 benchmarks/equilibrium.py scenes/humerus_phase2.toml [--set K=V ...] [--json F]
    docker/run mpirun -n 2 python3 benchmarks/equilibrium.py scenes/humerus_phase2.toml --set mesh.mesh_size=3

The history runs stop at time.equilibrium_rate (--rate, default 1e-9 g/cm³ per unit time: far below the
scenes' own 1e-5, so that the distance measures the equilibrium mode and not the stop), within --hold steps
(the history's end time is hold × dt: large, so that the rate stop ends it).
"""

import argparse
import json
import time
from pathlib import Path

from mpi4py import MPI

import dolfinx.fem as fem
import numpy as np

from bone_dolfinx.scene import load_scene
from bone_dolfinx.stepping.simulation import Simulation

MODES = {
    "fixed": lambda a: ["time.mode=history", "time.adaptive=false", f"time.equilibrium_rate={a.rate}",
                        f"time.hold_steps={a.hold}"],
    "adaptive": lambda a: ["time.mode=history", "time.adaptive=true", f"time.equilibrium_rate={a.rate}",
                           f"time.hold_steps={a.hold}", "time.dt_max=1e6"],
    "equilibrium": lambda a: ["time.mode=equilibrium", f"time.load_steps={a.load_steps}"],
}


def run(path, sets, comm):
    scene = load_scene(path, sets + ["output.progress=false"])
    sim = Simulation(scene, None, comm)
    t0 = time.perf_counter()
    summary = sim.run()
    wall = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    return sim, summary, wall


def aligned(a, b):
    """a's density as a Function on b's space, matched cell by cell through the mesh's input cell index:
    the two runs build the same mesh, but its partition between ranks may differ from one build to the next.
    The density lives in a cell-wise space (quadrature points or DG): each cell's values move with it."""
    V = b.model.rho_k.function_space
    out = fem.Function(V)
    per_cell = []
    for sim in (a, b):
        W = sim.model.rho_k.function_space
        topology = W.mesh.topology
        n = topology.index_map(topology.dim).size_local
        dofs = W.dofmap.list[:n]
        per_cell.append((topology.original_cell_index[:n], dofs, sim.model.rho_k.x.array[dofs]))
    comm = b.model.comm
    index = np.concatenate(comm.allgather(per_cell[0][0]))
    values = np.concatenate(comm.allgather(per_cell[0][2]))
    table = np.empty((index.max() + 1, values.shape[1]))
    table[index] = values
    out.x.array[per_cell[1][1]] = table[per_cell[1][0]]
    out.x.scatter_forward()
    return out


def l2_distance(a, b) -> float:
    """||ρ_a − ρ_b|| / ||ρ_b|| over the mesh (the same scene: the same mesh and quadrature points)."""
    m = b.model
    other = aligned(a, b)
    num = fem.assemble_scalar(fem.form((other - m.rho_k) ** 2 * m.dx))
    den = fem.assemble_scalar(fem.form(m.rho_k**2 * m.dx))
    return float((m.comm.allreduce(num) / m.comm.allreduce(den)) ** 0.5)


def pointwise(a, b) -> dict:
    """max|ρ_a − ρ_b| / max ρ_b and the number of density values that differ by more than 1e-6 of it."""
    m = b.model
    n = m.rho_k.function_space.dofmap.index_map.size_local
    diff = abs(aligned(a, b).x.array[:n] - m.rho_k.x.array[:n])
    scale = m.comm.allreduce(float(m.rho_k.x.array[:n].max(initial=0.0)), op=MPI.MAX)
    worst = m.comm.allreduce(float(diff.max(initial=0.0)), op=MPI.MAX)
    return {"max_rel": worst / scale, "values_apart": m.comm.allreduce(int((diff > 1e-6 * scale).sum())),
            "values": m.comm.allreduce(n)}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scene")
    p.add_argument("--set", action="append", default=[], dest="sets")
    p.add_argument("--rate", type=float, default=1e-9)
    p.add_argument("--hold", type=int, default=200000)  # an upper bound: the stop comes first
    p.add_argument("--load-steps", type=int, default=1, help="load steps of the equilibrium mode")
    p.add_argument("--only", nargs="*", default=list(MODES))
    p.add_argument("--json")
    a = p.parse_args()
    comm = MPI.COMM_WORLD
    runs, out = {}, {"scene": a.scene, "sets": a.sets, "ranks": comm.size}
    for name in ["equilibrium"] + [m for m in a.only if m != "equilibrium"]:
        sim, summary, wall = run(a.scene, a.sets + MODES[name](a), comm)
        runs[name] = sim
        steps = summary["steps"]
        out[name] = {"status": summary["status"], "dofs": summary["dofs"], "steps": len(steps),
                     "newton": sum(s["newton_iterations"] for s in steps), "wall_s": wall,
                     "linearisations": summary["linearisations"],  # failed tries' included
                     "cuts": sum(s["cuts"] for s in steps), "message": summary["message"]}
    for name, sim in runs.items():
        out[name]["l2_to_equilibrium"] = l2_distance(sim, runs["equilibrium"])
        out[name]["pointwise_to_equilibrium"] = pointwise(sim, runs["equilibrium"])
        last = sim.records[-1]
        out[name]["last_step"] = {"t": last["time"], "dt": last["dt"],
                                  "rate": last["max_density_change"] / last["dt"]}
        out[name]["wall_ratio_to_equilibrium"] = out[name]["wall_s"] / out["equilibrium"]["wall_s"]
    for sim in runs.values():
        sim.solver.destroy()
    if comm.rank == 0:
        text = json.dumps(out, indent=1)
        print(text)
        if a.json:
            Path(a.json).write_text(text + "\n")


if __name__ == "__main__":
    main()
