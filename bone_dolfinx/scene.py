"""Scene files: TOML → a validated, defaults-filled dict; `--set section.key=value` overrides.

Every user mistake raises SceneError with one line naming the key (or file) and what was expected; the CLI
prints it without a traceback and exits with status 2 before anything is written.
"""

import copy
import difflib
import logging
import math
import tomllib
from pathlib import Path

from bone_dolfinx.presets import PRESETS, apply_preset

logger = logging.getLogger(__name__)


class SceneError(ValueError):
    pass


REQUIRED = object()
NUMBER = (int, float)

# section -> key -> (types, default). Lists of tables ([[fix]], [[load]], [[probe]]) are checked separately.
SCHEMA = {
    "mesh": {
        "shape": (str, REQUIRED),
        "size": (list, None),
        "cells": (list, None),
        "cell_type": (str, None),
        "degree": (int, 1),
        "quadrature_degree": (int, 2),
        "file": (str, None),
        "units": (str, "mm"),
        "mesh_size": (NUMBER, None),
        "patch_radius": (NUMBER, 10.0),  # mm: muscle patches = surface within this of the attachments
        "regions": (str, "humerus"),  # shape "surface": which named regions to find on it
    },
    "material": {"E": (NUMBER, 500.0), "nu": (NUMBER, 0.3)},
    "density": {
        "initial": (NUMBER + (dict,), 1.0),
        "reference": (NUMBER, 1.0),
        "stimulus": (NUMBER, 0.01),
        "rate": (NUMBER, 1.0),
        "n": (NUMBER, 2.0),
        "m": (NUMBER, 3.0),
        "min": (NUMBER, 0.01),
        "max": (NUMBER, 10.0),
        "allow_unstable": (bool, False),
        "local_rtol": (NUMBER, 1e-12),
        "local_max_it": (int, 50),
        "flux": (NUMBER, 0.0),  # R0 of the mass flux R = R0 ∇ρ; > 0 makes the density a nodal field
        "degree": (int, None),  # Lagrange degree of the nodal density (default: mesh.degree)
        "lumped": (bool, False),  # nodal density: lumped mass (vertex quadrature) in the transient and source
    },
    "time": {"dt": (NUMBER, 1.0), "load_steps": (int, 10), "hold_steps": (int, 0),
             # Δt of the load steps = load_dt_scale × dt (Taylor et al. 2009: 0.00025; see README).
             "load_dt_scale": (NUMBER, 1.0),
             # Adaptive hold steps: Δt grows by dt_growth per converged step (not after a cut) up to dt_max
             # (default 1000 dt), ending at the fixed schedule's end time or at biological equilibrium.
             "adaptive": (bool, False), "dt_growth": (NUMBER, 1.5), "dt_max": (NUMBER, None),
             # With adaptive: the local density error allowed per unit time, relative to density.reference;
             # Δt then follows implicit Euler's error estimate (steps above it are redone). 0: growth only.
             "error_tol": (NUMBER, 0.0),
             # Stop once max|Δρ|/Δt of a hold step falls below this (0: never; g/cm³ per unit time).
             "equilibrium_rate": (NUMBER, 0.0)},
    # Muscle forces of Taylor et al. 2009, Table 1, on the humerus patches (bone_dolfinx.loads).
    "muscles": {"phase": (str, None), "scale": (NUMBER, 1.0)},
    "solver": {
        "rtol": (NUMBER, 1e-10),
        "atol": (NUMBER, 1e-12),
        "max_it": (int, 25),
        "linear": (str, "auto"),
        "lu_threshold": (int, 50_000),  # make bench: GAMG overtakes MUMPS at ~1e4 (box) to ~5e4 (humerus)
        "tangent": (str, "consistent"),
        # "monolithic": u and ρ converge together (consistent tangent); "staggered": ρ frozen while u is
        # solved, then updated at the converged u — one pass per step, as most remodelling codes do.
        "coupling": (str, "monolithic"),
        "max_cuts": (int, 4),
        "petsc": (dict, {}),
    },
    "output": {"vtx": (bool, True), "every": (int, 1), "progress": (bool, True),
               "checkpoint_every": (int, 0)},  # steps between checkpoints (bone_dolfinx.checkpoint); 0 = none
}
LISTS = {
    "fix": {"on": (str, REQUIRED), "components": (list, None)},
    "load": {"on": (str, REQUIRED), "traction": (list, None), "force": (list, None)},
    "probe": {"name": (str, REQUIRED), "point": (list, REQUIRED)},
    # Nodal density only: a prescribed density (Dirichlet) or inflow mass flux R·N (Neumann) on a boundary.
    "density_bc": {"on": (str, REQUIRED), "value": (NUMBER, None), "flux": (NUMBER, None)},
}
# density.initial as a table: a named profile, evaluated from these keys (no Python from the scene file).
PROFILE = {
    "profile": (str, REQUIRED),
    "center": (list, REQUIRED),
    "width": (NUMBER, REQUIRED),
    "height": (NUMBER, REQUIRED),
    "base": (NUMBER, 1.0),
    "method": (str, "project"),
}
PROFILE_CHOICES = {"profile": ("hat", "gaussian"), "method": ("project", "interpolate")}
TOP = {"name": (str, "scene"), "preset": (str, None)}  # preset: bone_dolfinx.presets
CHOICES = {
    ("mesh", "shape"): ("interval", "rectangle", "box", "humerus", "surface"),
    ("mesh", "units"): ("mm", "m", "cm"),
    ("solver", "linear"): ("auto", "lu", "gamg"),
    ("solver", "tangent"): ("consistent", "frozen"),
    ("solver", "coupling"): ("monolithic", "staggered"),
    ("mesh", "regions"): ("humerus", "none"),
}


