"""The consistent tangent of the quadrature density, written out by the chain rule (its assembly dominated a
Newton iteration: docs/benchmarks.md).

The residual is Σ_i w_i ∫ (ρ/ρ*)^n P_i : Grad v_i dx with ρ = one local Newton step (density.py) that sees
F_i only through the energies ψ_i = ψ_neo(F_i). ufl.derivative of it is

    Σ_i w_i ∫ (ρ/ρ*)^n [∂P_i/∂F_i : Grad δu_i] : Grad v_i dx                         (elastic, ρ fixed)
    + ∫ d(ρ/ρ*)^n/dρ (Σ_i w_i P_i : Grad v_i) (Σ_j ∂ρ/∂ψ_j P_j : Grad δu_j) dx        (dρ/dF_j, eq. 4)

which is what this module builds, with one change that is exact in arithmetic: ∂P_i/∂F_i comes from the
textbook neo-Hooke energy of F (material.NeoHooke.energy_of_F), whose second derivative has only O(1)
terms, instead of from the cancellation-free energy of H (material.NeoHooke.energy), whose series for
x − ln(1 + x) and conditional make the Hessian kernel heavy. The residual, the stress P_i and the stimulus ψ_i
keep the cancellation-free form (docs/failures.md). The two matrices agree to round-off
(tests/test_tangent.py: against ufl.derivative of the residual); the assembly times are in
docs/benchmarks.md.
"""

from dataclasses import dataclass

import ufl

__all__ = ["FactoredTangent", "TangentCase", "consistent_tangent"]


@dataclass(frozen=True)
class TangentCase:
    """One displacement field's part of the tangent: its weight w_i, F_i (a ufl.variable), its stress P_i,
    its energy ψ_i (the ufl.variable the local step sees) and the gradients of the test and trial functions.
    """

    weight: object
    F: object
    P: object
    psi: object
    test_gradient: object
    trial_gradient: object


@dataclass(frozen=True)
class FactoredTangent:
    """What the factored K-case tangent blockdiag(E_i) + Gᵀ diag(c) G (case_operator.py) is built from: a
    quadrature model's forms for p = 1, where the coupling through ρ is rank one per quadrature point."""

    mesh: object
    dim: int
    degree: int  # of the displacements
    V: object  # the blocked displacement space (K·d components)
    Q: object  # the density's quadrature space
    dx: object
    rho: object  # UFL: the ρ in the forms (one local step from ρ_k)
    psi: object  # case 0's energy ψ_0, a ufl.variable: ∂ρ/∂ψ_0 = w_0 ∂ρ/∂ψ̄
    weights: list  # w_i (fem.Constant)
    grad_u: list  # Grad u_i (UFL)
    stress: list  # P_i = ∂ψ_neo/∂F_i (UFL)
    trial_gradients: list  # Grad δu_i of the blocked trial function (callable: trial -> list)
    elastic_weight: object  # ρ -> s (ρ/ρ*)^n
    energy_of_F: object  # F -> ψ_neo(F)


def consistent_tangent(weight, neo, rho, cases, unknown, trial, Q, dx, coupled: bool = True, rest=None):
    """The tangent of Σ_i w_i ∫ weight(ρ) P_i : Grad v_i dx (+ `rest`, a form in the unknown whose
    derivative is added: springs, loads); `weight` the model's elastic weight, ρ ↦ s (ρ/ρ*)^n. `coupled` =
    False: ρ is a coefficient (the staggered and frozen tangents). `Q`: the density's space (for a
    placeholder that keeps ρ fixed in ufl.derivative; it never reaches the form compiler)."""
    fixed = ufl.Coefficient(Q)
    stresses = [weight(fixed) * ufl.diff(neo.energy_of_F(c.F), c.F) for c in cases]
    elastic = sum(c.weight * ufl.inner(P, c.test_gradient) for c, P in zip(cases, stresses, strict=True)) * dx
    J = ufl.replace(ufl.derivative(elastic, unknown, trial), {fixed: rho})
    if coupled:
        r = ufl.variable(rho)
        sensitivity = sum(ufl.diff(rho, c.psi) * ufl.inner(c.P, c.trial_gradient) for c in cases)
        test = sum(c.weight * ufl.inner(c.P, c.test_gradient) for c in cases)
        J = J + ufl.diff(weight(r), r) * sensitivity * test * dx
    if rest is not None:
        J = J + ufl.derivative(rest, unknown, trial)
    return J
