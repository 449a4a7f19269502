"""Hypothesis strategies for the fuzzed-input tests (tests/test_fuzz_*.py): scene tables, their TOML text,
`--set` strings and surface files; and `Outcomes`, the tally docs/failures.md quotes.

Scenes start from the example scenes (scenes/*.toml) and a few small ones, and are mutated: a key set to a
value of another type, out of range, NaN/Inf, huge, unicode; keys and sections removed or added; sections
replaced by non-tables; long lists. The TOML text of a table is written here (tomllib only reads);
`truncated` cuts it anywhere.
"""

import collections
import copy
import datetime
import json
import math
import re
import tomllib
from pathlib import Path

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from bone_dolfinx.scene.schema import LISTS, SECTIONS

REPO = Path(__file__).resolve().parents[1]
SEEDS = {p.stem: tomllib.loads(p.read_text()) for p in sorted((REPO / "scenes").glob("*.toml"))}
SEEDS["cantilever"] = {
    "name": "cantilever", "mesh": {"shape": "rectangle", "size": [10.0, 2.0], "cells": [4, 2]},
    "material": {"E": 500.0}, "time": {"dt": 5.0, "load_steps": 2},
    "fix": [{"on": "xmin"}], "load": [{"on": "xmax", "force": [0.0, -0.2]}],
    "probe": [{"name": "tip", "point": [10.0, 1.0]}], "output": {"progress": False, "vtx": False}}
SEEDS["box"] = {
    "mesh": {"shape": "box", "size": [1.0, 1.0, 1.0], "cells": [1, 1, 1]}, "density": {"flux": 0.1},
    "time": {"dt": 0.1, "load_steps": 1, "adaptive": True, "error_tol": 1e-3},
    "density_bc": [{"on": "xmin", "value": 1.0}]}

#: section -> its keys, and the top-level keys (from the schema: what a mutation most likely hits).
KEYS = {name: list(cls.__dataclass_fields__) for name, cls in {**SECTIONS, **LISTS}.items()}
TOP = ["name", "preset", "source", *SECTIONS, *LISTS]


def fuzz_settings(n: int, deadline_ms: int | None = None):
    """Derandomized, no example database, n examples; no deadline by default: a deadline is a timing
    assertion, and one example (a 12 MB fuzzed scene file) took 2.3 s of a 2 s deadline in a clean-clone run
    on a 2-core machine. (Derandomized does not make two runs draw the same examples here: a clean clone drew
    ones the checkout had not, e.g. the 100 000-item muscles.phase of tests/test_scene_errors.py.)"""
    return settings(max_examples=n, deadline=deadline_ms, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
                    print_blob=False)


# ------------------------------------------------------------------------------------------------ values
finite = st.floats(allow_nan=False, allow_infinity=False)
text = st.text(max_size=12)
scalars = st.one_of(
    st.booleans(), st.integers(-10, 10), st.integers(), st.sampled_from([0, -1, 2**31, 2**63, 10**400]),
    finite, st.sampled_from([0.0, -0.0, 1e-320, 1e308, -1e308, 0.5, 1.0, 1e300]),
    st.sampled_from([math.nan, math.inf, -math.inf]), text,
    st.sampled_from(["", "xmin", "surface", "interval", "auto", "II", "hat", "m", "none", "\x00", "../x",
                     "é", "🦴", " " * 3]),
    st.dates(), st.datetimes(), st.times())
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.one_of(text, st.sampled_from(sum(KEYS.values(), []))),
                                                 inner, max_size=3)), max_leaves=6)
huge = st.sampled_from([[1.0] * 20_000, list(range(10_000)), ["x"] * 5000, [[1.0]] * 500,
                        [{"on": "xmin"}] * 500, "y" * 50_000])


# --------------------------------------------------------------------------------------------- mutations
def _tables(raw) -> list:
    """(table, path) of every table in the scene, the top level first."""
    out, todo = [], [(raw, "")]
    while todo:
        t, where = todo.pop()
        out.append((t, where))
        for k, v in t.items():
            if isinstance(v, dict):
                todo.append((v, f"{where}{k}."))
            elif isinstance(v, list):
                todo += [(x, f"{where}{k}.{i}.") for i, x in enumerate(v[:3]) if isinstance(x, dict)]
    return out


