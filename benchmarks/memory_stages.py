"""Where the peak memory of a run goes (issue 15's memory goal): VmRSS and VmHWM after each stage of a plain
run of the benchmark box (benchmarks/worker.py box_scene: CG + GAMG, 1 load + `hold` hold steps), serially.

    docker/run python3 benchmarks/memory_stages.py [n = 68] [hold = 1]      # n = 68: 985 527 DOFs

Prints one JSON object: the stages in order with rss_mb / hwm_mb, the DOFs and the peak per DOF. A stage's
increment counts what it allocated and kept plus what it needed transiently beyond memory freed earlier (the
allocator reuses freed memory, so increments are not additive sizes of objects).
"""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

__all__ = ["stages"]


def _status(key: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) // 1024
    return -1


def stages(n: int, hold: int) -> dict:
    out = []

    def mark(stage: str) -> None:
        out.append({"stage": stage, "rss_mb": _status("VmRSS"), "hwm_mb": _status("VmHWM")})

    from mpi4py import MPI

    from benchmarks.worker import box_scene
    from bone_dolfinx.geometry.build import build_geometry
    from bone_dolfinx.models import build_model
    from bone_dolfinx.stepping.simulation import Parts, Simulation, build_solver

    mark("interpreter + dolfinx + PETSc")
    scene = box_scene({"n": n, "linear": "gamg", "load_steps": 1, "hold_steps": hold})
    geometry = build_geometry(scene.mesh, MPI.COMM_WORLD)
    mark("mesh (create_box, facets, tags)")
    model = build_model(geometry, scene)
    mark("model (spaces, functions, forms)")
    solver, ndofs = build_solver(model, scene.solver)
    mark("solver (matrix sparsity, vectors, SNES)")
    sim = Simulation(scene, parts=Parts(geometry, model, solver, None, ndofs))
    steps = sim.controller.stepper
    attempt = steps.attempt

    def counted(*args, **kwargs):
        result = attempt(*args, **kwargs)
        mark(f"step {len(out) - 3}")
        return result

    steps.attempt = counted
    sim.run()
    peak = max(s["hwm_mb"] for s in out)
    return {"n": n, "dofs": ndofs, "stages": out, "peak_mb": peak, "peak_bytes_per_dof": peak * 2**20 / ndofs}


if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:]]
    print(json.dumps(stages(*(args + [68, 1][len(args):])), indent=1))
