"""Boundary loads on named regions, generic (no knowledge of any bone): tractions, forces spread over an
area, tractions that vary over the boundary and in time, a force as a pressure about its line of action
(bone_dolfinx.pressure), the region lookup with a "did you mean", and the
external work in UFL.

A total force f on a region becomes the uniform nominal traction f/A (A the region's area on the reference
mesh), so the region's resultant equals f on any mesh. A traction given as expressions of the coordinates
and t (bone_dolfinx.scene.expression, e.g. ["0", "10*(1 - x)"]) is compiled to UFL once: x, y, z from
SpatialCoordinate (the reference configuration), t the model's fem.Constant that the time loop sets to the
end of each step; its resultant and moment are its integrals over the region (:func:`resultant`).

The torque about an axis splits off by superposition (:func:`split_torque`): each region's traction t is
(t − g) + g, g the least-squares couple on the region with the region's moment about the axis; t − g keeps
the region's resultant and bending moment and has no moment about the axis, g is the pure axial couple.
"""

import difflib
from dataclasses import dataclass

from mpi4py import MPI

import dolfinx.fem as fem
import numpy as np
import ufl

from bone_dolfinx.errors import SceneError, shown
from bone_dolfinx.pressure import distributed_pressure
from bone_dolfinx.scene.expression import evaluate, parse, variables_for

__all__ = ["BoundaryLoad", "integrate", "region_tag", "boundary_loads", "torque_couple", "split_torque",
           "load_totals", "external_work",
           "compile_expression", "resultant", "describe", "UFL_FUNCTIONS"]

#: the UFL operations of the expression language's functions
UFL_FUNCTIONS = {"sin": ufl.sin, "cos": ufl.cos, "tan": ufl.tan, "exp": ufl.exp, "log": ufl.ln,
                 "sqrt": ufl.sqrt, "abs": abs, "tanh": ufl.tanh, "min": ufl.min_value, "max": ufl.max_value}


@dataclass(frozen=True)
class BoundaryLoad:
    """One [[load]] on the mesh: its region, tag, area, the nominal traction as UFL (`value`: a fem.Constant
    for a uniform one, an expression of x and t otherwise), and for a uniform load its traction and total
    force as arrays (None for an expression: use :func:`resultant`)."""

    on: str
    tag: int
    area: float
    traction: np.ndarray | None
    force: np.ndarray | None
    value: object = None
    expression: tuple | None = None  # the scene's components (numbers and expression texts)
    pressure: object = None  # pressure.DistributedPressure of a load with a distribution


def integrate(comm, form) -> float:
    """∫ form, summed over the ranks."""
    return comm.allreduce(fem.assemble_scalar(fem.form(form)), op=MPI.SUM)


