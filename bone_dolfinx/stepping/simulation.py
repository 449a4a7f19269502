"""A run: the wiring of geometry, model, solver, probes and observers (:func:`build_parts`), and the time
loop that asks the StepController for steps and tells the observers about them (:class:`Simulation`).
"""

import logging
import time
from dataclasses import dataclass
from pathlib import Path

from mpi4py import MPI
from petsc4py import PETSc

from bone_dolfinx.errors import OutputError, SceneError, StepFailure, shown
from bone_dolfinx.geometry.build import build_geometry
from bone_dolfinx.loading import describe
from bone_dolfinx.models import build_model
from bone_dolfinx.models.base import owned_size
from bone_dolfinx.probes import PointProbe
from bone_dolfinx.solver import NewtonSolver
from bone_dolfinx.solver_plan import global_size, plan_solver
from bone_dolfinx.stepping.controller import StepController, added
from bone_dolfinx.stepping.observers import Checkpoints, Output, Progress, as_observer
from bone_dolfinx.stepping.stepper import ModelStepper

__all__ = ["Parts", "build_parts", "build_simulation", "Simulation", "run_scene"]

logger = logging.getLogger(__name__)


@dataclass
class Parts:
    """What a run is made of, built once from the scene."""

    geometry: object
    model: object
    solver: NewtonSolver
    probe: PointProbe | None
    ndofs: int


def build_solver(model, sol) -> tuple[NewtonSolver, int]:
    """The Newton solver for a model from its plan (solver_plan.plan_solver: the measured defaults, the
    scene's options on top, reuse, predictor, operator, field splits, near-nullspace, bounds)."""
    plan = plan_solver(model, sol)
    try:
        solver = NewtonSolver(model.residual, model.jacobian, model.unknown, model.bcs, plan,
                              before_residual=model.before_residual, load=model.external)
    except PETSc.Error as e:  # an option PETSc does not know a value of (e.g. snes_type = "newtn")
        raise SceneError(f"'solver.petsc' = {shown(sol.petsc)}: PETSc refused these options (PETSc error "
                         f"{e.ierr}); expected values PETSc's SNES, KSP and PC accept") from None
    solver.set_tolerances(sol.rtol, sol.atol, sol.max_it)
    return solver, global_size(model.unknown.function_space)


def build_probe(mesh, probes) -> PointProbe | None:
    if not probes:
        return None
    probe = PointProbe(mesh, [p.point for p in probes])
    if probe.missing:
        i = [p.point for p in probes].index(probe.missing[0])
        raise SceneError(f"'probe[{i}].point' = {list(probe.missing[0])}: lies outside the mesh; "
                         "expected a point in it")
    return probe


def build_parts(scene, comm: MPI.Comm) -> Parts:
    """Geometry, model, solver and probes of a scene. Everything is checked here, before anything is
    written."""
    geometry = build_geometry(scene.mesh, comm)
    model = build_model(geometry, scene)
    solver, ndofs = build_solver(model, scene.solver)
    return Parts(geometry, model, solver, build_probe(model.mesh, scene.probe), ndofs)


