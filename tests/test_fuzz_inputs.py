"""Fuzzed mesh files and restart directories (issue 17, item 4), in-process, plus a few through the CLI.

Surface files (tests/fuzz.py: closed, open, non-manifold, self-intersecting, two solids, NaN/Inf or huge
coordinates, as STL ascii/binary, OBJ, PLY, VTP; truncated, garbled, empty, junk) must be read — and, when
closed, tetrahedralised — or refused with one GeometryError line. Restart directories (a real checkpoint,
then: checkpoint.json truncated, junk, a key changed or removed, a step record damaged; a file of the .bp
truncated, garbled, emptied or removed; scene.json damaged; the checkpoint of another mesh with the same
dofs; one written on 2 ranks) must restore or give one CheckpointError/InputError line. Counts:
docs/failures.md ("Fuzzed input").
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import fuzz
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bone_dolfinx.errors import GeometryError, InputError

TALLY = {name: fuzz.Outcomes(name) for name in ("surface files", "tetrahedralised", "restart directories")}
MPIRUN = shutil.which("mpirun")


@pytest.fixture(scope="module", autouse=True)
def report():
    yield
    fuzz.print_tallies(TALLY)


def one_line(e: Exception) -> str:
    msg = str(e)
    assert msg and "\n" not in msg and len(msg) <= 500, repr(msg)
    return msg


# ------------------------------------------------------------------------------------------- surfaces
MESHED = ("tetrahedron", "cube", "self-intersecting", "two-solids", "vertex-shared", "flipped-triangle")


@fuzz.fuzz_settings(150)
@given(f=fuzz.surface_files(), units=st.sampled_from(["m", "mm"]))
def test_fuzzed_surface_files_are_read_or_refused_in_one_line(f, units, tmp_path_factory):
    from mpi4py import MPI

    from bone_dolfinx.geometry.surface import mesh_closed_surface, read_surface

    ext, data, what = f
    path = tmp_path_factory.mktemp("surface", numbered=True) / f"s{ext}"
    path.write_bytes(data)
    try:
        read_surface(path, units)
    except GeometryError as e:
        TALLY["surface files"].error(e)
        one_line(e)
        return
    TALLY["surface files"].valid()
    if what.split()[0] in MESHED:  # a closed surface: gmsh fills it, or says why not
        try:
            mesh_closed_surface(MPI.COMM_SELF, path, units=units)
            TALLY["tetrahedralised"].valid()
        except GeometryError as e:
            TALLY["tetrahedralised"].error(e)
            one_line(e)


SURFACE_REGRESSIONS = [  # id, file name, bytes, text of the one line
    ("ply-without-end-header", "s.ply", fuzz.ply(*fuzz.TETRA)[:60], "without an end_header"),  # hung
    ("ply-unreadable", "s.ply", b"ply\nfoo\nend_header\n", "could not be read (SystemExit)"),  # sys.exit(1)
    ("obj-index-beyond-points", "s.obj", fuzz.obj(fuzz.TETRA[0], fuzz.TETRA[1][:3] + [(1, 2, 99)]),
     "refers to point 99"),  # IndexError
    ("stl-nan", "s.stl", fuzz.stl_ascii([(float("nan"), 0, 0)] + fuzz.TETRA[0][1:], fuzz.TETRA[1]),
     "not finite"),
    ("obj-no-points", "s.obj", b"f 1 2 3\n", "no points found"),
]


@pytest.mark.parametrize("name, file, data, needle", SURFACE_REGRESSIONS,
                         ids=[r[0] for r in SURFACE_REGRESSIONS])
def test_what_fuzzing_found_in_surfaces(name, file, data, needle, tmp_path):
    from bone_dolfinx.geometry.surface import read_surface

    (tmp_path / file).write_bytes(data)
    with pytest.raises(GeometryError) as e:
        read_surface(tmp_path / file, "mm")
    assert needle in one_line(e.value)


def test_self_intersecting_and_non_manifold_surfaces_are_refused(tmp_path):
    from mpi4py import MPI

    from bone_dolfinx.geometry.surface import mesh_closed_surface, read_surface

    for shape, needle in [("self-intersecting", "gmsh could not"), ("edge-shared", "not closed"),
                          ("duplicate-triangle", "not closed"), ("open", "not closed")]:
        path = tmp_path / f"{shape}.stl"
        path.write_bytes(fuzz.stl_ascii(*fuzz.SHAPES[shape]))
        with pytest.raises(GeometryError) as e:
            read_surface(path, "mm")
            mesh_closed_surface(MPI.COMM_SELF, path, units="mm")
        assert needle in one_line(e.value), (shape, str(e.value))


# -------------------------------------------------------------------------------- restart directories
SCENE = """name = "cantilever"
[mesh]
shape = "rectangle"
size = [{lx}, {ly}]
cells = [{nx}, {ny}]
[material]
E = 500.0
[time]
dt = 5.0
load_steps = 2
hold_steps = 2
[[fix]]
on = "xmin"
[[load]]
on = "xmax"
force = [0.0, -0.2]
[output]
checkpoint_every = 2
progress = false
vtx = false
"""


def cli(*args, ranks=1, cwd=None):
    cmd = [sys.executable, "-m", "bone_dolfinx", "run", *map(str, args)]
    cmd = [MPIRUN, "-n", str(ranks), *cmd] if ranks > 1 else cmd
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=cwd)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Finished runs with a checkpoint at step 4: the base, the same on 2 ranks, and a run on another mesh
    with the same number of dofs, cells and volume (10 × 2 in 20 × 4 cells, against 2 × 10 in 4 × 20)."""
    d = tmp_path_factory.mktemp("runs")
    (d / "base.toml").write_text(SCENE.format(lx=10.0, ly=2.0, nx=20, ny=4))
    (d / "other.toml").write_text(SCENE.format(lx=2.0, ly=10.0, nx=4, ny=20))
    jobs = [("base", "base.toml", 1), ("other", "other.toml", 1)] + (
        [("two", "base.toml", 2)] if MPIRUN else [])
    for out, scene, ranks in jobs:
        proc = cli(d / scene, "--out", d / out, ranks=ranks)
        assert proc.returncode == 0, proc.stderr
    return d