def region_tag(geometry, name: str, where: str) -> int:
    """The facet tag of a named boundary region; a one-line SceneError (with a "did you mean") if unknown."""
    regions = geometry.regions
    if name not in regions:
        close = difflib.get_close_matches(name, list(regions), n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise SceneError(f"'{where}' = {shown(name)}: unknown boundary{hint}; expected one of "
                         f"{', '.join(regions) or '(none: this mesh has no named boundaries)'}")
    return regions[name]


def compile_expression(text, mesh, time):
    """A number or an expression text of the scene language as UFL on `mesh` (t: the fem.Constant `time`)."""
    if not isinstance(text, str):
        return ufl.as_ufl(float(text))
    d = mesh.topology.dim
    x = ufl.SpatialCoordinate(mesh)
    values = {name: x[i] for i, name in enumerate("xyz"[:d])} | {"t": time}
    return evaluate(parse(text, variables_for(d)), values, UFL_FUNCTIONS)


def _traction_value(components, mesh, time):
    parts = [ufl.as_ufl(compile_expression(c, mesh, time)) for c in components]
    return parts[0] if len(parts) == 1 else ufl.as_vector(parts)


def boundary_loads(scene_loads, geometry, ds, comm, time=None, thickness: float = 1.0) -> list[BoundaryLoad]:
    """Each scene Load on its region: uniform (a force f becomes f/area) or an expression traction. In 2-D
    the region is an edge and its area is length × material.thickness (a plate: f in N means f)."""
    mesh = geometry.mesh
    out = []
    for i, load in enumerate(scene_loads):
        tag = region_tag(geometry, load.on, f"load[{i}].on")
        area = integrate(comm, 1.0 * ds(tag)) * thickness
        if load.varies:
            if time is None:
                raise SceneError(f"'load[{i}].traction': an expression traction needs a model with a clock")
            out.append(BoundaryLoad(on=load.on, tag=tag, area=area, traction=None, force=None,
                                    value=_traction_value(load.traction, mesh, time),
                                    expression=tuple(load.traction)))
            continue
        if load.distribution is not None:
            p = distributed_pressure(load.distribution, load.vector, load.on, tag, ds, mesh, comm, thickness,
                                     f"load[{i}].distribution")
            out.append(BoundaryLoad(on=load.on, tag=tag, area=area, traction=None,
                                    force=np.asarray(load.vector, dtype=float), value=p.value, pressure=p))
            continue
        vec = np.asarray(load.vector, dtype=float)
        traction = vec / area if load.kind == "force" else vec
        value = fem.Constant(mesh, traction[0]) if len(traction) == 1 else fem.Constant(mesh, traction)
        out.append(BoundaryLoad(on=load.on, tag=tag, area=area, traction=traction, force=traction * area,
                                value=value))
    return out


def _patch_moments(load, axis, ds, mesh, comm):
    """(centroid c, second-moment tensor K = ∫ (|d|² I − d⊗d) ds with d = X − c, axial moment M) of one load's
    region, in reference positions; M = ∫ ((X − p0) × t)·e_a ds about the axis."""
    X = ufl.SpatialCoordinate(mesh)
    c = np.array([integrate(comm, X[i] * ds(load.tag)) for i in range(3)]) / load.area
    d = X - ufl.as_vector(c.tolist())
    K = np.array([[integrate(comm, ((ufl.dot(d, d) if i == j else 0) - d[i] * d[j]) * ds(load.tag))
                   for j in range(3)] for i in range(3)])
    p0, a = ufl.as_vector(axis.point.tolist()), ufl.as_vector(axis.direction.tolist())
    M = integrate(comm, ufl.dot(ufl.cross(X - p0, load.value), a) * ds(load.tag))
    return c, K, M


def torque_couple(load, axis, ds, mesh, comm):
    """The couple on a load's region that carries the load's moment about the axis: the traction
    g = ω × (X − c) (c the region's centroid, ω = M K⁻¹ e_a), whose resultant is zero and whose moment is
    M e_a — the least-squares traction field (min ∫ |g|² ds) with that resultant and moment."""
    c, K, M = _patch_moments(load, axis, ds, mesh, comm)
    omega = M * np.linalg.solve(K, np.asarray(axis.direction, dtype=float))
    X = ufl.SpatialCoordinate(mesh)
    return ufl.cross(fem.Constant(mesh, omega), X - fem.Constant(mesh, c))


def split_torque(loads, keep, axis, ds, mesh, comm) -> list[BoundaryLoad]:
    """Each load split by superposition, t = (t − g) + g with g its region's :func:`torque_couple`:
    ``keep = False`` gives the torque-free part t − g (the same resultant and moment but for the axial
    component, which is zero: region by region, so every section's shear and bending from the loads stay and
    its torque from them vanishes), ``keep = "only"`` the pure axial couple g."""
    if keep not in (False, "only"):
        raise ValueError(f"keep = {keep!r}: expected False (the torque-free part) or 'only' (the couple)")
    out = []
    for load in loads:
        g = torque_couple(load, axis, ds, mesh, comm)
        free = keep is False
        whole = load.force if load.force is not None else np.array(resultant(load, ds, comm, mesh)[0])
        force = np.array(whole, dtype=float) if free else np.zeros(3)
        out.append(BoundaryLoad(on=load.on, tag=load.tag, area=load.area, traction=None, force=force,
                                value=load.value - g if free else g))
    return out


def load_totals(loads, axis, ds, mesh, comm, factor: float = 1.0) -> dict:
    """The resultant (N), moment about the axis point p0 (N·mm) and its axial component about the axis of
    the loads (reference positions, times ``factor``, the load factor)."""
    X = ufl.SpatialCoordinate(mesh)
    force, moment = np.zeros(3), np.zeros(3)
    for load in loads:
        m = ufl.cross(X - ufl.as_vector(axis.point.tolist()), load.value)
        force += [integrate(comm, load.value[i] * ds(load.tag)) for i in range(3)]
        moment += [integrate(comm, m[i] * ds(load.tag)) for i in range(3)]
    force, moment = factor * force, factor * moment
    axial = float(moment @ axis.direction)
    return {"resultant": force.tolist(), "moment": moment.tolist(), "axial_moment": axial,
            "bending_moment": (moment - axial * np.asarray(axis.direction)).tolist()}


def external_work(loads, load_factor, v, ds, mesh=None):
    """Σ load_factor · t · v ds over the loaded regions (uniform tractions are fem.Constants, expressions
    depend on x and the time Constant: nothing recompiles when they change)."""
    work = 0
    for load in loads:
        work = work + load_factor * ufl.inner(load.value, v) * ds(load.tag)
    return work


def resultant(load: BoundaryLoad, ds, comm, mesh) -> tuple[list, list]:
    """(∫ t ds, ∫ x × t ds about the origin) of one load over its region, at the clock's current value:
    the force as d numbers, the moment as [] in 1-D, [M_z] in 2-D, [M_x, M_y, M_z] in 3-D."""
    t, x = load.value, ufl.SpatialCoordinate(mesh)
    if len(t.ufl_shape) == 0:
        return [integrate(comm, t * ds(load.tag))], []
    d = t.ufl_shape[0]
    force = [integrate(comm, t[i] * ds(load.tag)) for i in range(d)]
    if d == 2:
        return force, [integrate(comm, (x[0] * t[1] - x[1] * t[0]) * ds(load.tag))]
    m = ufl.cross(x, t)
    return force, [integrate(comm, m[i] * ds(load.tag)) for i in range(3)]


def describe(load: BoundaryLoad, ds, comm, mesh) -> dict:
    """A load in summary.json: region, area and total force; an expression traction adds its components and
    its moment about the origin, force and moment integrated at the clock's current value."""
    if load.pressure is not None:
        return {"on": load.on, "area": load.area, "force": [float(f) for f in load.force],
                "distribution": load.pressure.describe()}
    if load.expression is None:
        return {"on": load.on, "area": load.area, "force": [float(f) for f in load.force]}
    force, moment = resultant(load, ds, comm, mesh)
    return {"on": load.on, "area": load.area, "traction": list(load.expression), "force": force,
            "moment": moment}
