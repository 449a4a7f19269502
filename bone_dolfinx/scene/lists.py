"""The builders of the list tables of a scene: [[fix]], [[spring]], [[load]] (uniform or expression
tractions), [[probe]], [[density_bc]]. Imports no dolfinx."""

import dataclasses
import math

from bone_dolfinx.errors import SceneError, shown
from bone_dolfinx.scene.checks import LENGTH_LIMIT, _numbers, _require, check_table
from bone_dolfinx.scene.expression import ExpressionError, parse, variables_for
from bone_dolfinx.scene.keys import AXES, NUMBER
from bone_dolfinx.scene.tables import DensityBC, Distribution, Fix, Load, Probe, Spring

__all__ = ["build_fixes", "build_springs", "build_loads", "build_probes", "build_density_bcs"]


def _items(raw, section: str, cls) -> list:
    items = raw.get(section, [])
    if not isinstance(items, list):
        raise SceneError(f"'{section}' must be an array of tables ([[{section}]])")
    return [cls(**check_table(item, cls, f"{section}[{i}].")) for i, item in enumerate(items)]


def _components(comps, where: str, d: int) -> tuple[str, ...]:
    """Axis names of a [[fix]] or [[spring]], sorted and unique; None: every axis of the mesh."""
    axes = AXES[:d]
    if comps is None:
        comps = tuple(axes)
    _require(bool(comps) and all(isinstance(c, str) and c in axes for c in comps),
             f"{where}.components", comps, f"a list of {', '.join(axes)}")
    return tuple(sorted(set(comps), key=AXES.index))


def build_fixes(raw, d: int) -> tuple[Fix, ...]:
    out = []
    for i, fix in enumerate(_items(raw, "fix", Fix)):
        if fix.on is None and fix.point is None:
            raise SceneError(f"missing key 'fix[{i}].on': expected a boundary name (or 'point' = {d} "
                             "coordinates of a mesh node)")
        if fix.on is not None and fix.point is not None:
            raise SceneError(f"'fix[{i}]': expected exactly one of 'on' (a boundary name) or 'point' "
                             "(a mesh node)")
        if fix.point is not None:
            fix = dataclasses.replace(fix, point=_numbers(fix.point, f"fix[{i}].point", d))
        out.append(dataclasses.replace(fix, components=_components(fix.components, f"fix[{i}]", d)))
    return tuple(out)


def build_springs(raw, d: int) -> tuple[Spring, ...]:
    out = []
    for i, spring in enumerate(_items(raw, "spring", Spring)):
        if spring.stiffness <= 0:
            raise SceneError(f"'spring[{i}].stiffness' = {spring.stiffness}: expected a positive stiffness "
                             "(N/mm³)")
        if spring.center is not None:  # a ball joint: radial only, so no components
            if spring.components is not None:
                raise SceneError(f"'spring[{i}]': expected one of 'components' (a foundation on those axes) "
                                 "or 'center' (a ball joint, radial about the centre)")
            out.append(dataclasses.replace(spring, center=_numbers(spring.center, f"spring[{i}].center", d)))
            continue
        out.append(dataclasses.replace(spring, components=_components(spring.components, f"spring[{i}]", d)))
    return tuple(out)


def _traction(value, where: str, d: int) -> tuple:
    """d components, each a number or an expression of the coordinates and t (scene.expression)."""
    if not isinstance(value, (list, tuple)) or len(value) != d:
        raise SceneError(f"'{where}' = {shown(value)}: expected {d} components (numbers or expressions "
                         "such as \"10*(1 - x)\")")
    out = []
    for c, v in enumerate(value):
        if isinstance(v, str):
            try:
                out.append(parse(v, variables_for(d)).text)
            except ExpressionError as e:
                raise SceneError(f"'{where}[{c}]' = {shown(v)}: {e}") from None
        elif isinstance(v, NUMBER) and not isinstance(v, bool) and math.isfinite(v):
            out.append(float(v))
        else:
            raise SceneError(f"'{where}[{c}]' = {shown(v)}: expected a number or an expression string")
    return tuple(out)


def build_loads(raw, d: int) -> tuple[Load, ...]:
    out = []
    for i, load in enumerate(_items(raw, "load", Load)):
        given = [k for k in ("traction", "force") if getattr(load, k) is not None]
        if len(given) != 1:
            raise SceneError(f"'load[{i}]': expected exactly one of 'traction' (N/mm²) or 'force' (N)")
        where = f"load[{i}].{given[0]}"
        vector = (_traction(load.vector, where, d) if given[0] == "traction"
                  else _numbers(load.vector, where, d))
        load = dataclasses.replace(load, **{given[0]: vector})
        if load.distribution is not None:
            load = dataclasses.replace(load, distribution=_distribution(load, f"load[{i}]", d))
        out.append(load)
    return tuple(out)


def _distribution(load: Load, where: str, d: int) -> Distribution:
    """load.distribution = {kind, center, half_angle_deg}: a force's pressure about its line of action."""
    if isinstance(load.distribution, Distribution):  # a validated scene validated again
        return load.distribution
    if load.force is None:
        raise SceneError(f"'{where}.distribution': needs 'force' (N, the pressure's resultant), "
                         "not 'traction'")
    if d < 2:
        raise SceneError(f"'{where}.distribution': a pressure over a circle or sphere needs a 2-D or 3-D "
                         "mesh")
    if not any(load.force):
        raise SceneError(f"'{where}.force' = {list(load.force)}: a distributed pressure needs a non-zero "
                         "force (its direction is the line of action)")
    dist = Distribution(**check_table(load.distribution, Distribution, f"{where}.distribution."))
    center = _numbers(dist.center, f"{where}.distribution.center", d, bound=LENGTH_LIMIT)
    alpha = dist.half_angle_deg
    _require(0 < alpha <= 90, f"{where}.distribution.half_angle_deg", alpha, "an angle in (0, 90] degrees")
    return dataclasses.replace(dist, center=center, half_angle_deg=float(alpha))


def build_probes(raw, d: int) -> tuple[Probe, ...]:
    out, names = [], set()
    for i, probe in enumerate(_items(raw, "probe", Probe)):
        if probe.name in names:
            raise SceneError(f"'probe[{i}].name' = {shown(probe.name)}: probe names must be unique")
        names.add(probe.name)
        out.append(dataclasses.replace(probe, point=_numbers(probe.point, f"probe[{i}].point", d,
                                                             bound=LENGTH_LIMIT)))
    return tuple(out)


def build_density_bcs(raw, nodal: bool) -> tuple[DensityBC, ...]:
    bcs = _items(raw, "density_bc", DensityBC)
    for i, bc in enumerate(bcs):
        if (bc.value is None) == (bc.flux is None):
            raise SceneError(f"'density_bc[{i}]': "
                             "expected exactly one of 'value' (a density) or 'flux' (R·N)")
        if not nodal:
            raise SceneError(f"'density_bc[{i}]': boundary conditions on the density need density.flux > 0")
        if bc.value is not None and bc.value <= 0:
            raise SceneError(f"'density_bc[{i}].value' = {bc.value}: expected a positive density")
    return tuple(bcs)


