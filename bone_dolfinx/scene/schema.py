"""The scene as frozen dataclasses, one per section: the single place where keys, types and defaults live.

Each field carries its accepted TOML types in its metadata (``key(...)``); ``validate`` checks a raw TOML
table against them and builds the section. Derived facts (dimension, whether mechanics or a nodal density
are on, the muscle loads of a humerus phase) are properties, so the user's input is never rewritten and
``Scene.to_dict()`` gives back a table that validates to the same scene (``scene.json`` round-trips).
Imports no dolfinx.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from bone_dolfinx import muscles
from bone_dolfinx.scene.initial import Regions, ValuesFile
from bone_dolfinx.scene.keys import AXES, NUMBER, REQUIRED, key
from bone_dolfinx.scene.tables import Case, DensityBC, Fix, Load, LoadCase, Probe, Spring

__all__ = ["NUMBER", "REQUIRED", "Mesh", "SidePlate", "Material", "Profile", "Image", "Cortical", "Density",
           "Time", "Regions", "ValuesFile", "Muscles", "Metrics", "Solver", "Output", "Fix", "Spring", "Load",
           "Probe", "DensityBC", "LoadCase", "Case", "Scene", "SECTIONS", "LISTS", "AXES",
           "DEFAULT_MESH_SIZE", "BONE_SHAPES"]

#: shape -> mesh.mesh_size (mm) when the scene gives none (the parametric humerus: ~2.3k tets).
DEFAULT_MESH_SIZE = {"humerus": 8.0, "femur2d": 4.0}
#: Mesh shapes that are bones (3-D, in a bone frame with +y along the long axis): `bone-dolfinx run` writes
#: DIR/metrics.json for them (bone_dolfinx.metrics).
BONE_SHAPES = ("humerus", "surface")


@dataclass(frozen=True)
class Mesh:
    shape: str = key(REQUIRED, str, ("interval", "rectangle", "box", "humerus", "surface",
                                                "femur2d"))
    size: tuple | None = key(None, list)  # mm; interval [L], rectangle [Lx, Ly], box [Lx, Ly, Lz]
    cells: tuple | None = key(None, list)
    cell_type: str | None = key(None, str)
    degree: int = key(1, int)  # Lagrange degree of u
    quadrature_degree: int = key(2, int)  # of dx and of the quadrature density
    file: str | None = key(None, str)  # shape "surface"
    units: str = key("mm", str, ("mm", "m", "cm"))  # of the surface file
    mesh_size: float | None = key(None, NUMBER)  # mm (humerus default: DEFAULT_MESH_SIZE)
    patch_radius: float = key(10.0, NUMBER)  # mm: muscle patches = surface within this of the attachments
    # shape "surface": which regions to find on it (bone_dolfinx.geometry.humerus, .femur3d), or none
    regions: str = key("humerus", str, ("humerus", "femur", "none"))

    @property
    def dim(self) -> int:
        return {"interval": 1, "rectangle": 2, "femur2d": 2}.get(self.shape, 3)


@dataclass(frozen=True)
class SidePlate:
    """material.side_plate (plane stress): a second plate `thickness` mm thick over the cells whose midpoint
    lies in `box`, sharing the main plate's nodes and density (bone_dolfinx/side_plate.py)."""

    thickness: float = key(REQUIRED, NUMBER)  # mm
    box: tuple = key(REQUIRED, list)  # [[x0, y0], [x1, y1]], mm


@dataclass(frozen=True)
class Material:
    E: float = key(500.0, NUMBER)  # N/mm²
    nu: float = key(0.3, NUMBER)
    # 2-D only: "strain" (the default: ε_zz = 0) or "stress" (σ_zz = 0, a plate; docs/model.md)
    plane: str = key("strain", str, ("strain", "stress"))
    thickness: float = key(1.0, NUMBER)  # mm, 2-D: a force f (N) on an edge of length L is f/(L·thickness)
    side_plate: SidePlate | None = key(None, dict)  # plane stress: a side plate over a box (SidePlate)


@dataclass(frozen=True)
class Profile:
    """density.initial as a table: a named profile evaluated from these keys (no Python from the scene)."""

    profile: str = key(REQUIRED, str, ("hat", "gaussian"))
    center: tuple = key(REQUIRED, list)
    width: float = key(REQUIRED, NUMBER)
    height: float = key(REQUIRED, NUMBER)
    base: float = key(1.0, NUMBER)
    method: str = key("project", str, ("project", "interpolate"))

    @property
    def range(self) -> tuple[float, float]:
        return tuple(sorted((self.base, self.base + self.height)))


@dataclass(frozen=True)
class Image:
    """density.initial = {image, calibration}: ρ = a + b·value of a voxel image (a .npz with `values`, a d-D
    array, `origin` and `spacing`: the first voxel's centre and the voxel size, mm), interpolated linearly
    between voxel centres at the density's points and bounded by density.min/max (bone_dolfinx.image)."""

    image: str = key(REQUIRED, str)
    calibration: tuple = key(REQUIRED, list)  # [a, b]


