"""Bad input through the CLI (issue 7): `python -m bone_dolfinx run SCENE --out DIR`.

Every case must exit with status 2, print exactly one line on stderr that names the key (or file) and what
was expected, print no traceback, and write nothing: DIR is not created (nor results/ in the cwd). The cases
of CASES run in one subprocess (tests/cli_batch.py: the CLI's main per case, in its own directory, stdout
and stderr captured at the file descriptors); the others as a subprocess each.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bone_dolfinx.errors import SceneError
from bone_dolfinx.scene import load_scene

BAR = """name = "bar"
[mesh]
shape = "interval"
size = [10.0]
cells = [4]
[material]
E = 500.0
nu = 0.3
[density]
initial = 1.0
[time]
dt = 1.0
load_steps = 2
[[fix]]
on = "xmin"
[[load]]
on = "xmax"
traction = [0.5]
[[probe]]
name = "tip"
point = [10.0]
"""

# An open surface: one square of two triangles (4 edges with a single triangle).
OPEN_STL = """solid open
facet normal 0 0 1
outer loop
vertex 0 0 0
vertex 1 0 0
vertex 1 1 0
endloop
endfacet
facet normal 0 0 1
outer loop
vertex 0 0 0
vertex 1 1 0
vertex 0 1 0
endloop
endfacet
endsolid open
"""


def edit(old, new, text=BAR):
    assert old in text, old
    return text.replace(old, new, 1)


def surface(name):
    return (f'name = "s"\n[mesh]\nshape = "surface"\nfile = "{name}"\nregions = "none"\n'
            "[material]\nE = 500.0\n")


LOAD = '[[load]]\non = "xmax"\ntraction = [0.5]\n'


def case(body='on = "xmax"\ntraction = [0.5]', head='name = "walk"\nweight = 6000'):
    """BAR with its [[load]] as one [[load_case]]."""
    return edit(LOAD, f"[[load_case]]\n{head}\n[[load_case.load]]\n{body}\n")


# (id, scene text, extra CLI args, substrings the one line must contain)
CASES = [
    ("unknown-key", edit("initial = 1.0", "initial = 1.0\nstimuls = 0.01"), [],
     ["'density.stimuls'", "did you mean 'stimulus'"]),
    ("unknown-section", edit("[material]", "[materail]"), [], ["'materail'", "did you mean 'material'"]),
    ("wrong-type-number", edit("E = 500.0", 'E = "stiff"'), [], ["'material.E'", "expected a number"]),
    ("wrong-type-bool", BAR + "[output]\nvtx = 1\n", [], ["'output.vtx'", "expected true or false"]),
    ("wrong-type-list", edit("cells = [4]", "cells = 4"), [], ["'mesh.cells'", "expected a list"]),
    ("missing-boundary-name", edit('[[fix]]\non = "xmin"', "[[fix]]\ncomponents = [\"x\"]"), [],
     ["'fix[0].on'", "missing key"]),
    ("unknown-boundary", edit('on = "xmax"', 'on = "xmx"'), [],
     ["'load[0].on'", "unknown boundary", "did you mean 'xmax'"]),
    ("E-zero", edit("E = 500.0", "E = 0.0"), [], ["'material.E'", "positive"]),
    ("E-negative", edit("E = 500.0", "E = -5.0"), [], ["'material.E'", "positive"]),
    ("nu-half", edit("nu = 0.3", "nu = 0.5"), [], ["'material.nu'", "(-1, 0.5)"]),
    ("nu-above", edit("nu = 0.3", "nu = 0.7"), [], ["'material.nu'", "(-1, 0.5)"]),
    ("rho-zero", edit("initial = 1.0", "initial = 0.0"), [], ["'density.initial'", "positive"]),
    ("rho-min-zero", edit("initial = 1.0", "initial = 1.0\nmin = 0.0"), [], ["'density.min'", "positive"]),
    ("rho-beyond-max", edit("initial = 1.0", "initial = 20.0"), [], ["'density.initial'", "within"]),
    ("dt-zero", edit("dt = 1.0", "dt = 0.0"), [], ["'time.dt'", "positive"]),
    ("dt-negative", edit("dt = 1.0", "dt = -1.0"), [], ["'time.dt'", "positive"]),
    ("dt-inf", edit("dt = 1.0", "dt = inf"), [], ["'time.dt'", "finite"]),
    ("checkpoint-negative", BAR + "[output]\ncheckpoint_every = -1\n", [], ["'output.checkpoint_every'"]),
    ("m-equals-n", edit("initial = 1.0", "initial = 1.0\nn = 2.0\nm = 2.0"), [],
     ["density.m", "allow_unstable"]),
    ("nodal-bounds-quadrature", edit("initial = 1.0", 'initial = 1.0\nnodal_bounds = "clip"'), [],
     ["'density.nodal_bounds'", "density.flux > 0"]),
    ("nodal-bounds-choice", edit("initial = 1.0", 'initial = 1.0\nnodal_bounds = "box"'), [],
     ["'density.nodal_bounds'", "clip, vi"]),
    ("law-choice", edit("initial = 1.0", 'initial = 1.0\nlaw = "huiskes-ish"'), [],
     ["'density.law'", "kuhl, relative"]),
    ("relative-n-zero", edit("initial = 1.0", 'initial = 1.0\nlaw = "relative"\nn = 0.0'), [],
     ["density.n", "relative", "allow_unstable"]),
    ("relative-stimulus-zero", edit("initial = 1.0", 'initial = 1.0\nlaw = "relative"\nstimulus = 0.0'), [],
     ["'density.stimulus'", "positive"]),
    ("cortical-thickness",
     edit("initial = 1.0", "initial = 1.0\ncortical = {thickness = -1.0, initial = 1.5}"),
     [], ["'density.cortical.thickness'", "positive"]),
    ("cortical-initial", edit("initial = 1.0", "initial = 1.0\ncortical = {thickness = 1.0, initial = 50.0}"),
     [], ["'density.cortical.initial'", "within"]),
    ("cortical-missing", edit("initial = 1.0", "initial = 1.0\ncortical = {thickness = 1.0}"), [],
     ["'density.cortical.initial'", "missing"]),
    ("cortical-region",
     edit("initial = 1.0", 'initial = 1.0\ncortical = {thickness = 1.0, initial = 1.5, on = "xmx"}'),
     [], ["'density.cortical.on'", "did you mean 'xmax'"]),
    ("spring-stiffness", BAR + '[[spring]]\non = "xmax"\nstiffness = -1.0\n', [],
     ["'spring[0].stiffness'", "positive"]),
    ("spring-region", BAR + '[[spring]]\non = "xmx"\nstiffness = 1.0\n', [],
     ["'spring[0].on'", "did you mean 'xmax'"]),
    ("spring-components", BAR + '[[spring]]\non = "xmax"\nstiffness = 1.0\ncomponents = ["y"]\n', [],
     ["'spring[0].components'", "a list of x"]),
    ("spring-missing-stiffness", BAR + '[[spring]]\non = "xmax"\n', [], ["'spring[0].stiffness'", "missing"]),
    ("image-missing", edit("initial = 1.0", 'initial = {image = "missing.npz", calibration = [0.0, 1.0]}'),
     [], ["'density.initial.image'", "missing.npz", "file not found"]),
    ("image-extension", edit("initial = 1.0", 'initial = {image = "ct.dcm", calibration = [0.0, 1.0]}'), [],
     ["'density.initial.image'", ".npz", ".nii"]),
    ("image-calibration", edit("initial = 1.0", 'initial = {image = "a.npz", calibration = [1.0]}'), [],
     ["'density.initial.calibration'", "2 numbers"]),
    ("image-unreadable",
     edit("initial = 1.0", 'initial = {image = "garbage.stl.npz", calibration = [0.0, 1.0]}'),
     [], ["'density.initial.image'", "could not be read"]),
    ("probe-outside", edit("point = [10.0]", "point = [20.0]"), [], ["'probe[0].point'", "outside the mesh"]),
    ("set-typo", BAR, ["--set", "time.dtt=2"], ["'time.dtt'", "did you mean 'dt'"]),
    ("set-type", BAR, ["--set", "time.load_steps=2.5"], ["'time.load_steps'", "expected an integer"]),
    ("preset-unknown", edit('name = "bar"', 'name = "bar"\npreset = "fastest"'), [],
     ["'preset'", "fast, balanced, accurate"]),
    ("error-tol-fixed-steps", BAR, ["--set", "time.error_tol=1e-3"], ["'time.error_tol'", "time.adaptive"]),
    ("mesh-file-missing", surface("missing.stl"), [], ["missing.stl", "file not found"]),
    ("mesh-file-unreadable", surface("garbage.stl"), [], ["garbage.stl", "could not be read"]),
    ("mesh-file-not-closed", surface("open.stl"), [], ["open.stl", "not closed"]),
    ("mesh-file-extension", surface("mesh.xyz"), [], ["mesh.xyz", "unsupported extension"]),
    ("not-toml", "name = \n[mesh", [], ["scene.toml", "not valid TOML"]),
    ("case-weight-zero", case(head='name = "walk"\nweight = 0'), [], ["'load_case[0].weight'", "positive"]),
    ("case-no-name", case(head="weight = 1"), [], ["'load_case[0].name'", "missing key"]),
    ("case-load-typo", case(body='on = "xmax"\ntracton = [0.5]'), [],
     ["'load_case[0].load[0].tracton'", "did you mean 'traction'"]),
    ("case-unknown-boundary", case(body='on = "xmx"\ntraction = [0.5]'), [],
     ["'load_case[0].load[0].on'", "unknown boundary", "did you mean 'xmax'"]),
    ("case-and-top-load", case() + LOAD, [], ["'load'", "[[load_case.load]]"]),
    ("case-exponent-below-1", case(), ["--set", "density.case_exponent=0.5"],
     ["'density.case_exponent'", ">= 1"]),
    ("plane-stress-1d", edit("nu = 0.3", 'nu = 0.3\nplane = "stress"'), [], ["'material.plane'", "2-D"]),
    ("plane-typo", edit("nu = 0.3", 'nu = 0.3\nplane = "stres"'), [], ["'material.plane'", "strain, stress"]),
    ("thickness-zero", edit("nu = 0.3", "nu = 0.3\nthickness = 0.0"), [],
     ["'material.thickness'", "positive"]),
    ("reference-case-unknown", case(), ["--set", "density.reference_case=run"],
     ["'density.reference_case'", "walk"]),
    ("stimulus-table-key", case(), ["--set", "density.stimulus={case = 'walk'}"],
     ["'density.stimulus'", "{reference_case"]),
    ("weights-without-phases", BAR + "[muscles]\nweights = [1.0]\n", [],
     ["'muscles.weights'", "list of phases"]),
    ("torque-unknown-value", BAR + "[muscles]\ntorque = \"none\"\n", [],
     ["'muscles.torque' = 'none'", "true, false, only"]),
    # issue 16: expression tractions, point constraints, the Huiskes law, the explicit coupling
    ("traction-code", edit("traction = [0.5]", "traction = [\"__import__('os').system('ls')\"]"), [],
     ["'load[0].traction[0]'", "unknown function '__import__("]),
    ("traction-name", edit("traction = [0.5]", 'traction = ["10*(1 - y)"]'), [],
     ["'load[0].traction[0]'", "unknown name 'y'", "x, t"]),
    ("traction-syntax", edit("traction = [0.5]", 'traction = ["10*(1 - x"]'), [],
     ["'load[0].traction[0]'", "syntax error"]),
    ("traction-attribute", edit("traction = [0.5]", 'traction = ["x.real"]'), [],
     ["'load[0].traction[0]'", "'x.real' is not allowed"]),
    ("traction-length", edit("traction = [0.5]", 'traction = ["x", 0]'), [],
     ["'load[0].traction'", "expected 1 components"]),
    ("fix-point-off-node", edit('[[fix]]\non = "xmin"', "[[fix]]\npoint = [0.3]"), [],
     ["'fix[0].point'", "no mesh node"]),
    ("fix-point-and-on", edit('[[fix]]\non = "xmin"', '[[fix]]\non = "xmin"\npoint = [0.0]'), [],
     ["'fix[0]'", "exactly one of 'on'"]),
    ("law-unknown", edit("initial = 1.0", 'initial = 1.0\nlaw = "weinans"'), [],
     ["'density.law'", "kuhl, relative, huiskes"]),
    ("lazy-zone-kuhl", edit("initial = 1.0", "initial = 1.0\nlazy_zone = 0.1"), [],
     ["'density.lazy_zone'", "huiskes"]),
    ("lazy-zone-range", edit("initial = 1.0", 'initial = 1.0\nlaw = "huiskes"\nlazy_zone = 1.0'), [],
     ["'density.lazy_zone'", "[0, 1)"]),
    ("huiskes-unstable", edit("initial = 1.0", 'initial = 1.0\nlaw = "huiskes"'), [],
     ['density.law = "huiskes"', "allow_unstable"]),
    ("explicit-nodal", edit("initial = 1.0", "initial = 1.0\nflux = 1.0"),
     ["--set", "solver.coupling=explicit"],
     ["'solver.coupling'", "density.flux"]),
]


def run_cli(args, cwd, timeout=120):
    env = dict(os.environ)
    env.pop("OMPI_COMM_WORLD_SIZE", None)
    return subprocess.run([sys.executable, "-m", "bone_dolfinx", "run", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def _case_dir(root, i):
    d = root / f"case{i}"
    d.mkdir()
    (d / "garbage.stl").write_bytes(b"\x00\x01 this is not a mesh \xff" * 3)
    (d / "garbage.stl.npz").write_bytes(b"\x00\x01 this is not an image \xff" * 3)
    (d / "open.stl").write_text(OPEN_STL)
    (d / "mesh.xyz").write_text("0 0 0\n")
    return d


@pytest.fixture(scope="module")
def refusals(tmp_path_factory):
    """{case id: (its directory's listing before, the run's result, its output directory)}, all CASES in one
    subprocess."""
    root = tmp_path_factory.mktemp("refusals")
    jobs, dirs = [], []
    for i, (_, text, extra, _) in enumerate(CASES):
        d = _case_dir(root, i)
        (d / "scene.toml").write_text(text)
        dirs.append((d, set(os.listdir(d))))
        jobs.append({"cwd": str(d), "argv": ["run", "scene.toml", "--out", str(d / "out"), *extra]})
    (root / "jobs.json").write_text(json.dumps(jobs))
    env = dict(os.environ)
    env.pop("OMPI_COMM_WORLD_SIZE", None)
    batch = os.path.join(os.path.dirname(__file__), "cli_batch.py")
    proc = subprocess.run([sys.executable, batch, str(root / "jobs.json"), str(root / "results.json")],
                          env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    results = json.loads((root / "results.json").read_text())
    return {c[0]: (d, before, r) for c, (d, before), r in zip(CASES, dirs, results, strict=True)}


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(case, refusals):
    d, before, proc = refusals[case[0]]
    needles = case[3]
    lines = proc["stderr"].strip().splitlines()
    assert proc["returncode"] == 2, proc["stderr"]
    assert "Traceback" not in proc["stderr"] and "Traceback" not in proc["stdout"]
    assert len(lines) == 1, proc["stderr"]
    assert lines[0].startswith("bone-dolfinx: error: ")
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert not (d / "out").exists()
    assert set(os.listdir(d)) == before  # no results/ either


def test_missing_scene_file_exits_2(tmp_path):
    proc = run_cli(["nowhere.toml", "--out", str(tmp_path / "out")], cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "nowhere.toml" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_restart_without_checkpoint_exits_2(tmp_path):
    """--restart on a directory that is not a run's, or without a checkpoint: status 2, one line, nothing
    written."""
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = run_cli(["--restart", str(empty)], cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert "scene.json" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    (tmp_path / "scene.toml").write_text(BAR + "[output]\nvtx = false\nprogress = false\n")
    done = tmp_path / "done"
    assert run_cli(["scene.toml", "--out", str(done)], cwd=tmp_path).returncode == 0  # checkpoint_every = 0
    files = sorted(os.listdir(done))
    proc = run_cli(["--restart", str(done)], cwd=tmp_path)
    assert proc.returncode == 2 and "checkpoint.json" in proc.stderr and "Traceback" not in proc.stderr
    assert sorted(os.listdir(done)) == files
    proc = run_cli(["scene.toml", "--restart", str(done)], cwd=tmp_path)
    assert proc.returncode == 2 and "--restart DIR takes no scene" in proc.stderr


@pytest.mark.parametrize("key, value, count", [
    ("muscles.phase", [1.0] * 100_000, "100000 items"),  # the fuzzer's find: the message quoted all of it
    ("muscles.phase", ["II"] * 50, "50 items"),
    ("muscles.phase", "IV" * 5_000, "10000 characters"),
    ("muscles.weights", [1.0] * 5_000, "5000 items"),
], ids=["phase-100k-numbers", "phase-50-repeated", "phase-long-string", "weights-5000"])
def test_a_long_bad_value_is_quoted_short(key, value, count):
    """A refusal quotes the value it refuses on one short line, however long the value."""
    sets = [f"{key}={json.dumps(value)}"]
    if key == "muscles.weights":
        sets.append('muscles.phase=["II", "III"]')
    with pytest.raises(SceneError) as e:
        load_scene(Path(__file__).parent.parent / "scenes" / "humerus_serve.toml", sets)
    msg = str(e.value)
    assert msg.startswith(f"'{key}' = ") and count in msg, msg
    assert "\n" not in msg and len(msg) <= 200, len(msg)
