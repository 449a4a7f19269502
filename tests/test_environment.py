"""The environment of docker/run (issue 2): dolfinx 0.9, PETSc with MUMPS on OpenBLAS, every python
package of docker/packages.txt, and a JIT cache that is hit across processes.

Under BONE_DOLFINX_ENV=next (docker/run's Debian sid environment, make test-next) the same checks hold
with docker/packages-next.txt and dolfinx 0.10 or newer."""

import importlib
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

from mpi4py import MPI
from petsc4py import PETSc

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
NEXT_ENV = os.environ.get("BONE_DOLFINX_ENV") == "next"  # set by the caller, passed through by docker/run
PACKAGES_TXT = REPO / "docker" / ("packages-next.txt" if NEXT_ENV else "packages.txt")
REFERENCE_BLAS = "/usr/lib/x86_64-linux-gnu/blas/libblas.so.3"

# Debian package name (without "python3-") -> module name, where they differ.
MODULE_OF_PACKAGE = {"vtk9": "vtk", "pytest-xdist": "xdist"}


def debian_packages():
    names = []
    for line in PACKAGES_TXT.read_text().splitlines():
        names += line.split("#", 1)[0].split()
    return names


def python_modules_of_packages():
    return [
        MODULE_OF_PACKAGE.get(p[len("python3-"):], p[len("python3-"):].replace("-", "_"))
        for p in debian_packages()
        if p.startswith("python3-")
    ]


def test_dolfinx_version_is_the_environments():
    """0.9.x in the default environment (Debian 13); 0.10 or newer in the next one (Debian sid)."""
    import dolfinx

    if NEXT_ENV:
        major, minor = (int(p) for p in re.match(r"(\d+)\.(\d+)", dolfinx.__version__).groups())
        assert (major, minor) >= (0, 10), dolfinx.__version__
    else:
        assert re.match(r"0\.9\.\d+", dolfinx.__version__), dolfinx.__version__


@pytest.mark.parametrize("module", python_modules_of_packages())
def test_python_package_imports(module):
    importlib.import_module(module)


def mumps_solve(n=50):
    """Solve a 1D Laplacian (Dirichlet) system with MUMPS; return (computed, exact) solutions."""
    A = PETSc.Mat().createAIJ([n, n], nnz=3, comm=MPI.COMM_SELF)
    for i in range(n):
        A.setValue(i, i, 2.0)
        if i > 0:
            A.setValue(i, i - 1, -1.0)
        if i < n - 1:
            A.setValue(i, i + 1, -1.0)
    A.assemble()
    exact = np.sin(np.linspace(0.0, 3.0, n)) + 1.0
    x, b = A.createVecs()
    x_exact = A.createVecRight()
    x_exact.array[:] = exact
    A.mult(x_exact, b)

    ksp = PETSc.KSP().create(MPI.COMM_SELF)
    ksp.setOperators(A)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    pc.setFactorSolverType("mumps")
    ksp.solve(b, x)
    solver_type = pc.getFactorSolverType()
    reason = ksp.getConvergedReason()
    computed = x.array.copy()
    for obj in (ksp, A, x, b, x_exact):
        obj.destroy()
    return computed, exact, solver_type, reason


def test_petsc_has_mumps():
    computed, exact, solver_type, reason = mumps_solve()
    assert solver_type == "mumps"
    assert reason > 0
    np.testing.assert_allclose(computed, exact, rtol=1e-12, atol=1e-12)


def test_openblas_is_the_blas_in_use():
    mumps_solve()  # MUMPS (and numpy) have now loaded whatever BLAS the alternatives point to
    np.dot(np.ones((64, 64)), np.ones((64, 64)))
    mapped = {line.split()[-1] for line in Path("/proc/self/maps").read_text().splitlines()
              if len(line.split()) >= 6}
    assert any("openblas" in p for p in mapped), sorted(p for p in mapped if "blas" in p)
    assert REFERENCE_BLAS not in mapped, "Debian's slow reference BLAS is loaded"


# A form whose integrand carries a fixed, otherwise meaningless constant: stable across runs, and
# unlikely to share a cache entry with any other form of the project.
FORM_SCRIPT = textwrap.dedent(
    """
    import sys
    from mpi4py import MPI
    import ufl
    from dolfinx import fem, mesh
    msh = mesh.create_unit_square(MPI.COMM_SELF, 2, 2)
    V = fem.functionspace(msh, ("Lagrange", 1))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    x = ufl.SpatialCoordinate(msh)
    a = (1.0 + 0.2718281828 * x[0]) * ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx
    fem.form(a, jit_options={"cache_dir": sys.argv[1]})
    """
)