def _type_name(types) -> str:
    types = types if isinstance(types, tuple) else (types,)
    names = {int: "an integer", float: "a number", str: "a string", list: "a list", dict: "a table",
             bool: "true or false"}
    if types == NUMBER:
        return "a number"
    return " or ".join(names.get(t, t.__name__) for t in types if not (t is int and float in types))


def _unknown(key: str, known, where: str) -> SceneError:
    close = difflib.get_close_matches(key, list(known), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    return SceneError(f"unknown key '{where}{key}'{hint}; expected one of: {', '.join(sorted(known))}")


def _check_table(table: dict, schema: dict, where: str) -> dict:
    if not isinstance(table, dict):
        raise SceneError(f"'{where.rstrip('.')}' must be a table")
    out = {}
    for key, value in table.items():
        if key not in schema:
            raise _unknown(key, schema, where)
    for key, (types, default) in schema.items():
        if key not in table:
            if default is REQUIRED:
                raise SceneError(f"missing key '{where}{key}': expected {_type_name(types)}")
            out[key] = copy.deepcopy(default)
            continue
        value = table[key]
        ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in
                                                (types if isinstance(types, tuple) else (types,)))
        if not ok:
            raise SceneError(f"'{where}{key}' = {value!r}: expected {_type_name(types)}")
        if isinstance(value, float) and not math.isfinite(value):
            raise SceneError(f"'{where}{key}' = {value!r}: expected a finite number")
        out[key] = value
    return out


def _numbers(value, key: str, length: int | None = None) -> list[float]:
    if not isinstance(value, list) or not all(isinstance(v, NUMBER) and not isinstance(v, bool) for v in value):
        raise SceneError(f"'{key}' = {value!r}: expected a list of numbers")
    if length is not None and len(value) != length:
        raise SceneError(f"'{key}' = {value!r}: expected {length} numbers")
    return [float(v) for v in value]


def _positive(scene: dict, section: str, key: str, strict: bool = True):
    v = scene[section][key]
    if (v <= 0) if strict else (v < 0):
        raise SceneError(f"'{section}.{key}' = {v}: expected a {'positive' if strict else 'non-negative'} number")