@dataclass(frozen=True)
class Cortical:
    """density.cortical: the cells within `thickness` mm of the outer surface (or of the boundary region `on`)
    start at `initial` and, with `frozen` (the paper's Discussion), do not remodel. Quadrature density
    only."""

    thickness: float = key(REQUIRED, NUMBER)  # mm
    initial: float = key(REQUIRED, NUMBER)  # g/cm³
    on: str | None = key(None, str)  # a named boundary region; None: the whole outer surface
    frozen: bool = key(True, bool)  # False: only a non-uniform initial density (the shell remodels too)


@dataclass(frozen=True)
class Density:
    # g/cm³; or a table: a Profile (nodal), an Image, Regions or a ValuesFile (scene.initial)
    initial: float | Profile | Image | Regions | ValuesFile = key(1.0, NUMBER + (dict,))
    reference: float = key(1.0, NUMBER)  # ρ*
    stimulus: float = key(0.01, NUMBER)  # ψ*, N/mm²
    rate: float = key(1.0, NUMBER)  # c
    # the source: "kuhl" c[(ρ/ρ*)^(n−m) ψ_neo − ψ*]; "relative" c ρ/ψ* [(ρ/ρ*)^n ψ_neo − ψ*]
    # (density.RelativeLaw)
    law: str = key("kuhl", str, ("kuhl", "relative", "huiskes"))
    n: float = key(2.0, NUMBER)
    m: float = key(3.0, NUMBER)
    min: float = key(0.01, NUMBER)
    max: float = key(10.0, NUMBER)
    allow_unstable: bool = key(False, bool)
    local_rtol: float = key(1e-12, NUMBER)
    local_max_it: int = key(50, int)
    flux: float = key(0.0, NUMBER)  # R0 of the mass flux R = R0 ∇ρ; > 0 makes the density a nodal field
    degree: int | None = key(None, int)  # Lagrange degree of the nodal density (default: mesh.degree)
    lumped: bool = key(False, bool)  # nodal density: lumped mass (vertex quadrature) in transient and source
    # Load cases: the stimulus is the power mean (Σ w_i ψ_neo,i^p)^(1/p) of the cases' energies (p ≥ 1)
    case_exponent: float = key(1.0, NUMBER)
    # Load cases: ψ*(X) = the stimulus of this case at the initial density (site-specific homeostasis)
    reference_case: str | None = key(None, str)
    # Nodal density: "vi" (the default) bounds the unknown itself (PETSc's reduced-space variational-
    # inequality Newton, vinewtonrsls; docs/flux.md); "clip" only in the constitutive terms, so it can fall
    # through density.min and below zero. The quadrature density is always bounded ("clip" is refused there).
    nodal_bounds: str = key("vi", str, ("clip", "vi"))
    cortical: Cortical | None = key(None, dict)  # a cortical shell (Cortical); None: none
    # "huiskes": D_t ρ = B(S − (1 ± s)k) outside the lazy zone |S − k| ≤ s k, 0 inside, S = ψ/ρ (k = stimulus,
    # B = rate, s = lazy_zone; m is not used)
    lazy_zone: float = key(0.0, NUMBER)  # s, the half width of the Huiskes lazy zone relative to k

    @property
    def nodal(self) -> bool:
        return self.flux > 0

    @property
    def effective_m(self) -> float:
        """The m of Kuhl's law this law's stimulus has: m, or 1 for Huiskes (S = ψ/ρ = (ρ/ρ*)^(n−1) ψ_neo/ρ*).
        """
        return 1.0 if self.law == "huiskes" else self.m

    @property
    def unstable(self) -> bool:
        """m ≤ n (Huiskes: n ≥ 1; relative: n ≤ 0): a law that needs allow_unstable."""
        if self.law == "relative":
            return self.n <= 0
        return self.effective_m <= self.n

    @property
    def instability(self) -> str:
        """Why the law is unstable, in the scene's keys (for messages)."""
        if self.law == "huiskes":
            return f"density.law = \"huiskes\" with density.n = {self.n:g} >= 1"
        return f"density.m = {self.m:g} <= density.n = {self.n:g}"


