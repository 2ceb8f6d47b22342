"""Symmetry and mesh validity of muscle-driven expressions on the real prototype.

The prototype skin is mirror-symmetric (0.05 mm), its muscle layer is built with
mirrored left muscles and the animator makes the tissue anchors mirror-consistent,
so symmetric activations must give symmetric expressions (issue #4: <= 0.5 mm).
"""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.animate import (
    PRESETS,
    Animator,
    AnimParams,
    activations_from_aus,
    au_names,
    mirror_partners,
    preset,
    resolve_controls,
)
from anatoface.mesh import face_areas, flipped_faces

MIRROR = np.array([-1.0, 1.0, 1.0])


@pytest.fixture(scope="module")
def proto_animator(prototype):
    sk = prototype.skull
    return Animator(prototype.skin.vertices, prototype.skin.faces, prototype.muscles, sk.vertices, sk.faces)


def test_prototype_anchors_are_mirror_consistent(proto_animator, prototype):
    a = proto_animator
    assert a.mirror is not None
    mir = a.mirror
    assert np.allclose(a.anchors[mir] * MIRROR, a.anchors, atol=0.1)              # the skin: 0.05 mm
    assert np.allclose(a.anchor_dir[mir] * MIRROR, a.anchor_dir, atol=1e-9)
    assert np.allclose(a.depth[mir], a.depth, atol=1e-9)
    # the anchor stays outside the skull: no skull point is closer to the skin vertex than its depth
    from anatoface.animate.geometry import _closest_on_mesh

    _, d = _closest_on_mesh(prototype.skull.vertices, prototype.skull.faces, a.rest)
    assert (a.depth <= d + 1e-9).all()


def test_asymmetric_skin_keeps_its_anchors(prototype, rng):
    sk = prototype.skull
    v = prototype.skin.vertices + rng.normal(scale=0.3, size=prototype.skin.vertices.shape)
    a = Animator(v, prototype.skin.faces, prototype.muscles, sk.vertices, sk.faces)
    assert a.mirror is None
    off = Animator(prototype.skin.vertices, prototype.skin.faces, prototype.muscles, sk.vertices, sk.faces,
                   params=AnimParams(mirror_anchors=False))
    assert off.mirror is None


@pytest.mark.parametrize("aus", [{"AU12": 1.0}, {"AU1": 1.0, "AU2": 1.0}, {"AU15": 0.6}, {"AU27": 1.0},
                                 {"AU4": 1.0}, {"AU20": 1.0}])
def test_symmetric_activation_symmetric_result(proto_animator, aus):
    a = proto_animator
    d = a.displacement(resolve_controls(activations_from_aus(aus), a.controls))
    mir = mirror_partners(a.rest)
    asym = np.linalg.norm(d[mir] * MIRROR - d, axis=1)
    assert np.linalg.norm(d, axis=1).max() > 2.0
    assert asym.max() <= 0.5, (aus, asym.max())


@pytest.mark.slow
def test_no_flipped_triangles_for_any_expression(proto_animator):
    a = proto_animator
    real = face_areas(a.rest, a.faces) > 0.01
    cases = {n: preset(n) for n in PRESETS[1:]}
    cases.update({au: activations_from_aus({au: 1.0}) for au in au_names()})
    cases["jaw"] = {"jaw": 1.0}
    flips = {}
    for name, act in cases.items():
        act = resolve_controls(act, a.controls)
        if act:
            n = int(flipped_faces(a.rest, a.pose(act), a.faces)[real].sum())
            if n:
                flips[name] = n
    assert not flips, flips