def validate(raw: dict) -> dict:
    """Check keys and types, fill defaults, check ranges. Returns a new dict."""
    known = set(TOP) | set(SCHEMA) | set(LISTS)
    for key in raw:
        if key not in known:
            raise _unknown(key, known, "")
    scene = {"name": raw.get("name", TOP["name"][1]), "preset": raw.get("preset")}
    if not isinstance(scene["name"], str):
        raise SceneError(f"'name' = {scene['name']!r}: expected a string")
    if scene["preset"] is not None and (not isinstance(scene["preset"], str) or scene["preset"] not in PRESETS):
        raise SceneError(f"'preset' = {scene['preset']!r}: expected one of {', '.join(PRESETS)}")
    if "mesh" not in raw:
        raise SceneError("missing section '[mesh]': expected a table with at least 'shape'")
    for section, schema in SCHEMA.items():
        scene[section] = _check_table(raw.get(section, {}), schema, f"{section}.")
    for section, schema in LISTS.items():
        items = raw.get(section, [])
        if not isinstance(items, list):
            raise SceneError(f"'{section}' must be an array of tables ([[{section}]])")
        scene[section] = [_check_table(item, schema, f"{section}[{i}].") for i, item in enumerate(items)]
    for (section, key), choices in CHOICES.items():
        if scene[section][key] not in choices:
            raise SceneError(f"'{section}.{key}' = {scene[section][key]!r}: expected one of {', '.join(choices)}")

    mesh = scene["mesh"]
    dims = {"interval": 1, "rectangle": 2, "box": 3, "humerus": 3, "surface": 3}
    d = dims[mesh["shape"]]
    scene["dim"] = d
    if mesh["shape"] in ("interval", "rectangle", "box"):
        for key in ("size", "cells"):
            if mesh[key] is None:
                raise SceneError(f"missing key 'mesh.{key}': expected a list of {d} numbers for shape '{mesh['shape']}'")
        mesh["size"] = _numbers(mesh["size"], "mesh.size", d)
        if min(mesh["size"]) <= 0:
            raise SceneError(f"'mesh.size' = {mesh['size']}: expected positive lengths")
        if not all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in mesh["cells"]) \
                or len(mesh["cells"]) != d:
            raise SceneError(f"'mesh.cells' = {mesh['cells']!r}: expected {d} positive integers")
    if mesh["shape"] == "surface" and not mesh["file"]:
        raise SceneError("missing key 'mesh.file': expected the path of a closed surface (STL, OBJ, VTP, PLY)")
    if mesh["degree"] not in (1, 2, 3):
        raise SceneError(f"'mesh.degree' = {mesh['degree']}: expected 1, 2 or 3")
    if not 1 <= mesh["quadrature_degree"] <= 8:
        raise SceneError(f"'mesh.quadrature_degree' = {mesh['quadrature_degree']}: expected 1 to 8")

    # No [material] section and no loads or fixes: a density-only scene (the nodal density model solves the
    # density equation alone). A scene with loads but no [material] keeps the default material.
    scene["mechanics"] = "material" in raw or bool(raw.get("load")) or bool(raw.get("fix"))
    mat = scene["material"]
    if mat["E"] <= 0:
        raise SceneError(f"'material.E' = {mat['E']}: expected a positive Young's modulus (N/mm²)")
    if not -1.0 < mat["nu"] < 0.5:
        raise SceneError(f"'material.nu' = {mat['nu']}: expected a Poisson's ratio in (-1, 0.5)")

    den = scene["density"]
    for key in ("reference", "min", "max", "local_rtol"):
        _positive(scene, "density", key)
    for key in ("stimulus", "rate"):
        _positive(scene, "density", key, strict=False)
    if den["min"] >= den["max"]:
        raise SceneError(f"'density.min' = {den['min']} must be below 'density.max' = {den['max']}")
    if isinstance(den["initial"], NUMBER) and den["initial"] <= 0:
        raise SceneError(f"'density.initial' = {den['initial']}: expected a positive density (g/cm³)")
    _positive(scene, "density", "flux", strict=False)
    nodal = den["flux"] > 0
    if den["degree"] is not None and den["degree"] not in (1, 2, 3):
        raise SceneError(f"'density.degree' = {den['degree']}: expected 1, 2 or 3")
    if den["lumped"] and (not nodal or (den["degree"] or mesh["degree"]) != 1):
        raise SceneError("'density.lumped' = true: needs a linear nodal density (density.flux > 0, "
                         "density.degree = 1)")
    if not nodal and not scene["mechanics"]:
        raise SceneError("no [material], [[load]] or [[fix]]: a scene without mechanics needs a nodal density "
                         "(set density.flux > 0)")
    if isinstance(den["initial"], dict):
        if not nodal:
            raise SceneError("'density.initial': a density profile needs a nodal density (set density.flux > 0); "
                             "expected a number")
        den["initial"] = _profile(den["initial"], d)
    ini = den["initial"]
    lo, hi = (ini, ini) if not isinstance(ini, dict) else sorted((ini["base"], ini["base"] + ini["height"]))
    if lo < den["min"] or hi > den["max"]:  # refused, not clipped: the bounds are part of the model
        shown = ini if not isinstance(ini, dict) else f"[{lo:g}, {hi:g}] (profile)"
        raise SceneError(f"'density.initial' = {shown}: expected a density within [density.min, density.max] "
                         f"= [{den['min']:g}, {den['max']:g}]")
    for i, bc in enumerate(scene["density_bc"]):
        given = [k for k in ("value", "flux") if bc[k] is not None]
        if len(given) != 1:
            raise SceneError(f"'density_bc[{i}]': expected exactly one of 'value' (a density) or 'flux' (R·N)")
        if not nodal:
            raise SceneError(f"'density_bc[{i}]': boundary conditions on the density need density.flux > 0")
        if bc["value"] is not None and bc["value"] <= 0:
            raise SceneError(f"'density_bc[{i}].value' = {bc['value']}: expected a positive density")

    _positive(scene, "time", "dt")
    for key in ("load_steps", "hold_steps"):
        _positive(scene, "time", key, strict=False)
    if scene["time"]["load_steps"] + scene["time"]["hold_steps"] == 0:
        raise SceneError("'time.load_steps' + 'time.hold_steps' = 0: expected at least one step")
    for key in ("rtol", "atol"):
        _positive(scene, "solver", key)
    for key in ("max_it", "lu_threshold"):
        _positive(scene, "solver", key)
    _positive(scene, "solver", "max_cuts", strict=False)
    _positive(scene, "output", "every")
    _positive(scene, "output", "checkpoint_every", strict=False)

    axes = "xyz"[:d]
    for i, fix in enumerate(scene["fix"]):
        comps = fix["components"]
        if comps is None:
            fix["components"] = list(range(d))
            continue
        if not all(isinstance(c, str) and c in axes for c in comps) or not comps:
            raise SceneError(f"'fix[{i}].components' = {comps!r}: expected a list of {', '.join(axes)}")
        fix["components"] = sorted({axes.index(c) for c in comps})
    for i, load in enumerate(scene["load"]):
        given = [k for k in ("traction", "force") if load[k] is not None]
        if len(given) != 1:
            raise SceneError(f"'load[{i}]': expected exactly one of 'traction' (N/mm²) or 'force' (N)")
        load["kind"] = given[0]
        load["vector"] = _numbers(load[given[0]], f"load[{i}].{given[0]}", d)
    phase = scene["muscles"]["phase"]
    if phase is not None:
        from bone_dolfinx.loads import PHASES, muscle_loads

        if phase not in PHASES:
            raise SceneError(f"'muscles.phase' = {phase!r}: expected one of {', '.join(PHASES)} (Table 1)")
        if d != 3:
            raise SceneError("'muscles.phase': muscle loads need a 3-D humerus mesh")
        scene["load"] += muscle_loads(phase, scene["muscles"]["scale"])
    _positive(scene, "time", "load_dt_scale")
    _positive(scene, "time", "equilibrium_rate", strict=False)
    if scene["time"]["dt_growth"] < 1.0:
        raise SceneError(f"'time.dt_growth' = {scene['time']['dt_growth']}: expected a factor >= 1")
    if scene["time"]["dt_max"] is None:
        scene["time"]["dt_max"] = 1000.0 * scene["time"]["dt"]
    _positive(scene, "time", "dt_max")
    _positive(scene, "time", "error_tol", strict=False)
    if scene["time"]["error_tol"] > 0 and not scene["time"]["adaptive"]:
        raise SceneError(f"'time.error_tol' = {scene['time']['error_tol']}: needs time.adaptive = true")
    names = set()
    for i, probe in enumerate(scene["probe"]):
        probe["point"] = _numbers(probe["point"], f"probe[{i}].point", d)
        if probe["name"] in names:
            raise SceneError(f"'probe[{i}].name' = {probe['name']!r}: probe names must be unique")
        names.add(probe["name"])
    return scene


