"""The tangent written out by the chain rule (bone_dolfinx/models/tangent.py) is ufl.derivative of the
residual — assembled at a deformed state with a non-uniform density iterate, for the single load and for load
cases, in 1-, 2- and 3-D, with the bracketed step (m < n), the Huiskes law, a cortical shell, springs, the
frozen and the staggered tangents. Serially and on 2 ranks (the matrix norms are global)."""

import dolfinx.fem as fem
import dolfinx.fem.petsc
import numpy as np
import pytest
import ufl

from bone_dolfinx.scene import from_dict
from bone_dolfinx.stepping import Simulation

BOX = {"shape": "box", "size": [4.0, 1.0, 1.0], "cells": [6, 2, 2]}
LOAD = [{"on": "xmax", "traction": [0.3, -0.1, 0.05]}]


def scene(mesh=BOX, load=LOAD, **sections):
    """The raw scene (a dict): a clamped bar under an oblique traction, or the given sections."""
    raw = {"name": "tangent", "mesh": mesh, "time": {"dt": 20.0, "load_steps": 1, "hold_steps": 1},
           "fix": [{"on": "xmin"}], "output": {"progress": False}}
    if load is not None:
        raw["load"] = load
    return raw | sections


# The load cases in 2-D: their code is the same in every dimension, and ufl.derivative of a 3-D two-case
# residual took 14-24 s to compile (a cold form cache), a tenth of that in 2-D.
RECT = {"shape": "rectangle", "size": [4.0, 1.0], "cells": [6, 2]}
CASES = [{"name": "a", "weight": 3, "load": [{"on": "xmax", "traction": [0.3, -0.1]}]},
         {"name": "b", "weight": 1, "load": [{"on": "xmax", "traction": [-0.1, 0.2]}],
          "fix": [{"on": "ymin", "components": ["y"]}]}]

SCENES = {
    "3-D": scene(),
    "1-D": scene({"shape": "interval", "size": [10.0], "cells": [8]}, [{"on": "xmax", "traction": [0.4]}]),
    "2-D plane stress": scene({"shape": "rectangle", "size": [4.0, 1.0], "cells": [6, 2]},
                              [{"on": "xmax", "traction": [0.3, -0.1]}],
                              material={"plane": "stress", "thickness": 2.0}),
    "2-D side plate": scene({"shape": "rectangle", "size": [4.0, 1.0], "cells": [6, 2]},
                            [{"on": "xmax", "traction": [0.3, -0.1]}],
                            material={"plane": "stress", "thickness": 2.0,
                                      "side_plate": {"thickness": 3.0, "box": [[2.0, 0.0], [4.0, 1.0]]}}),
    "m < n (bracketed)": scene(density={"n": 3.0, "m": 2.0, "allow_unstable": True}),
    "huiskes": scene(density={"law": "huiskes", "allow_unstable": True, "lazy_zone": 0.1}),
    "cortical shell, springs": scene(density={"cortical": {"on": "ymax", "thickness": 0.3, "initial": 1.5}},
                                     spring=[{"on": "ymin", "stiffness": 2.0}]),
    "frozen tangent": scene(solver={"tangent": "frozen"}),
    "staggered": scene(solver={"coupling": "staggered"}),
    "two load cases (2-D)": scene(RECT, load=None, load_case=CASES),
    "two load cases, p = 2 (2-D)": scene(RECT, load=None, load_case=CASES, density={"case_exponent": 2.0}),
}


def _deform(sim):
    """A deformed state (a few % strain) and a density iterate away from ρ_n."""
    m = sim.model
    m.load_factor.value, m.dt.value = 1.0, 20.0
    V = m.unknown.function_space
    x = V.tabulate_dof_coordinates()
    bs = V.dofmap.index_map_bs
    m.unknown.x.array[:] = (0.02 * np.sin(x[:, 0:1] + np.arange(bs)) * (1 + x[:, 1:2])).ravel()
    m.unknown.x.scatter_forward()
    k = m.rho_k.x.array
    k[:] = m.rho_n.x.array * (1.0 + 0.2 * np.sin(np.arange(k.size) + 1.0))


@pytest.mark.mpi
@pytest.mark.parametrize("name", list(SCENES))
def test_the_written_out_tangent_is_the_derivative_of_the_residual(name):
    sim = Simulation(from_dict(SCENES[name]))
    m, s = sim.model, sim.solver
    matrices = []
    try:
        _deform(sim)
        trial = ufl.TrialFunction(m.unknown.function_space)
        reference = fem.form(ufl.derivative(m.residual, m.unknown, trial))
        for form in (s.J_form, reference):
            A = dolfinx.fem.petsc.assemble_matrix(form, bcs=m.bcs)
            A.assemble()
            matrices.append(A)
        written, derived = matrices
        scale = derived.norm()
        derived.axpy(-1.0, written)
        assert written.norm() > 0.1
        if name in ("frozen tangent",):  # the inconsistent one differs from the derivative by dρ/dF
            assert derived.norm() > 1e-3 * scale
        else:
            assert derived.norm() <= 1e-12 * scale, (name, derived.norm(), scale)
    finally:
        for A in matrices:
            A.destroy()
        s.destroy()
