"""The time loop: loads ramp linearly over `load_steps`, then stay for `hold_steps`; failed steps are cut.

A step that fails (SNES divergence, local Newton failure, NaN/Inf, element inversion J ≤ 0) is undone and
retried as two half steps (half Δt and half the load increment), up to `solver.max_cuts` times; then the run
stops with the last converged state on disk and a message naming the step.
"""

import logging
import sys
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from bone_dolfinx import checkpoint
from bone_dolfinx.flux import build_model
from bone_dolfinx.geometry.build import build_geometry
from bone_dolfinx.output import CellAverage, TimeSeries, write_json_atomic
from bone_dolfinx.probes import PointProbe
from bone_dolfinx.scene import SceneError
from bone_dolfinx.solver import NewtonSolver, default_parameters, global_size, rigid_body_modes

logger = logging.getLogger(__name__)


class StepFailure(RuntimeError):
    pass


def schedule(load_steps: int, hold_steps: int, dt: float, load_dt_scale: float = 1.0):
    """(time, load factor) at the end of each step; the load steps are load_dt_scale × dt long."""
    steps, t = [], 0.0
    for i in range(1, load_steps + hold_steps + 1):
        lf = min(i / load_steps, 1.0) if load_steps > 0 else 1.0
        t += dt * (load_dt_scale if i <= load_steps else 1.0)
        steps.append((t, lf))
    return steps