def _profile(table: dict, d: int) -> dict:
    """density.initial = {profile = "hat" | "gaussian", center = [...], width, height, base, method}."""
    prof = _check_table(table, PROFILE, "density.initial.")
    for key, choices in PROFILE_CHOICES.items():
        if prof[key] not in choices:
            raise SceneError(f"'density.initial.{key}' = {prof[key]!r}: expected one of {', '.join(choices)}")
    prof["center"] = _numbers(prof["center"], "density.initial.center")
    if not 1 <= len(prof["center"]) <= d:
        raise SceneError(f"'density.initial.center' = {prof['center']}: expected 1 to {d} numbers (x, y, z)")
    if prof["width"] <= 0:
        raise SceneError(f"'density.initial.width' = {prof['width']}: expected a positive length")
    if min(prof["base"], prof["base"] + prof["height"]) <= 0:
        raise SceneError(f"'density.initial': base = {prof['base']}, height = {prof['height']}: "
                         "expected a positive density everywhere (base > 0 and base + height > 0)")
    return prof


def parse_value(text: str):
    """A --set value is read as a TOML value (number, bool, list, inline table), else taken as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(raw: dict, overrides: list[str]) -> dict:
    raw = copy.deepcopy(raw)
    for item in overrides:
        if "=" not in item:
            raise SceneError(f"--set {item!r}: expected section.key=value")
        path, text = item.split("=", 1)
        keys = path.strip().split(".")
        node = raw
        for k in keys[:-1]:
            if k.isdigit() and isinstance(node, list):
                idx = int(k)
                if idx >= len(node):
                    raise SceneError(f"--set {path}: index {idx} out of range")
                node = node[idx]
            else:
                node = node.setdefault(k, {})
            if not isinstance(node, (dict, list)):
                raise SceneError(f"--set {path}: '{k}' is not a table")
        node[keys[-1]] = parse_value(text.strip())
    return raw


def load_scene(path, overrides=()) -> dict:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise SceneError(f"scene file '{path}': cannot read ({e.strerror})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"scene file '{path}': not valid TOML ({e})") from None
    scene = _resolve(raw, overrides)
    scene["source"] = str(path)
    # A mesh file named in the scene is relative to the scene file; one given with --set, to the caller.
    file = scene["mesh"]["file"]
    if file and not Path(file).is_absolute() and not any(o.strip().startswith("mesh.file=") for o in overrides):
        scene["mesh"]["file"] = str((path.parent / file).resolve())
    return scene


def from_dict(raw: dict, overrides=()) -> dict:
    """Validate a scene given as a dict (tests and demos build scenes in Python)."""
    return _resolve(raw, overrides)


def _resolve(raw: dict, overrides) -> dict:
    """--set overrides, then the preset (never on a key given with --set), then validation."""
    raw = apply_overrides(raw, list(overrides))
    apply_preset(raw, explicit=[o.split("=", 1)[0].strip() for o in overrides])
    return validate(raw)
