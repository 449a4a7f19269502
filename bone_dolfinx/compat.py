"""dolfinx 0.9 vs 0.10+ differences (and the one petsc4py binding 3.22 lacks), and nothing else.

The one module of the package that knows the dolfinx version. Every shim's docstring names the
versions it bridges; checked in both environments of docker/run (default: Debian 13's dolfinx 0.9;
BONE_DOLFINX_ENV=next: Debian sid's, 0.11 when this was written).
"""

import dolfinx
from ufl.algorithms.apply_algebra_lowering import apply_algebra_lowering
from ufl.algorithms.apply_derivatives import apply_derivatives
from ufl.corealg.map_dag import map_expr_dag
from ufl.corealg.multifunction import MultiFunction

_VERSION = tuple(int(p) for p in dolfinx.__version__.split(".")[:2])
_V010 = _VERSION >= (0, 10)


def interpolation_points(V):
    """Reference points of V's interpolation.

    dolfinx 0.9: ``V.element.interpolation_points()`` (a method); 0.10+: a property.
    """
    pts = V.element.interpolation_points
    return pts() if callable(pts) else pts


def expression(e, points):
    """``fem.Expression(e, points)`` with e's ``ufl.variable`` labels gone, so that its JIT cache key is the
    same in every process that builds the same expression.

    FFCx 0.9 (dolfinx 0.9, Debian 13) and 0.11 (dolfinx 0.11, Debian sid) renumber an expression's
    coefficients, constants and meshes for its signature but not its labels: a ``ufl.Label`` enters with its
    process-global count, so an expression built after a different number of ``ufl.variable`` calls (another
    scene in the same test process, another law) was compiled again — 1412 expression modules for one run of
    the test suite. A form's signature renumbers labels (``ufl.Form.terminal_numbering``) and needs nothing.
    The derivatives are applied first (what FFCx does with the expression anyway), then the variables are
    replaced by what they stand for, on the expression's DAG (UFL's own strip_variables walks it as a tree:
    exponential in the local Newton step's nesting).
    """
    import dolfinx.fem as fem

    lowered = apply_derivatives(apply_algebra_lowering(e))
    return fem.Expression(map_expr_dag(_VariableStripper(), lowered), points)


class _VariableStripper(MultiFunction):
    """Every ufl.Variable replaced by its expression (a map over the DAG: each node once)."""

    expr = MultiFunction.reuse_if_untouched

    def variable(self, o, value, label):
        return value


def create_vector(L):
    """A ghosted PETSc vector compatible with the linear form ``L`` (a compiled ``fem.Form``).

    dolfinx 0.9: ``dolfinx.fem.petsc.create_vector(L)`` takes the form;
    0.10+: it takes function space(s): ``create_vector(L.function_spaces[0])``.
    """
    import dolfinx.fem.petsc

    if _V010:
        return dolfinx.fem.petsc.create_vector(L.function_spaces[0])
    return dolfinx.fem.petsc.create_vector(L)


def linear_problem(a, L, *, petsc_options_prefix, bcs=None, u=None, petsc_options=None):
    """``dolfinx.fem.petsc.LinearProblem`` (a KSP solve of a(u, v) = L(v)).

    dolfinx 0.9: ``LinearProblem(a, L, bcs=[], u=None, petsc_options=None)``, its KSP gets no
    options prefix; 0.10+: ``petsc_options_prefix`` is a required keyword argument (the options are
    set under it and removed from the global database afterwards).
    """
    import dolfinx.fem.petsc

    bcs = [] if bcs is None else bcs
    if _V010:
        return dolfinx.fem.petsc.LinearProblem(a, L, bcs=bcs, u=u, petsc_options=petsc_options,
                                               petsc_options_prefix=petsc_options_prefix)
    return dolfinx.fem.petsc.LinearProblem(a, L, bcs=bcs, u=u, petsc_options=petsc_options)


def gmsh_model_to_mesh(model, comm, rank, gdim=3):
    """The dolfinx mesh of a gmsh model (on rank ``rank``): ``(mesh, cell_tags, facet_tags)``.

    dolfinx 0.9: ``dolfinx.io.gmshio.model_to_mesh`` returns that tuple;
    0.10+: the module is ``dolfinx.io.gmsh`` and it returns a ``MeshData`` named tuple
    (mesh, cell_tags, facet_tags, ridge_tags, peak_tags, physical_groups).
    """
    if _V010:
        from dolfinx.io import gmsh as gmsh_io

        data = gmsh_io.model_to_mesh(model, comm, rank, gdim=gdim)
        return data.mesh, data.cell_tags, data.facet_tags
    from dolfinx.io import gmshio

    return gmshio.model_to_mesh(model, comm, rank, gdim=gdim)


def geometry_dofmap(mesh):
    """The geometry dofmap of a single-cell-type mesh, shape ``(num_cells, dofs_per_cell)``.

    dolfinx 0.9 and 0.10: ``mesh.geometry.dofmap``; 0.11+: ``mesh.geometry.dofmaps[0]`` (one dofmap
    per cell type; ``dofmap`` still works but raises a DeprecationWarning).
    """
    if _VERSION >= (0, 11):
        return mesh.geometry.dofmaps[0]
    return mesh.geometry.dofmap


_LAG = None


def set_lag_preconditioner(snes, lag: int) -> None:
    """SNESSetLagPreconditioner(snes, lag) (-1: reuse, -2: rebuild once; solver.NewtonSolver's reuse).

    petsc4py 3.22 (Debian 13) has no binding for it: called through ctypes on the PETSc library petsc4py is
    linked to (dlsym on its extension module finds it among its dependencies); a petsc4py that binds it as
    ``SNES.setLagPreconditioner`` is used directly.
    """
    global _LAG
    if hasattr(snes, "setLagPreconditioner"):
        snes.setLagPreconditioner(lag)
        return
    if _LAG is None:
        import ctypes

        from petsc4py import PETSc

        _LAG = ctypes.CDLL(PETSc.__file__).SNESSetLagPreconditioner
        _LAG.argtypes = [ctypes.c_void_p, ctypes.c_int64 if PETSc.IntType().itemsize == 8 else ctypes.c_int32]
        _LAG.restype = ctypes.c_int
    ierr = _LAG(snes.handle, lag)
    if ierr != 0:
        from petsc4py import PETSc

        raise PETSc.Error(ierr)