@dataclass(frozen=True)
class Time:
    dt: float = key(1.0, NUMBER)
    load_steps: int = key(10, int)
    hold_steps: int = key(0, int)
    # Δt of the load steps = load_dt_scale × dt (Taylor et al. 2009: 0.00025; docs/model.md).
    load_dt_scale: float = key(1.0, NUMBER)
    # Adaptive hold steps: Δt grows by dt_growth per converged step (not after a cut) up to dt_max
    # (default 1000 dt), ending at the fixed schedule's end time or at biological equilibrium.
    adaptive: bool = key(False, bool)
    dt_growth: float = key(1.5, NUMBER)
    dt_max: float | None = key(None, NUMBER)  # None: 1000 dt (dt_limit)
    # With adaptive: the local density error allowed per unit time, relative to density.reference.
    error_tol: float = key(0.0, NUMBER)
    # Stop once max|Δρ|/Δt of a hold step falls below this (0: never; g/cm³ per unit time).
    equilibrium_rate: float = key(0.0, NUMBER)
    # "history": implicit Euler in time; "equilibrium": the biological equilibrium D_tρ = 0 solved directly
    # at every load step (no hold steps): models/coupling.py, docs/model.md
    mode: str = key("history", str, ("history", "equilibrium"))

    @property
    def dt_limit(self) -> float:
        """The largest adaptive Δt: time.dt_max, by default 1000 × time.dt."""
        return self.dt_max if self.dt_max is not None else 1000.0 * self.dt


@dataclass(frozen=True)
class Muscles:
    """Taylor et al. 2009, Table 1, on the humerus patches (bone_dolfinx.muscles)."""

    # one phase (str), or several (a list: one load case per phase, weighted by `weights`)
    phase: str | tuple | None = key(None, (str, list))
    scale: float = key(1.0, NUMBER)
    weights: tuple | None = key(None, list)  # cycles per day of each listed phase (default: equal)
    # The muscles' moment about the fitted shaft axis (bone_dolfinx.metrics.axis, window metrics.shaft), split
    # off each patch's load by superposition (bone_dolfinx.loading.split_torque): true, the loads as given;
    # false, the torque-free control (each patch keeps its resultant and bending moment, its moment about
    # the axis is zero); "only", the pure axial couples that false removed (true = false + "only").
    torque: bool | str = key(True, (bool, str), (True, False, "only"))
    # The two ambiguities of Table 1: every direction rotated by this angle about the frame's +y axis
    # (right-handed), and group -> [x, y, z] replacing the table's direction of that group in this phase
    # (e.g. {latissimus = [-0.49, 0.39, -0.78]}: the phase II latissimus with its x component flipped).
    frame_rotation_deg: float = key(0.0, NUMBER)
    direction: dict = key({}, dict)


@dataclass(frozen=True)
class Metrics:
    """What bone_dolfinx.metrics measures on a 3-D bone scene (docs/humerus.md, "Metrics")."""

    # mm along the bone frame's +y: the shaft window (axis fit, slabs, DXA region of interest)
    shaft: tuple = key([-250.0, -30.0], list)
    slab: float = key(10.0, NUMBER)  # mm: thickness of the shaft slabs along the fitted axis
    # slabs whose formed bone has a circular concentration below this are not used by the helical fit
    min_concentration: float = key(0.3, NUMBER)
    attachment_radius: float = key(20.0, NUMBER)  # mm: formed mass "at" a muscle patch or a support
    ash_fraction: float = key(0.6, NUMBER)  # mineral / apparent density, for the synthetic DXA
    pixel_mm: float = key(1.0, NUMBER)  # DXA pixel size
    beam: str = key("ap", str, ("ap", "lateral"))  # DXA beam: antero-posterior (along x) or lateral (along z)
    # the clinical femoral-neck and total-hip DXA regions (the OpenSim femur, mesh.regions = "femur", beam
    # "ap": bone_dolfinx/metrics/hip.py)
    hip: bool = key(False, bool)


@dataclass(frozen=True)
class Solver:
    rtol: float = key(1e-10, NUMBER)
    atol: float = key(0.0, NUMBER)  # absolute ||F|| test, in the scene's force units; 0 = off
    max_it: int = key(25, int)
    linear: str = key("auto", str, ("auto", "lu", "gamg"))
    lu_threshold: int = key(50_000, int)  # docs/benchmarks.md: GAMG overtakes MUMPS at ~1e4-5e4 DOFs
    tangent: str = key("consistent", str, ("consistent", "frozen"))
    # "monolithic": u and ρ converge together (consistent tangent); "staggered": ρ frozen while u is
    # solved, then updated at the converged u — one pass per step, as most remodelling codes do.
    # "explicit": as staggered, then the forward-Euler density update ρ_n + Δt·source(ρ_n, ψ_neo(u)) (the
    # scheme of Weinans et al. 1992 and most remodelling codes; no local solve; quadrature density only)
    coupling: str = key("monolithic", str, ("monolithic", "staggered", "explicit"))
    max_cuts: int = key(4, int)
    # How the Krylov method applies the tangent: "assembled" (the matrix, assembled every Newton iteration),
    # "action" (one vector assembly of ufl.action(J, x) per Krylov iteration; the matrix only for a fresh
    # preconditioner: tangent_action.py), "factored" (K load cases: blockdiag(E_i) + Gᵀ diag(c) G, one
    # factorisation for all cases: case_operator.py), "auto" (action where measured faster:
    # docs/benchmarks.md)
    operator: str = key("auto", str, ("auto", "assembled", "action", "factored"))
    # Reuse the preconditioner (MUMPS factors, GAMG hierarchy) across Newton iterations and steps until a
    # solve needs this many Krylov iterations more than the last fresh one; 0: fresh at every iteration
    reuse_preconditioner: int = key(10, int)
    predictor: bool = key(True, bool)  # start each step from the safeguarded extrapolation (predictor.py)
    petsc: dict = key({}, dict)  # extra PETSc options (the prefix is added)