@pytest.fixture(scope="module")
def simulation(runs):
    from mpi4py import MPI

    from bone_dolfinx import checkpoint
    from bone_dolfinx.stepping import Simulation

    sim = Simulation(checkpoint.load_scene(runs / "base"), None, MPI.COMM_SELF)
    yield sim
    sim.solver.destroy()


@st.composite
def damage(draw, runs: Path, work: Path):
    """A copy of the base run in work/run, damaged one way; returns what was done."""
    kind = draw(st.sampled_from(["pointer-key", "pointer-key", "pointer-delete", "pointer-bytes", "record",
                                 "bp-file", "bp-file", "bp-missing", "scene", "other-mesh", "two-ranks",
                                 "none"]))
    src = runs / ("two" if kind == "two-ranks" and (runs / "two").is_dir() else "base")
    run = work / "run"
    shutil.rmtree(run, ignore_errors=True)
    shutil.copytree(src, run)
    pointer, bp = run / "checkpoint.json", run / "checkpoint-000004.bp"
    meta = json.loads(pointer.read_text())
    if kind == "pointer-key":
        meta[draw(st.sampled_from(sorted(meta) + ["extra"]))] = draw(fuzz.values)
    elif kind == "pointer-delete":
        del meta[draw(st.sampled_from(sorted(meta)))]
    elif kind == "record":
        rec = meta["records"][draw(st.integers(0, len(meta["records"]) - 1))]
        key = draw(st.sampled_from(sorted(rec)))
        if draw(st.booleans()):
            del rec[key]
        else:
            rec[key] = draw(fuzz.values)
    if kind in ("pointer-key", "pointer-delete", "record"):
        pointer.write_text(json.dumps(meta, default=str))
    elif kind == "pointer-bytes":
        data = pointer.read_bytes()
        pointer.write_bytes(draw(st.one_of(st.just(data[: draw(st.integers(0, len(data) - 1))]),
                                           st.binary(max_size=64), st.sampled_from([b"[]", b"null", b"{}"]))))
    elif kind == "bp-file":
        f = bp / draw(st.sampled_from(sorted(os.listdir(bp))))
        data, how = f.read_bytes(), draw(st.sampled_from(["truncate", "garble", "empty", "delete"]))
        if how == "delete":
            f.unlink()
        else:
            i, n = draw(st.integers(0, max(0, len(data) - 1))), draw(st.integers(1, 64))
            flipped = bytes(b ^ 0xFF for b in data[i:i + n])  # never the same bytes
            f.write_bytes(b"" if how == "empty" else data[:i] if how == "truncate" else
                          data[:i] + flipped + data[i + n:])
        kind += f"-{how}"
    elif kind == "bp-missing":
        shutil.rmtree(bp)
    elif kind == "scene":
        data = (run / "scene.json").read_bytes()
        (run / "scene.json").write_bytes(draw(st.one_of(
            st.just(data[: draw(st.integers(0, len(data) - 1))]), st.binary(max_size=64), st.just(b"[]"),
            fuzz.scenes().map(lambda raw: json.dumps(raw, default=str).encode()))))
    elif kind == "other-mesh":  # its checkpoint, with its checkpoint.json or under the base run's
        shutil.rmtree(bp)
        shutil.copytree(runs / "other" / bp.name, bp)
        if draw(st.booleans()):
            shutil.copy(runs / "other" / "checkpoint.json", pointer)
    return kind, run


