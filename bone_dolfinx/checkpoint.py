"""Checkpoints every `output.checkpoint_every` steps; the restart from one (`bone-dolfinx run --restart DIR`).

DIR/checkpoint-<step>.bp holds the unknown u and the last converged density ρ_n (a quadrature function for
the quadrature-density model: adios4dolfinx writes any element), written by adios4dolfinx in the input
(original) cell order, so the mesh rebuilt from the scene reads them back on any partition.
DIR/checkpoint.json names the newest complete .bp and holds the step, time, load factor, the Newton solver's
load scale (its round-off floor test depends on it) and the step records so far; with time.error_tol the
.bp also holds the last hold step's rate Δρ/Δt (the next error estimate needs it). The .bp is written under a
temporary name and renamed, then checkpoint.json is replaced atomically: a run killed at any moment leaves
the previous or the new checkpoint, never a half-written one. Restart needs the same scene (DIR/scene.json,
saved at the start of the run); the same number of ranks is not needed.
"""

import json
import logging
import os
import shutil
from pathlib import Path

from bone_dolfinx.output import write_json_atomic
from bone_dolfinx.scene import SceneError

logger = logging.getLogger(__name__)

POINTER = "checkpoint.json"
SCENE = "scene.json"
FORMAT = 1


class CheckpointError(SceneError):
    """A restart directory without a usable checkpoint (the CLI exits with status 2)."""


def state_functions(model) -> dict:
    """What defines a model's state after an accepted step (both models): the unknown u and ρ_n."""
    return {"u": model.u, "rho_n": model.rho_n}


def settle(model) -> None:
    """Rebuild the derived fields (ρ_k; the flux model's collapsed copies and w_n) from state_functions."""
    model.rho_k.x.array[:] = model.rho_n.x.array
    model.accept()


def save(sim) -> Path:
    """Checkpoint the state after step sim.step into sim.out_dir. Collective."""
    import adios4dolfinx  # first: it makes adios2 load its MPI build, also in a serial run
    import dolfinx.fem as fem
    from adios4dolfinx.adios2_helpers import adios2  # the bindings it resolved

    mode = adios2.Mode
    comm, out = sim.comm, Path(sim.out_dir)
    name = f"checkpoint-{sim.step:06d}.bp"
    tmp = out / f".{name}.tmp"
    if comm.rank == 0 and tmp.exists():
        shutil.rmtree(tmp)
    comm.barrier()
    functions = state_functions(sim.model)
    if sim._last_rate is not None:  # time.error_tol: the last hold step's Δρ/Δt, for the next error estimate
        rate = fem.Function(sim.model.rho_n.function_space)
        rate.x.array[: sim._last_rate[0].size] = sim._last_rate[0]
        rate.x.scatter_forward()
        functions["rate"] = rate
    for i, (key, f) in enumerate(functions.items()):
        adios4dolfinx.write_function_on_input_mesh(tmp, f, mode=mode.Write if i == 0 else mode.Append,
                                                   time=0.0, name=key)
    comm.barrier()
    if comm.rank == 0:
        if (out / name).exists():
            shutil.rmtree(out / name)
        os.replace(tmp, out / name)
    meta = {"format": FORMAT, "checkpoint": name, "step": sim.step, "time": sim.t,
            "load_factor": sim.load_factor, "solver_scale": sim.solver.scale, "dofs": sim.ndofs,
            "ranks": comm.size, "records": sim.records,
            "rate_dt": None if sim._last_rate is None else sim._last_rate[1]}
    write_json_atomic(out / POINTER, meta, comm)  # the commit point
    if comm.rank == 0:
        for old in out.glob("checkpoint-*.bp"):
            if old.name != name:
                shutil.rmtree(old, ignore_errors=True)
    comm.barrier()
    logger.info("checkpoint of step %d in %s", sim.step, out / name)
    return out / name


def load_scene(directory) -> dict:
    """The resolved scene a run saved in DIR/scene.json (used as it is: it was validated when saved)."""
    path = Path(directory) / SCENE
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise CheckpointError(f"restart directory '{directory}': cannot read {SCENE} ({e.strerror}); "
                              "expected the output directory of a run") from None
    except json.JSONDecodeError as e:
        raise CheckpointError(f"'{path}': not valid JSON ({e})") from None


def restore(sim, directory) -> int:
    """Set sim to the state of the checkpoint in DIR; returns its step. Collective."""
    import adios4dolfinx
    import dolfinx.fem as fem

    directory = Path(directory)
    pointer = directory / POINTER
    try:
        meta = json.loads(pointer.read_text())
    except OSError:
        raise CheckpointError(f"restart directory '{directory}': no {POINTER}; expected a run with "
                              "output.checkpoint_every > 0 that wrote at least one checkpoint") from None
    except json.JSONDecodeError as e:
        raise CheckpointError(f"'{pointer}': not valid JSON ({e})") from None
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"'{pointer}': checkpoint format {meta.get('format')!r}; expected {FORMAT}")
    if meta["dofs"] != sim.ndofs:
        raise CheckpointError(f"'{pointer}': written for {meta['dofs']} dofs, the scene has {sim.ndofs}; "
                              "expected the scene of the run that wrote it")
    bp = directory / meta["checkpoint"]
    if not bp.is_dir():
        raise CheckpointError(f"'{bp}': missing; expected the checkpoint named in {POINTER}")
    for key, f in state_functions(sim.model).items():
        adios4dolfinx.read_function(bp, f, time=0.0, name=key)
    m = sim.model
    settle(m)
    if meta.get("rate_dt") is not None:
        rate = fem.Function(m.rho_n.function_space)
        adios4dolfinx.read_function(bp, rate, time=0.0, name="rate")
        imap = rate.function_space.dofmap.index_map
        n = imap.size_local * rate.function_space.dofmap.index_map_bs
        sim._last_rate = (rate.x.array[:n].copy(), meta["rate_dt"])
    sim.step, sim.t, sim.load_factor = meta["step"], meta["time"], meta["load_factor"]
    sim.solver.scale = meta["solver_scale"]
    sim.records = meta["records"]
    sim.restarted_from = sim.step
    return sim.step


def keep_series(out_dir, step: int, comm) -> None:
    """Before a restart rewrites the VTX series: keep the old ones as <name>.until-restart-<step>.bp."""
    out = Path(out_dir)
    if comm.rank == 0:
        for name in ("u.bp", "density.bp"):
            if (out / name).exists():
                target = out / f"{name[:-3]}.until-restart-{step}.bp"
                if target.exists():
                    shutil.rmtree(target)
                os.replace(out / name, target)
    comm.barrier()
