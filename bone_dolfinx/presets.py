"""Presets `fast`, `balanced`, `accurate`: a scene's resolution scaled along the measured speed/accuracy front.

A preset changes a scene relative to what it says, in the two knobs the fronts of README "Speed against
accuracy" show to matter: the mesh (h × `h`: mesh.cells ÷ h, mesh.mesh_size × h) and the time step (Δt × `dt`,
every stage keeping its length: the step counts scale, rounded, and Δt and time.load_dt_scale absorb the
rounding). `balanced` is the scene as written. A key given with --set is never changed by a preset (the user's
explicit choice wins); a scene without a scalable mesh (a surface without mesh.mesh_size) keeps its mesh.

Why these factors (measured, README "Presets"): on the humerus the mesh sets the error (total mass 8.5 / 6.2 /
2.6 % at mesh_size 12 / 8 / 6) and Δt barely does (density change < 0.4 % from Δt = 2 to 0.25), so `fast`
doubles Δt at no cost in accuracy; on the bending bar Δt matters for the mass (38× from Δt 2 to 0.25), so
`accurate` halves it. Newton tolerances are not part of a preset: quadratic convergence and the round-off stop
make the last iterations cheap, and a loose tolerance would leak into the density history.
"""

import logging

logger = logging.getLogger(__name__)

PRESETS = {
    "fast": {"h": 1.5, "dt": 2.0},
    "balanced": {"h": 1.0, "dt": 1.0},
    "accurate": {"h": 1.0 / 1.5, "dt": 0.5},
}
TIME_KEYS = ("time.dt", "time.load_steps", "time.hold_steps", "time.load_dt_scale")
MESH_KEYS = ("mesh.cells", "mesh.mesh_size")


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _scale_mesh(mesh: dict, h: float) -> dict:
    changed = {}
    cells = mesh.get("cells")
    if isinstance(cells, list) and cells and all(isinstance(c, int) and not isinstance(c, bool) for c in cells):
        mesh["cells"] = changed["mesh.cells"] = [max(1, round(c / h)) for c in cells]
    size = mesh.get("mesh_size")
    if _number(size):
        mesh["mesh_size"] = changed["mesh.mesh_size"] = size * h
    elif size is None and mesh.get("shape") == "humerus":  # its built-in default (geometry.humerus)
        mesh["mesh_size"] = changed["mesh.mesh_size"] = 8.0 * h
    return changed


def _scale_time(time: dict, k: float) -> dict:
    """Δt × k with every stage keeping its length (load_steps × load_dt_scale × dt, hold_steps × dt)."""
    dt, scale = time.get("dt", 1.0), time.get("load_dt_scale", 1.0)
    n_load, n_hold = time.get("load_steps", 10), time.get("hold_steps", 0)
    if not (all(_number(v) for v in (dt, scale)) and all(isinstance(n, int) for n in (n_load, n_hold))):
        return {}  # validation reports the bad value
    new_hold = max(1, round(n_hold / k)) if n_hold > 0 else 0
    new_dt = n_hold * dt / new_hold if n_hold > 0 else dt * k
    new_load = max(1, round(n_load / k)) if n_load > 0 else 0
    new_scale = n_load * scale * dt / (new_load * new_dt) if n_load > 0 else scale
    time.update(dt=new_dt, load_steps=new_load, hold_steps=new_hold, load_dt_scale=new_scale)
    return {"time.dt": new_dt, "time.load_steps": new_load, "time.hold_steps": new_hold,
            "time.load_dt_scale": new_scale}


def apply_preset(raw: dict, explicit=()) -> dict:
    """The raw scene with raw['preset'] applied (in place; returns what changed). `explicit`: the
    section.key paths given with --set, which the preset leaves alone."""
    name = raw.get("preset")
    if not isinstance(name, str) or name not in PRESETS:  # None, or a mistake that scene.validate reports
        return {}
    factors, explicit = PRESETS[name], set(explicit)
    changed = {}
    if factors["h"] != 1.0 and isinstance(raw.get("mesh"), dict) and not explicit & set(MESH_KEYS):
        changed |= _scale_mesh(raw["mesh"], factors["h"])
        if not changed:
            logger.warning("preset %s: this scene's mesh has no mesh.cells or mesh.mesh_size to scale; "
                           "only Δt is changed", name)
    if factors["dt"] != 1.0 and not explicit & set(TIME_KEYS):
        time = raw.setdefault("time", {})
        if isinstance(time, dict):
            changed |= _scale_time(time, factors["dt"])
    if changed:
        logger.info("preset %s: %s", name, ", ".join(f"{k} = {v}" for k, v in changed.items()))
    return changed