@dataclass(frozen=True)
class Output:
    vtx: bool = key(True, bool)
    every: int = key(1, int)
    progress: bool = key(True, bool)
    checkpoint_every: int = key(0, int)  # steps between checkpoints (bone_dolfinx.checkpoint); 0 = none


SECTIONS = {"mesh": Mesh, "material": Material, "density": Density, "time": Time, "muscles": Muscles,
            "metrics": Metrics, "solver": Solver, "output": Output}
LISTS = {"fix": Fix, "load": Load, "probe": Probe, "density_bc": DensityBC, "load_case": LoadCase,
         "spring": Spring}


@dataclass(frozen=True)
class Scene:
    mesh: Mesh
    material: Material | None  # None: a density-only scene (no [material], loads or fixes)
    density: Density = field(default_factory=Density)
    time: Time = field(default_factory=Time)
    muscles: Muscles = field(default_factory=Muscles)
    metrics: Metrics = field(default_factory=Metrics)
    solver: Solver = field(default_factory=Solver)
    output: Output = field(default_factory=Output)
    fix: tuple[Fix, ...] = ()
    load: tuple[Load, ...] = ()
    probe: tuple[Probe, ...] = ()
    density_bc: tuple[DensityBC, ...] = ()
    load_case: tuple[LoadCase, ...] = ()
    spring: tuple[Spring, ...] = ()
    name: str = "scene"
    preset: str | None = None  # already applied (scene.presets); kept to say how the scene was made
    source: str | None = None  # the scene file, if any

    @property
    def dim(self) -> int:
        return self.mesh.dim

    @property
    def mechanics(self) -> bool:
        return self.material is not None

    @property
    def nodal(self) -> bool:
        return self.density.nodal

    @property
    def loads(self) -> tuple[Load, ...]:
        """Every boundary load: the scene's [[load]] and, for muscles.phase, the Table 1 forces."""
        if self.muscles.phase is None or isinstance(self.muscles.phase, tuple):  # a list: in Scene.cases
            return self.load
        mus = self.muscles
        forces = muscles.phase_forces(mus.phase, mus.scale, rotation_deg=mus.frame_rotation_deg,
                                      directions=mus.direction)
        return self.load + tuple(Load(on=group, force=tuple(f)) for group, f in forces.items())

    @property
    def bone(self) -> bool:
        """A 3-D bone scene: bone_dolfinx.metrics applies (metrics.json, DXA)."""
        return self.mesh.shape in BONE_SHAPES and self.mechanics

    @property
    def cases(self) -> tuple[Case, ...]:
        """The load cases, () for a single-load scene: the [[load_case]] tables, or one case per phase of a
        muscles.phase list (with the top-level [[load]]); weights normalised to sum 1; top-level [[fix]]
        in every case."""
        mus = self.muscles
        if isinstance(mus.phase, tuple):
            weights = mus.weights or (1.0,) * len(mus.phase)
            raw = [(f"phase{p}", w, self.load + tuple(Load(on=g, force=tuple(f)) for g, f in
                                                    muscles.phase_forces(p, mus.scale).items()), ())
                   for p, w in zip(mus.phase, weights, strict=True)]
        else:
            raw = [(c.name, c.weight, c.load, c.fix) for c in self.load_case]
        total = sum(w for _, w, _, _ in raw)
        return tuple(Case(name, w / total, loads, self.fix + fix) for name, w, loads, fix in raw)

    def to_dict(self) -> dict:
        """The scene as TOML/JSON data that validates back to an equal Scene."""
        out = {"name": self.name}
        for name in ("preset", "source"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        for name in SECTIONS:
            section = getattr(self, name)
            if section is not None:
                out[name] = _plain(section)
        for name in LISTS:
            if name != "load_case" or self.load_case:  # no new key in a single-load scene's scene.json
                out[name] = [_plain(item) for item in getattr(self, name)]
        return out


def _plain(obj):
    """Dataclasses → dicts without their None keys, tuples → lists (what TOML/JSON hold)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if getattr(obj, f.name) is not None}
    if isinstance(obj, (tuple, list)):
        return [_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    return obj
