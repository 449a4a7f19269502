"""The JIT cache key of the model's Expressions does not depend on what the process built before
(compat.expression): FFCx keys an expression on its ufl.variable labels' process-global counts, so without the
shim every scene built after another one compiled its local Newton step again (1412 expression modules in one
run of the test suite, 153 with it). The key is FFCx's own (ffcx.naming.compute_signature)."""

import ffcx.naming
import pytest
import ufl

from bone_dolfinx import compat
from bone_dolfinx.scene import from_dict
from bone_dolfinx.stepping import Simulation

SCENE = {"name": "jit", "mesh": {"shape": "rectangle", "size": [2.0, 1.0], "cells": [2, 1]},
         "time": {"dt": 1.0, "load_steps": 1}, "fix": [{"on": "xmin"}],
         "load": [{"on": "xmax", "traction": [0.1, 0.0]}], "output": {"progress": False}}


def keys(model):
    """FFCx's cache keys of the local Newton step, det F and the two check Expressions."""
    exprs = [model.rho_step, model._J_expr] + [e for e, _ in model._check]
    return [ffcx.naming.compute_signature([(e.ufl_expression, e.X())], "") for e in exprs]


@pytest.mark.mpi
def test_the_same_scene_after_other_variables_has_the_same_keys():
    first = keys(Simulation(from_dict(SCENE), None).model)
    ufl.variable(ufl.as_ufl(1.0))  # what another law or scene built in the same process would do
    again = Simulation(from_dict(SCENE | {"material": {"E": 900.0, "nu": 0.2}}), None).model
    assert keys(again) == first


def test_without_the_shim_the_key_moves():
    """What compat.expression removes: the same UFL, one ufl.variable created in between, another key."""
    model = Simulation(from_dict(SCENE), None).model
    e, X = model.rho_step.ufl_expression, model.rho_step.X()
    raw = model.rho  # the law's expression with its variables
    before = ffcx.naming.compute_signature([(raw, X)], "")
    rebuilt = Simulation(from_dict(SCENE), None).model.rho  # built after more ufl.variable calls
    assert ffcx.naming.compute_signature([(rebuilt, X)], "") != before
    assert compat.expression(rebuilt, X).ufl_expression is not None
    assert ffcx.naming.compute_signature([(e, X)], "") == \
        ffcx.naming.compute_signature([(compat.expression(rebuilt, X).ufl_expression, X)], "")