@fuzz.fuzz_settings(60)
@given(data=st.data())
def test_fuzzed_restart_directories_restore_or_give_one_line(data, runs, simulation, tmp_path_factory):
    from bone_dolfinx import checkpoint

    kind, run = data.draw(damage(runs, tmp_path_factory.mktemp("restart", numbered=True)))
    tally = TALLY["restart directories"]
    try:
        scene = checkpoint.load_scene(run)
        if scene != simulation.scene:  # another valid scene: its checkpoint does not fit (not built here)
            tally.counts[f"{kind}: another valid scene"] += 1
            return
        step = checkpoint.restore(simulation, run)
    except InputError as e:
        tally.counts[f"{kind}: {type(e).__name__}"] += 1
        one_line(e)
        return
    tally.counts[f"{kind}: restored"] += 1
    assert step == 4
    assert kind not in ("other-mesh", "bp-missing") and not kind.startswith("bp-file-")


def test_a_damaged_restart_exits_2_in_one_line_and_changes_nothing(runs, tmp_path):
    """Through the CLI: a garbled data.0 (adios4dolfinx hung on it), a truncated checkpoint.json, the
    checkpoint of another mesh."""
    cases = {"data.0": lambda r: (r / "checkpoint-000004.bp" / "data.0").write_bytes(b"\xff" * 4096),
             "checkpoint.json": lambda r: (r / "checkpoint.json").write_bytes(b'{"format": 1, "step'),
             "another mesh": lambda r: shutil.copy(runs / "other" / "checkpoint.json", r / "checkpoint.json")}
    for name, spoil in cases.items():
        run = tmp_path / name.replace(" ", "-")
        shutil.copytree(runs / "base", run)
        spoil(run)
        before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
        proc = cli("--restart", run)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert len(proc.stderr.splitlines()) == 1 and proc.stderr.startswith("bone-dolfinx: error: '"), name
        assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before, name


@pytest.mark.slow  # (the in-process fuzzing restores the 2-rank checkpoint on 1 rank in every run)
@pytest.mark.skipif(MPIRUN is None, reason="mpirun not found")
def test_a_checkpoint_of_another_rank_count_restarts(runs, tmp_path):
    """Not an error: a 2-rank checkpoint continues on 1 rank, and a 1-rank one on 2 ranks."""
    for src, ranks in (("two", 1), ("base", 2)):
        run = tmp_path / src
        shutil.copytree(runs / src, run)
        assert json.loads((run / "checkpoint.json").read_text())["ranks"] == (2 if src == "two" else 1)
        proc = cli("--restart", run, ranks=ranks)
        assert proc.returncode == 0, proc.stderr
        assert "restarting from the checkpoint of step 4" in proc.stderr
        assert json.loads((run / "summary.json").read_text())["status"] == "completed"
