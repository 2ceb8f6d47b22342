"""The Newton system of the pose solve and its locally corrected preconditioner.

The preconditioner is the factorised smooth part of the Newton matrix, corrected exactly
on the vertices where the stiff skull contact and the area penalty act (AnimParams.precond_local).
It must be symmetric positive definite (CG needs that) and exact on those vertices.
"""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.animate import Animator, preset, resolve_controls


@pytest.fixture(scope="module")
def contact_state(prototype):
    sk = prototype.skull
    anim = Animator(prototype.skin.vertices, prototype.skin.faces, prototype.muscles, sk.vertices, sk.faces)
    act = resolve_controls(preset("disgust"), anim.controls)
    a = anim.activation_vector(act)
    target = anim._anchor_targets(a)
    terms = anim._muscle_terms(a)
    x = anim.solve(act).vertices - 0.3 * anim.anchor_dir  # push the posed skin into contact
    return anim, x, terms, target


def test_newton_matrix_and_preconditioner_are_symmetric_and_positive(contact_state):
    anim, x, terms, target = contact_state
    op, pre = anim._newton_system(x, terms, target)
    rng = np.random.default_rng(0)
    w = rng.normal(size=x.shape)
    y = rng.normal(size=x.shape)
    scale = np.abs(op(w)).max() * np.abs(y).sum()
    assert abs((op(w) * y).sum() - (w * op(y)).sum()) < 1e-9 * scale
    pscale = np.abs(pre(w)).max() * np.abs(y).sum()
    assert abs((pre(w) * y).sum() - (w * pre(y)).sum()) < 1e-9 * pscale
    assert (pre(w) * w).sum() > 0 and (op(w) * w).sum() > 0


def test_preconditioner_is_exact_on_the_contact_vertices(contact_state):
    anim, x, terms, target = contact_state
    op, pre = anim._newton_system(x, terms, target)
    pen = anim._penetration(x, target)[0]
    comp = anim._compression(x)[0]
    local = np.unique(np.r_[pen, anim.faces[comp].ravel()])
    assert len(local) > 10  # the perturbation really put vertices into contact
    z = np.zeros_like(x)
    z[local] = np.random.default_rng(1).normal(size=(len(local), 3))
    assert np.abs(pre(op(z)) - z).max() < 1e-8 * np.abs(z).max()