def count_files(directory):
    return sum(1 for p in Path(directory).rglob("*") if p.is_file())


def test_jit_cache_is_hit_by_another_process(tmp_path):
    import dolfinx.jit

    assert Path(dolfinx.jit.get_options()["cache_dir"]).is_absolute()
    cache = tmp_path / "fenics-cache"
    cache.mkdir()
    assert count_files(cache) == 0

    def compile_in_subprocess():
        return subprocess.run([sys.executable, "-c", FORM_SCRIPT, str(cache)],
                              capture_output=True, text=True, timeout=600)

    first = compile_in_subprocess()
    assert first.returncode == 0, first.stderr
    after_first = count_files(cache)
    assert after_first > 0, "the first compile put nothing in the cache"
    assert any(p.suffix == ".so" for p in cache.rglob("*"))

    second = compile_in_subprocess()
    assert second.returncode == 0, second.stderr
    assert count_files(cache) == after_first, "the second process compiled the form again"


def test_the_tests_compile_their_forms_at_O1_and_runs_at_dolfinxs_O2():
    """The tests' forms at -O1 (tests/conftest.py points dolfinx at tests/jit_options: a cold suite is
    compile-bound), every run at dolfinx's own -O2 with the repository's 600 s wait for a form another
    process compiles (docker/dolfinx_jit_options.json, which docker/run binds where dolfinx reads it: checked
    where it is bound). The kernels at -O2 against -O1, paired: docs/environment.md#test-times."""
    import dolfinx.jit

    options = dolfinx.jit.get_options()
    assert options["cffi_extra_compile_args"] == ["-O1", "-g0"] and options["timeout"] == 600
    production = json.loads((REPO / "docker" / "dolfinx_jit_options.json").read_text())
    assert production == {"timeout": 600}  # no compile flags: dolfinx's default -O2
    bound = Path.home() / ".config" / "dolfinx" / "dolfinx_jit_options.json"
    if bound.exists():  # docker/run (not a native host)
        assert json.loads(bound.read_text()) == production
    code = ("import json, dolfinx.jit; o = dolfinx.jit.get_options(); "
            "print(json.dumps([o['cffi_extra_compile_args'], o['timeout']]))")
    env = {k: v for k, v in os.environ.items() if k != "XDG_CONFIG_HOME"}  # a run, not a test
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    flags, timeout = json.loads(out.stdout)
    assert flags == ["-O2", "-g0"]
    if bound.exists():
        assert timeout == 600


@pytest.mark.mpi
def test_mpi_parallel_assembly():
    """Runs serially and under mpirun -n 2: a distributed mesh has area 1 and every rank agrees."""
    import ufl
    from dolfinx import fem, mesh

    comm = MPI.COMM_WORLD
    msh = mesh.create_unit_square(comm, 8, 8)
    area = comm.allreduce(fem.assemble_scalar(fem.form(1.0 * ufl.dx(domain=msh))), op=MPI.SUM)
    assert area == pytest.approx(1.0, rel=1e-12)
    n_cells = msh.topology.index_map(msh.topology.dim).size_global
    assert n_cells == 2 * 8 * 8
    assert comm.allgather(comm.size) == [comm.size] * comm.size


@pytest.mark.mpi
def test_mpi_topology_is_basic_and_builds_graph_communicators():
    """docker/run sets Open MPI's topo framework to its basic component (treematch hung once in an
    adios4dolfinx read); both graph constructors adios4dolfinx uses give the ring's neighbours, serially
    and on 2 ranks."""
    assert os.environ.get("OMPI_MCA_topo") == "basic"
    comm = MPI.COMM_WORLD
    r, n = comm.rank, comm.size
    ring = comm.Create_dist_graph([r], [1], [(r + 1) % n], reorder=False)  # as adios4dolfinx's comm_helpers
    sources, dests, _ = ring.Get_dist_neighbors()
    assert (sources, dests) == ([(r - 1) % n], [(r + 1) % n])
    adjacent = comm.Create_dist_graph_adjacent(sources, dests, reorder=False)
    assert adjacent.neighbor_allgather(10 * r + 1) == [10 * ((r - 1) % n) + 1]
    for c in (adjacent, ring):
        c.Free()