class Simulation:
    def __init__(self, scene: dict, out_dir: Path | None = None, comm: MPI.Comm = MPI.COMM_WORLD):
        self.t_start = time.perf_counter()
        self.scene, self.comm = scene, comm
        self.geometry = build_geometry(scene, comm)
        self.model = m = build_model(self.geometry, scene)  # flux.FluxModel for a nodal density
        sol = scene["solver"]
        self.ndofs = global_size(m.V)
        nodal = getattr(m, "nodal_density", None)  # FluxModel: mixed (u, ρ) space, no rigid-body modes
        options = default_parameters(self.ndofs, sol["linear"], sol["lu_threshold"],
                                     symmetric=nodal is None) | sol["petsc"]
        nullspace = rigid_body_modes(m.V) if (m.dim > 1 and options.get("pc_type") == "gamg"
                                              and nodal is None) else None
        self.solver = NewtonSolver(m.residual, m.jacobian, m.u, m.bcs,
                                   before_residual=getattr(m, "before_residual", m.local_newton_step),
                                   options=options, near_nullspace=nullspace)
        self.solver.set_tolerances(sol["rtol"], sol["atol"], sol["max_it"])
        self.probe = PointProbe(m.mesh, [p["point"] for p in scene["probe"]]) if scene["probe"] else None
        if self.probe is not None and self.probe.missing:
            i = [p["point"] for p in scene["probe"]].index(self.probe.missing[0])
            raise SceneError(f"'probe[{i}].point' = {self.probe.missing[0]}: lies outside the mesh; "
                             "expected a point in it")
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.series = None
        self.t, self.load_factor, self.step = 0.0, 0.0, 0
        self.records: list[dict] = []
        self.status, self.message = "running", ""
        self.observers = []  # callables f(sim), called at step 0 and after every accepted step
        self.restarted_from = None  # the checkpoint step, after checkpoint.restore
        self._last_rate = None  # (Δρ/Δt per density dof, Δt) of the last uncut hold step: time.error_tol
        den = scene["density"]
        if scene.get("mechanics", True) and den["m"] <= den["n"]:  # only with density.allow_unstable
            logger.warning("density.m = %g <= density.n = %g: the density law is unstable (allow_unstable); "
                           "expect densities driven to density.min/max", den["m"], den["n"])

    # --- one step, with cuts -------------------------------------------------------------------------------
    def _attempt(self, t1: float, lf1: float) -> dict:
        m = self.model
        t0 = self.t
        m.dt.value = t1 - t0
        m.load_factor.value = lf1
        u_old = m.u.x.array.copy()
        m.rho_k.x.array[:] = m.rho_n.x.array
        converged, its, reason = self.solver.solve()
        norms = list(self.solver.residual_norms)
        problem = None
        if not converged:
            problem = f"Newton did not converge ({reason})"
            J = m.min_jacobian()  # at the last Newton iterate: say why, when it is inverted or NaN
            if not np.isfinite(J) or J <= 0.0:
                problem += (f"; its last iterate has NaN/Inf (min J = {J:g})" if not np.isfinite(J)
                            else f"; its last iterate is inverted (element inversion, min J = {J:.3g} <= 0)")
        else:
            local_its = m.finish_local_newton()
            rho = m.rho_k.x.array
            if local_its < 0 or not self.comm.allreduce(bool(np.all(np.isfinite(rho))), op=MPI.LAND):
                problem = "local density Newton did not converge or gave NaN/Inf"
            elif (J := m.min_jacobian()) <= 0.0 or not np.isfinite(J):
                problem = f"element inversion (min J = {J:.3g} <= 0)"
        if problem is not None:
            m.u.x.array[:] = u_old
            m.rho_k.x.array[:] = m.rho_n.x.array
            return {"ok": False, "problem": problem, "newton_iterations": its, "residual_norms": norms}
        n = m.rho_k.function_space.dofmap.index_map.size_local * m.rho_k.function_space.dofmap.index_map_bs
        delta = m.rho_k.x.array[:n] - m.rho_n.x.array[:n]
        change = np.max(np.abs(delta), initial=0.0)
        m.accept()
        self.t, self.load_factor = t1, lf1
        return {"ok": True, "newton_iterations": its, "residual_norms": norms,
                "linear_iterations": self.solver.linear_iterations, "rate": delta / (t1 - t0),
                "max_density_change": self.comm.allreduce(float(change), op=MPI.MAX)}

    def _advance(self, t1: float, lf1: float, depth: int = 0) -> dict:
        result = self._attempt(t1, lf1)
        if result["ok"]:
            result["cuts"] = 0
            return result
        if depth >= self.scene["solver"]["max_cuts"]:
            raise StepFailure(f"step {self.step + 1} (t = {t1:g}): {result['problem']} after {depth} step cuts")
        logger.info("step %d: %s; cutting the step", self.step + 1, result["problem"])
        t_mid, lf_mid = 0.5 * (self.t + t1), 0.5 * (self.load_factor + lf1)
        first = self._advance(t_mid, lf_mid, depth + 1)
        second = self._advance(t1, lf1, depth + 1)
        return {"ok": True, "newton_iterations": first["newton_iterations"] + second["newton_iterations"],
                "residual_norms": second["residual_norms"],
                "linear_iterations": first["linear_iterations"] + second["linear_iterations"],
                "max_density_change": first["max_density_change"] + second["max_density_change"],
                "rate": second["rate"], "cuts": 1 + first["cuts"] + second["cuts"]}

    # --- records ---------------------------------------------------------------------------------------
    def _record(self, result: dict, dt: float) -> dict:
        m = self.model
        rec = {"step": self.step, "time": self.t, "dt": dt, "load_factor": self.load_factor,
               "max_density_change": result["max_density_change"],
               "newton_iterations": result["newton_iterations"], "residual_norms": result["residual_norms"],
               "linear_iterations": result["linear_iterations"], "cuts": result["cuts"],
               "error_estimate": result["error_estimate"], "rejected": result["rejected"],
               "density": m.density_stats(), "mass": m.mass()}
        u = getattr(m, "displacement", m.u)  # FluxModel: the collapsed displacement (None: no mechanics)
        if self.probe is not None and u is not None:
            values = self.probe(u)
            rec["probes"] = {p["name"]: [float(v) for v in values[i]]
                             for i, p in enumerate(self.scene["probe"])}
        if self.probe is not None and getattr(m, "nodal_density", None) is not None:
            values = self.probe(m.nodal_density)
            rec["probe_density"] = {p["name"]: float(values[i, 0]) for i, p in enumerate(self.scene["probe"])}
        return rec

    def summary(self) -> dict:
        m = self.model
        return {"name": self.scene["name"], "dim": m.dim, "dofs": self.ndofs, "ranks": self.comm.size,
                "wall_time_s": time.perf_counter() - self.t_start, "volume": m.volume,
                "status": self.status, "message": self.message,
                "loads": [{"on": ld["on"], "area": ld["area"], "force": [float(f) for f in ld["force"]]}
                          for ld in m.loads],
                "steps": self.records}

    def _progress(self, total: int, rec: dict) -> None:
        if self.comm.rank != 0 or not self.scene["output"]["progress"]:
            return
        done = min(20, int(20 * self.step / total))
        d = rec["density"]
        line = (f"[{'#' * done}{'.' * (20 - done)}] step {self.step}/{total} t={self.t:g} "
                f"load={self.load_factor:.2f} newton={rec['newton_iterations']} "
                f"rho=[{d['min']:.4g}, {d['max']:.4g}]")
        if sys.stderr.isatty():  # a live bar on a terminal, a line per tenth of the run in a log
            sys.stderr.write("\r" + line + ("\n" if self.step == total else ""))
        elif self.step == total or self.step % max(1, total // 10) == 0:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    # --- the run ---------------------------------------------------------------------------------------
    def _steps(self, fixed):
        """(t, load factor) at the end of each next step: the fixed schedule, or with time.adaptive the load
        steps as scheduled and then hold steps whose Δt grows by dt_growth after each step that needed no
        cut (implicit Euler is unconditionally stable), up to dt_max, until the schedule's end time."""
        tm = self.scene["time"]
        if not tm["adaptive"]:
            yield from fixed[self.step:]  # after a restart: from the checkpoint's step on
            return
        n_load, t_end = tm["load_steps"], fixed[-1][0]
        while self.step < n_load:
            yield fixed[self.step]
        while self.t < t_end * (1 - 1e-12):
            last = self.records[-1] if self.records and self.records[-1]["step"] > n_load else None
            if last is None:
                dt = tm["dt"]
            elif last["cuts"]:
                dt = last["dt"]
            elif last.get("error_estimate") is not None:  # time.error_tol: the step the estimate allows
                dt = last["dt"] * self._dt_factor(last["error_estimate"], tm["dt_growth"])
            else:
                dt = last["dt"] * tm["dt_growth"]
            yield (min(self.t + min(dt, tm["dt_max"]), t_end), 1.0)

    # --- local error control (time.error_tol) ----------------------------------------------------------
    MAX_REJECTIONS = 10

    def _tolerance(self) -> float:
        """Local density error allowed per unit time: time.error_tol × density.reference (0: no control)."""
        tm = self.scene["time"]
        return tm["error_tol"] * self.scene["density"]["reference"] if tm["adaptive"] else 0.0

    def _dt_factor(self, error: float, growth: float) -> float:
        """Error per unit time of a first-order method ∝ Δt, so Δt ∝ tol/e; safety 0.9, within [0.2, growth].
        (Per unit time rather than per step: the final error then stays below about tol × duration.)"""
        if error <= 0.0:
            return growth
        return min(growth, max(0.2, 0.9 * self._tolerance() / error))

    def _error_estimate(self, result: dict, dt: float):
        """Implicit Euler's local error per unit time, Δt/2·max|ρ̈|, with ρ̈ ≈ 2(r_n − r_{n−1})/(Δt_n + Δt_{n−1})
        from this and the previous hold step's rates r = Δρ/Δt at every density dof (max over ranks too);
        None without a previous uncut hold step."""
        if self._last_rate is None or result["cuts"]:
            return None
        rate0, dt0 = self._last_rate
        local = np.max(np.abs(result["rate"] - rate0), initial=0.0)
        return self.comm.allreduce(float(local), op=MPI.MAX) * dt / (dt + dt0)

    def _snapshot(self):
        """The state a checkpoint holds (checkpoint.state_functions), in memory, with t and the load factor."""
        arrays = [(f, f.x.array.copy()) for f in checkpoint.state_functions(self.model).values()]
        return arrays, self.t, self.load_factor

    def _restore(self, snap) -> None:
        arrays, self.t, self.load_factor = snap
        for f, a in arrays:
            f.x.array[:] = a
        checkpoint.settle(self.model)

    def _controlled(self, t1: float, lf1: float):
        """_advance; with time.error_tol, a hold step whose error estimate exceeds the tolerance is undone and
        redone with the Δt the estimate allows (at most MAX_REJECTIONS times). Returns (result, t1)."""
        tol, hold = self._tolerance(), self.step >= self.scene["time"]["load_steps"]
        rejected, newton, linear = 0, 0, 0
        while True:
            snap = self._snapshot() if tol > 0 and hold else None
            t0 = self.t
            result = self._advance(t1, lf1)
            estimate = self._error_estimate(result, t1 - t0) if snap is not None else None
            if estimate is None or estimate <= tol:
                break
            if rejected == self.MAX_REJECTIONS:
                logger.warning("step %d: local error estimate %.3g still > time.error_tol × ρ* = %.3g after "
                               "%d shorter retries; accepting it", self.step + 1, estimate, tol, rejected)
                break
            logger.info("step %d: local error estimate %.3g > %.3g; redoing it with a smaller step",
                        self.step + 1, estimate, tol)
            rejected += 1
            newton += result["newton_iterations"]
            linear += result["linear_iterations"]
            self._restore(snap)
            t1 = t0 + (t1 - t0) * self._dt_factor(estimate, 1.0)
        result.update(error_estimate=estimate, rejected=rejected,
                      newton_iterations=result["newton_iterations"] + newton,
                      linear_iterations=result["linear_iterations"] + linear)
        self._last_rate = (result["rate"], t1 - t0) if tol > 0 and hold and not result["cuts"] else None
        return result, t1

    def _at_equilibrium(self, rec: dict) -> bool:
        rate = self.scene["time"]["equilibrium_rate"]
        return rate > 0 and rec["load_factor"] >= 1.0 and rec["max_density_change"] < rate * rec["dt"]

    def run(self) -> dict:
        tm = self.scene["time"]
        steps = schedule(tm["load_steps"], tm["hold_steps"], tm["dt"], tm["load_dt_scale"])
        writing = self.out_dir is not None
        every = self.scene["output"].get("checkpoint_every", 0)
        if writing:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            if self.restarted_from is None:
                write_json_atomic(self.out_dir / checkpoint.SCENE, self.scene, self.comm)
            else:
                checkpoint.keep_series(self.out_dir, self.restarted_from, self.comm)
            if self.scene["output"]["vtx"]:
                if hasattr(self.model, "time_series"):  # nodal density: VTX of u and ρ as they are
                    self.cells = self.series = self.model.time_series(self.out_dir)
                else:
                    self.cells = CellAverage(self.model.rho_k, self.model.dx)
                    self.series = TimeSeries(self.out_dir, [("u.bp", self.model.u),
                                                            ("density.bp", self.cells.out)])
                self.cells.update()
                self.series.write(self.t)
        for observe in self.observers:
            observe(self)
        try:
            for t1, lf1 in self._steps(steps):
                t0 = self.t
                result, t1 = self._controlled(t1, lf1)
                self.step += 1
                rec = self._record(result, t1 - t0)
                self.records.append(rec)
                self._progress(len(steps), rec)
                for observe in self.observers:
                    observe(self)
                if writing:
                    if self.series is not None and self.step % self.scene["output"]["every"] == 0:
                        self.cells.update()
                        self.series.write(self.t)
                    write_json_atomic(self.out_dir / "summary.json", self.summary(), self.comm)
                    if every > 0 and self.step % every == 0:
                        checkpoint.save(self)
                if self._at_equilibrium(rec):
                    self.message = (f"biological equilibrium at step {self.step}, t = {self.t:g}: "
                                    f"max|Δρ|/Δt = {rec['max_density_change'] / rec['dt']:.3g} "
                                    f"< time.equilibrium_rate = {tm['equilibrium_rate']:g}")
                    break
            self.status = "completed"
            self.message = self.message or self._unstable_report()
        except StepFailure as e:
            self.status, self.message = "failed", str(e)
            raise
        finally:
            if writing:
                if self.series is not None:
                    self.series.close()
                write_json_atomic(self.out_dir / "summary.json", self.summary(), self.comm)
        return self.summary()

    def _unstable_report(self) -> str:
        """For m <= n (allow_unstable): how much of the density ended at a bound, in the summary's message."""
        den = self.scene["density"]
        if not self.scene.get("mechanics", True) or den["m"] > den["n"]:
            return ""
        V = self.model.rho_k.function_space
        a = self.model.rho_k.x.array[: V.dofmap.index_map.size_local * V.dofmap.index_map_bs]
        at_bound = (a <= den["min"] * (1 + 1e-9)) | (a >= den["max"] * (1 - 1e-9))
        at = self.comm.allreduce(int(at_bound.sum()), op=MPI.SUM)
        total = self.comm.allreduce(a.size, op=MPI.SUM)
        return (f"unstable density law (density.m = {den['m']:g} <= density.n = {den['n']:g}, "
                f"allow_unstable): {at} of {total} density values ended at density.min or density.max")


def run_scene(scene: dict, out_dir=None, comm=MPI.COMM_WORLD) -> dict:
    sim = Simulation(scene, out_dir, comm)
    try:
        return sim.run()
    finally:
        sim.solver.destroy()