@st.composite
def mutation(draw, raw: dict) -> None:
    """Change raw in place, one way."""
    tables = _tables(raw)
    table, where = draw(st.sampled_from(tables))
    section = where.split(".")[0]
    known = list(table) + (KEYS.get(section, TOP) if where else TOP)
    key = draw(st.one_of(st.sampled_from(known), text))
    kind = draw(st.sampled_from(["set", "set", "number", "number", "delete", "huge", "unknown",
                                 "not-a-table"]))
    if kind == "set":
        table[key] = draw(values)
    elif kind == "number":  # the same type, another value: in range or not
        numeric = [k for k, v in table.items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
        if numeric:
            k = draw(st.sampled_from(numeric))
            table[k] = draw(st.integers(-3, 100) if isinstance(table[k], int) else
                            st.one_of(st.floats(-1e3, 1e3), st.floats(1e-12, 1e12),
                                      st.sampled_from([0.0, 0.5])))
    elif kind == "delete" and table:
        del table[draw(st.sampled_from(list(table)))]
    elif kind == "huge":
        table[key] = copy.deepcopy(draw(huge))  # the samples are shared: never mutate them
    elif kind == "unknown":
        table[draw(text.filter(lambda k: k not in table))] = draw(scalars)
    elif kind == "not-a-table" and section in raw:
        raw[section] = draw(scalars)


@st.composite
def scenes(draw, max_mutations: int = 4) -> dict:
    """A raw scene table: an example scene with up to max_mutations changes (none: the scene as it is)."""
    raw = copy.deepcopy(SEEDS[draw(st.sampled_from(sorted(SEEDS)))])
    for _ in range(draw(st.sampled_from([0, 0, 1, 1, 2, max_mutations]))):
        draw(mutation(raw))
    return raw


# -------------------------------------------------------------------------------------------- TOML text
def toml_key(k) -> str:
    return k if isinstance(k, str) and re.fullmatch(r"[A-Za-z0-9_-]+", k) else _string(str(k))


def _string(s: str) -> str:
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def toml_value(v) -> str | None:
    """v as a TOML value; None for what TOML cannot hold (None), left out."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if not isinstance(v, float) or math.isfinite(v) else \
            {"nan": "nan", "inf": "inf", "-inf": "-inf"}[repr(v)]
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (datetime.date, datetime.time)):
        return v.isoformat()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(x for x in map(toml_value, v) if x is not None) + "]"
    if isinstance(v, dict):
        items = ((toml_key(k), toml_value(x)) for k, x in v.items())
        return "{" + ", ".join(f"{k} = {x}" for k, x in items if x is not None) + "}"
    return None


def toml_text(raw: dict) -> str:
    """A scene table as a TOML document: plain keys, then [tables], then [[arrays of tables]]."""
    lines, later = [], []
    for k, v in raw.items():
        if isinstance(v, dict):
            later.append(f"[{toml_key(k)}]")
            later += [f"{toml_key(kk)} = {x}" for kk, vv in v.items() if (x := toml_value(vv)) is not None]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                later.append(f"[[{toml_key(k)}]]")
                later += [f"{toml_key(kk)} = {x}" for kk, vv in item.items()
                          if (x := toml_value(vv)) is not None]
        elif (x := toml_value(v)) is not None:
            lines.append(f"{toml_key(k)} = {x}")
    return "\n".join(lines + later) + "\n"


@st.composite
def scene_texts(draw) -> bytes:
    """The bytes of a scene file: a (mutated) scene as TOML, possibly truncated or garbled."""
    data = toml_text(draw(scenes())).encode()
    kind = draw(st.sampled_from(["whole", "whole", "whole", "truncated", "garbled", "junk"]))
    if kind == "truncated":
        data = data[: draw(st.integers(0, len(data)))]
    elif kind == "garbled":
        i = draw(st.integers(0, len(data)))
        data = data[:i] + draw(st.binary(min_size=1, max_size=8)) + data[i:]
    elif kind == "junk":
        data = draw(st.binary(max_size=200))
    return data


# ----------------------------------------------------------------------------------------------- --set
paths = st.one_of(
    st.sampled_from([f"{s}.{k}" for s in SECTIONS for k in KEYS[s]]),
    st.sampled_from(["load.0.force", "load.0.traction", "fix.0.on", "probe.0.point", "load.9.force",
                     "load.x", "load.-1.force", "load.0", "load", "mesh", "name", "preset", "name.x",
                     "mesh.size.0", "load.0.force.0", "solver.petsc.ksp_type", "", ".", "a.b.c.d", "mesh.",
                     "material..E", "ᵐᵉˢʰ.size"]),
    text)
set_values = st.one_of(st.sampled_from(["1", "-1", "0", "2.5", "nan", "inf", "true", "[1.0, 2.0]", "[]",
                                        "{a = 1}", '"x"', "", "=", "[1,", "\"", "1e999", "9" * 30, "é"]),
                       text, values.map(lambda v: toml_value(v) or ""))


@st.composite
def set_strings(draw) -> list[str]:
    """A list of --set arguments, mostly path=value."""
    def one():
        if draw(st.integers(0, 9)) == 0:
            return draw(text)  # no '=' perhaps
        return f"{draw(paths)}={draw(set_values)}"

    return [one() for _ in range(draw(st.integers(1, 3)))]


# ---------------------------------------------------------------------------------------- surface files
TETRA = ([(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)], [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)])
CUBE_PTS = [(x, y, z) for z in (0, 1) for y in (0, 1) for x in (0, 1)]
CUBE = (CUBE_PTS, [(0, 2, 1), (1, 2, 3), (4, 5, 6), (5, 7, 6), (0, 1, 4), (1, 5, 4), (2, 6, 3), (3, 6, 7),
                   (0, 4, 2), (2, 4, 6), (1, 3, 5), (3, 7, 5)])


def _union(a, b):
    """Two surfaces as one triangle list (the second's vertex numbers after the first's)."""
    (pa, ta), (pb, tb) = a, b
    return pa + pb, ta + [tuple(i + len(pa) for i in t) for t in tb]


SHAPES = {
    "tetrahedron": TETRA, "cube": CUBE,
    "open": (TETRA[0], TETRA[1][:3]),  # a triangle missing: 3 edges with one triangle
    "duplicate-triangle": (TETRA[0], TETRA[1] + TETRA[1][:1]),  # an edge of three triangles
    # two cubes through each other: every edge shared by two triangles, but the surface intersects itself
    "self-intersecting": _union(CUBE, ([(x + 0.5, y + 0.5, z + 0.5) for x, y, z in CUBE_PTS], CUBE[1])),
    # two tetrahedra sharing one edge: that edge has four triangles (non-manifold)
    "edge-shared": _union(TETRA, ([(1 - x, -y, z) for x, y, z in TETRA[0]], TETRA[1])),
    # two tetrahedra touching at one vertex: every edge has two triangles, the vertex is non-manifold
    "vertex-shared": _union(TETRA, ([(-x, -y, -z) for x, y, z in TETRA[0]], TETRA[1])),
    "two-solids": _union(TETRA, ([(x + 5, y, z) for x, y, z in TETRA[0]], TETRA[1])),
    "flipped-triangle": (TETRA[0], TETRA[1][:3] + [TETRA[1][3][::-1]]),
    "flat": ([(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)], [(0, 1, 2), (1, 3, 2), (0, 2, 1), (1, 2, 3)]),
    "one-point": ([(0, 0, 0)] * 4, TETRA[1]),
    "bad-index": (TETRA[0], TETRA[1][:3] + [(1, 2, 99)]),
}
coordinates = st.one_of(st.just(None), st.sampled_from([math.nan, math.inf, 1e300, 1e-300, -0.0]))


def stl_ascii(pts, tris) -> bytes:
    out = ["solid s"]
    for t in tris:
        out += ["facet normal 0 0 0", "outer loop",
                *(f"vertex {' '.join(map(repr, map(float, pts[i % len(pts)])))}" for i in t),
                "endloop", "endfacet"]
    return ("\n".join(out + ["endsolid s"]) + "\n").encode()


def stl_binary(pts, tris) -> bytes:
    import struct

    def f32(c):  # what a float32 holds of c
        return c if not math.isfinite(c) or abs(c) < 3e38 else math.copysign(math.inf, c)

    body = b"".join(struct.pack("<12fH", 0, 0, 0, *(f32(c) for i in t for c in pts[i % len(pts)]), 0)
                    for t in tris)
    return b"\0" * 80 + struct.pack("<I", len(tris)) + body


def obj(pts, tris) -> bytes:
    return ("".join(f"v {' '.join(map(repr, map(float, p)))}\n" for p in pts) +
            "".join(f"f {' '.join(str(i + 1) for i in t)}\n" for t in tris)).encode()


def ply(pts, tris) -> bytes:
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {len(tris)}\n"
            "property list uchar int vertex_indices\nend_header\n")
    return (head + "".join(" ".join(map(repr, map(float, p))) + "\n" for p in pts) +
            "".join(f"3 {' '.join(map(str, t))}\n" for t in tris)).encode()


def vtp(pts, tris) -> bytes:
    xyz = " ".join(repr(float(c)) for p in pts for c in p)
    conn = " ".join(str(i) for t in tris for i in t)
    offs = " ".join(str(3 * (k + 1)) for k in range(len(tris)))
    return ('<?xml version="1.0"?>\n<VTKFile type="PolyData" version="0.1"><PolyData>'
            f'<Piece NumberOfPoints="{len(pts)}" NumberOfPolys="{len(tris)}"><Points>'
            f'<DataArray type="Float64" NumberOfComponents="3" format="ascii">{xyz}</DataArray>'
            '</Points><Polys>'
            f'<DataArray type="Int64" Name="connectivity" format="ascii">{conn}</DataArray>'
            f'<DataArray type="Int64" Name="offsets" format="ascii">{offs}</DataArray></Polys></Piece>'
            "</PolyData></VTKFile>\n").encode()


WRITERS = {".stl": stl_ascii, ".obj": obj, ".ply": ply, ".vtp": vtp}


@st.composite
def surface_files(draw) -> tuple[str, bytes, str]:
    """(extension, file bytes, what it is): a surface of SHAPES in some format, perhaps with a bad coordinate,
    truncated, garbled, empty or junk."""
    ext = draw(st.sampled_from([".stl", ".stl", ".obj", ".ply", ".vtp"]))
    shape = draw(st.sampled_from(sorted(SHAPES)))
    pts, tris = SHAPES[shape]
    bad = draw(coordinates)
    if bad is not None:
        pts = [(bad, *pts[0][1:])] + list(pts[1:])
        shape += f"+{bad!r}"
    write = stl_binary if ext == ".stl" and draw(st.booleans()) else WRITERS[ext]
    data = write(pts, tris)
    kind = draw(st.sampled_from(["whole", "whole", "whole", "truncated", "garbled", "empty", "junk"]))
    if kind == "truncated":
        data = data[: draw(st.integers(0, len(data) - 1))]
    elif kind == "garbled":
        i = draw(st.integers(0, len(data)))
        data = data[:i] + draw(st.binary(min_size=1, max_size=16)) + data[i + 1:]
    elif kind == "empty":
        data = b""
    elif kind == "junk":
        data = draw(st.binary(max_size=300))
    return ext, data, f"{shape} {write.__name__} {kind}"


class Outcomes:
    """A tally of what the fuzzed inputs did: 'valid', or the error's class and its first words."""

    def __init__(self, name: str):
        self.name, self.counts = name, collections.Counter()

    def valid(self) -> None:
        self.counts["valid"] += 1

    def error(self, e: Exception) -> None:
        self.counts[f"{type(e).__name__}"] += 1

    def report(self) -> str:
        total = sum(self.counts.values())
        parts = ", ".join(f"{k} {v}" for k, v in self.counts.most_common())
        return f"{self.name}: {total} tried: {parts}"


def print_tallies(tally: dict) -> None:
    """Print each tally that counted something (the module fixtures of the fuzz tests call it at the end)."""
    for t in tally.values():
        if t.counts:
            print("\n" + t.report(), end="")
