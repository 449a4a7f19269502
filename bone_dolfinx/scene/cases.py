"""Validation of the load-case keys: [[load_case]] tables, a list of humerus phases
(muscles.phase, muscles.weights), density.case_exponent, and the plate keys material.plane / thickness.

Kept beside validate.py (which calls these builders) so that the single-load path stays as it was.
Imports no dolfinx.
"""

import dataclasses
import re

from bone_dolfinx import muscles as table
from bone_dolfinx.errors import SceneError, shown
from bone_dolfinx.scene.schema import LoadCase, Muscles

__all__ = ["build_muscles", "build_load_cases", "check_plane", "check_cases"]

NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")  # a case name is a file name (u_<name>.bp)


def build_muscles(raw, check_table) -> Muscles:
    """muscles.phase: one phase of Table 1, or a list of them (one load case each) with muscles.weights."""
    mus = Muscles(**check_table(raw, Muscles, "muscles."))
    phases = table.PHASES
    if isinstance(mus.phase, str) and mus.phase not in phases:
        raise SceneError(f"'muscles.phase' = {shown(mus.phase)}: expected one of {', '.join(phases)} "
                         "or a list of them")
    if isinstance(mus.phase, tuple):
        ok = bool(mus.phase) and all(isinstance(p, str) and p in phases for p in mus.phase) \
            and len(set(mus.phase)) == len(mus.phase)
        if not ok:
            raise SceneError(f"'muscles.phase' = {shown(mus.phase)}: expected a list of distinct phases "
                             f"({', '.join(phases)})")
    if mus.weights is not None:
        if not isinstance(mus.phase, tuple):
            raise SceneError("'muscles.weights': needs a list of phases (muscles.phase = [\"II\", \"III\"])")
        w = mus.weights
        if len(w) != len(mus.phase) or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                 and x > 0 for x in w):
            raise SceneError(f"'muscles.weights' = {shown(w)}: expected {len(mus.phase)} positive numbers "
                             "(cycles per day, one per phase)")
        mus = dataclasses.replace(mus, weights=tuple(float(x) for x in w))
    return mus


def _renamed(error: SceneError, prefix: str) -> SceneError:
    """A [[load]] / [[fix]] error of a case's sub-table, with the key named in full."""
    text = str(error).replace("'load[", f"'{prefix}load[").replace("'fix[", f"'{prefix}fix[")
    return SceneError(text)


def build_load_cases(raw: dict, d: int, check_table, build_loads, build_fixes) -> tuple[LoadCase, ...]:
    items = raw.get("load_case", [])
    if not isinstance(items, list):
        raise SceneError("'load_case' must be an array of tables ([[load_case]])")
    out, names = [], set()
    for i, item in enumerate(items):
        where = f"load_case[{i}]."
        case = LoadCase(**check_table(item, LoadCase, where))
        if not NAME.match(case.name) or case.name in names:
            raise SceneError(f"'{where}name' = {shown(case.name)}: expected a unique name of letters, "
                             "digits, _ . -")
        names.add(case.name)
        if not case.weight > 0:
            raise SceneError(f"'{where}weight' = {case.weight}: expected a positive number (cycles per day)")
        try:
            loads = build_loads({"load": list(item.get("load", []))}, d)
            fixes = build_fixes({"fix": list(item.get("fix", []))}, d)
        except SceneError as e:
            raise _renamed(e, where) from None
        if not loads:
            raise SceneError(f"'{where}load': expected at least one [[load_case.load]]")
        out.append(dataclasses.replace(case, weight=float(case.weight), load=loads, fix=fixes))
    if out and raw.get("load"):
        raise SceneError("'load': with [[load_case]] every load belongs to a case ([[load_case.load]])")
    return tuple(out)


def check_plane(material, d: int) -> None:
    if material is None:
        return
    if material.plane == "stress" and d != 2:
        raise SceneError(f"'material.plane' = 'stress': plane stress needs a 2-D mesh (this one is {d}-D)")
    if not material.thickness > 0:
        raise SceneError(f"'material.thickness' = {material.thickness}: expected a positive thickness (mm)")
    if material.side_plate is not None and (d != 2 or material.plane != "stress"):
        raise SceneError("'material.side_plate': a side plate needs a 2-D mesh with "
                         "material.plane = \"stress\"")
    if material.thickness != 1.0 and d != 2:
        raise SceneError(f"'material.thickness' = {material.thickness}: a thickness needs a 2-D mesh")


def check_cases(load_cases, mus: Muscles, density) -> None:
    if load_cases and mus.phase is not None:
        raise SceneError("'muscles.phase': give the phases as load cases either with [[load_case]] or with "
                         "muscles.phase, not both")
    if not density.case_exponent >= 1.0:
        raise SceneError(f"'density.case_exponent' = {density.case_exponent}: expected a number >= 1")
    names = [c.name for c in load_cases] or ([f"phase{p}" for p in mus.phase] if isinstance(mus.phase, tuple)
                                             else [])
    if density.reference_case is not None and density.reference_case not in names:
        raise SceneError(f"'density.reference_case' = {shown(density.reference_case)}: expected the name "
                         f"of a load case ({', '.join(names) or 'this scene has none'})")
    if (load_cases or isinstance(mus.phase, tuple)) and density.nodal:
        raise SceneError("'load_case': load cases need the quadrature density (density.flux = 0)")