class Simulation:
    """The time loop of a scene. `observers` (Observer objects, or callables f(sim) called at step 0 and
    after every accepted step) see every step; with out_dir, the output and checkpoints are among them."""

    def __init__(self, scene, out_dir=None, comm: MPI.Comm = MPI.COMM_WORLD, parts: Parts | None = None):
        self.t_start = time.perf_counter()
        self.scene, self.comm = scene, comm
        parts = parts or build_parts(scene, comm)
        self.geometry, self.model, self.solver, self.probe = (parts.geometry, parts.model, parts.solver,
                                                              parts.probe)
        self.ndofs = parts.ndofs
        self.controller = StepController(scene.time, scene.solver.max_cuts, scene.density.reference,
                                         ModelStepper(self.model, self.solver))
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.records: list[dict] = []
        self.status, self.message = "running", ""
        self.restarted_from = None  # the checkpoint step, after checkpoint.restore
        self.observers = [Progress()]
        if self.out_dir is not None:
            self.observers += [Output(self.out_dir), Checkpoints(scene.output.checkpoint_every)]
        den = scene.density
        if scene.mechanics and den.unstable:  # only with density.allow_unstable
            logger.warning("%s: the density law is unstable (allow_unstable); expect densities driven to "
                           "density.min/max", den.instability)

    # --- the clock, as the controller keeps it
    # ---------------------------------------------------------------
    @property
    def step(self) -> int:
        return self.controller.step

    @property
    def t(self) -> float:
        return self.controller.t

    @property
    def load_factor(self) -> float:
        return self.controller.load_factor

    # --- records --------------------------------------------------------------------------------------------
    def _record(self, result) -> dict:
        m = self.model
        rec = {"step": result.step, "time": result.t, "dt": result.dt, "load_factor": result.load_factor,
               "max_density_change": result.max_density_change,
               "newton_iterations": result.newton_iterations, "residual_norms": result.residual_norms,
               "linear_iterations": result.linear_iterations, "cuts": result.cuts,
               "error_estimate": result.error_estimate, "rejected": result.rejected,
               "failures": result.failures, "density_at_bound": result.density_at_bound,
               "bound_mass": result.bound_mass,
               "density": m.density_stats(), "mass": m.mass()}
        names = [p.name for p in self.scene.probe]
        if self.probe is not None and m.displacement is not None:
            values = self.probe(m.displacement)
            rec["probes"] = {name: [float(v) for v in values[i]] for i, name in enumerate(names)}
        if self.probe is not None and m.nodal_density is not None:
            values = self.probe(m.nodal_density)
            rec["probe_density"] = {name: float(values[i, 0]) for i, name in enumerate(names)}
        if self.probe is not None and self.scene.cases:  # load cases: probes per case
            per_case = {c.name: self.probe(c.displacement) for c in m.load_cases()}
            rec["case_probes"] = {case: {name: [float(v) for v in values[i]] for i, name in enumerate(names)}
                                  for case, values in per_case.items()}
        return rec

    def summary(self) -> dict:
        m = self.model
        return {"name": self.scene.name, "dim": m.dim, "dofs": self.ndofs, "ranks": self.comm.size,
                "wall_time_s": time.perf_counter() - self.t_start, "volume": m.volume,
                "status": self.status, "message": self.message,
                "loads": [describe(ld, m.ds, self.comm, m.mesh) for ld in m.loads],
                **({"load_cases": cases} if (cases := m.case_summary()) is not None else {}),
                "bound_mass": added(*(r.get("bound_mass") for r in self.records)),
                # tangents built and solved by this process, failed tries included (Newton iterations do
                # not count a try that ends in NaN at its first step)
                "linearisations": self.solver.linearisations,
                "steps": self.records}

    # --- the run ----------------------------------------------------------------------------------------
    def run(self) -> dict:
        observers = [as_observer(o) for o in self.observers]
        try:
            for o in observers:
                o.start(self)
            for t1, lf1 in self.controller.targets():
                result = self.controller.take(t1, lf1)
                self.records.append(self._record(result))
                for o in observers:
                    o.step(self)
                if self.controller.at_equilibrium(result):
                    self.message = (f"biological equilibrium at step {self.step}, t = {self.t:g}: "
                                    f"max|Δρ|/Δt = {result.max_density_change / result.dt:.3g} "
                                    f"< time.equilibrium_rate = {self.scene.time.equilibrium_rate:g}")
                    break
            self.status = "completed"
            self.message = self.message or self._unstable_report() or self._equilibrium_report()
        except (StepFailure, OutputError) as e:
            self.status, self.message = "failed", str(e)
            raise
        finally:
            self._finish(observers)
        return self.summary()

    def _finish(self, observers) -> None:
        """Every observer's finish, even after one fails to write; then the first OutputError of a run that
        had completed (a run that stopped already reports its own error)."""
        failed = None
        for o in observers:
            try:
                o.finish(self)
            except OutputError as e:
                failed = failed or e
        if failed is None:
            return
        if self.status == "completed":
            self.status, self.message = "failed", str(failed)
            raise failed
        logger.info("after the run stopped: %s", failed)

    def _equilibrium_report(self) -> str:
        if self.scene.time.mode != "equilibrium":
            return ""
        newton = sum(r["newton_iterations"] for r in self.records)
        last = self.records[-1]
        how = f" (after a pseudo-transient continuation of {last['cuts']} steps)" if last["cuts"] else ""
        return (f"biological equilibrium (time.mode = \"equilibrium\"): {len(self.records) - 1} load step(s) "
                f"and one step of dt = {last['dt']:.3g}{how}, {newton} Newton iterations in all")

    def _unstable_report(self) -> str:
        """For m <= n (allow_unstable): how much of the density ended at a bound, in the summary's message."""
        den = self.scene.density
        if not self.scene.mechanics or not den.unstable:
            return ""
        a = self.model.rho_k.x.array[: owned_size(self.model.rho_k)]
        at_bound = (a <= den.min * (1 + 1e-9)) | (a >= den.max * (1 - 1e-9))
        at = self.comm.allreduce(int(at_bound.sum()), op=MPI.SUM)
        total = self.comm.allreduce(a.size, op=MPI.SUM)
        return (f"unstable density law ({den.instability}, "
                f"allow_unstable): {at} of {total} density values ended at density.min or density.max")


def build_simulation(scene, comm: MPI.Comm = MPI.COMM_WORLD, out_dir=None) -> Simulation:
    return Simulation(scene, out_dir, comm)


def run_scene(scene, out_dir=None, comm=MPI.COMM_WORLD) -> dict:
    sim = Simulation(scene, out_dir, comm)
    try:
        return sim.run()
    finally:
        sim.solver.destroy()
