"""Expressions on the full prototype skin with a synthetic, exactly symmetric head.

Symmetry, no flipped triangles, no skull penetration, and transfer: the same
activations give the same expression on a differently shaped (ICT identity) face.
"""

from __future__ import annotations

import numpy as np
import pytest
from animate_testdata import synthetic_skull

from anatoface.animate import Animator, mirror_partners
from anatoface.animate.geometry import _closest_on_mesh
from anatoface.mesh import face_areas, flipped_faces

SYM = {"zygomaticus_major_R": 0.7, "zygomaticus_major_L": 0.7, "frontalis_R": 0.6, "frontalis_L": 0.6}


def test_controls_and_parts(synth_animator):
    c = synth_animator.controls
    for name in ("zygomaticus_major_R", "frontalis_L", "frontalis_L:medial", "frontalis_L:lateral",
                 "orbicularis_oris:inner", "jaw"):
        assert name in c


def test_symmetric_activations_give_symmetric_result(synth_animator):
    a = synth_animator
    d = a.displacement(SYM)
    mir = mirror_partners(a.rest)
    assert np.linalg.norm(a.rest[mir] * [-1, 1, 1] - a.rest, axis=1).max() < 0.1   # skin is symmetric
    asym = np.linalg.norm(d[mir] * [-1, 1, 1] - d, axis=1)
    assert np.linalg.norm(d, axis=1).max() > 3.0
    assert asym.max() <= 0.5
    # a one-sided activation is not symmetric (the check can fail)
    d1 = a.displacement({"zygomaticus_major_R": 0.7})
    assert np.linalg.norm(d1[mir] * [-1, 1, 1] - d1, axis=1).max() > 2.0


def test_no_flips_and_no_skull_penetration(synth_animator, synth_head):
    a = synth_animator
    _, _, kv, kf, _ = synth_head
    # MeshClosestPoint widens to all triangles on this offset "skull" (huge back-of-head
    # triangles); the k-nearest-vertex version is exact enough here and fast
    _, d0 = _closest_on_mesh(kv, kf, a.rest)
    # the prototype skin has two sliver triangles at the mouth corners (area ~0.005 mm²)
    # whose normal is meaningless; every other triangle must keep its orientation
    from scipy.spatial import cKDTree

    from anatoface.mesh import boundary_vertices

    bnd = np.flatnonzero(boundary_vertices(a.faces, a.n_vertices) & (a.rest[:, 2] > 60))
    near_opening = cKDTree(a.rest[bnd]).query(a.rest)[0] < 8.0
    area = face_areas(a.rest, a.faces)
    real = area > 0.01
    assert (~real).sum() <= 4
    for act in (SYM, {"orbicularis_oris": 0.8}, {"depressor_anguli_oris_R": 0.8, "depressor_anguli_oris_L": 0.8},
                {"jaw": 0.4}):
        x = a.pose(act)
        assert np.linalg.norm(x - a.rest, axis=1).max() > 1.0, act
        assert not flipped_faces(a.rest, x, a.faces)[real].any(), act
        # no skin vertex (over >= 2 mm of tissue) reaches the skull surface (away from
        # the eye and mouth openings, where the offset "skull" folds onto itself) ...
        if "jaw" not in act:   # the synthetic skull has no mandible that opens
            _, d = _closest_on_mesh(kv, kf, x)
            deep = (d0 >= 2.0) & ~near_opening
            assert (d[deep] >= 0.5).all(), act
        # ... nor crosses to the inner side of its tissue anchor
        h = np.einsum("ij,ij->i", x - a.anchors - a._anchor_targets(a.activation_vector(act)), a.anchor_dir)
        assert (h > 0).all(), act


def test_jaw_opens_downward(synth_animator, prototype):
    a = synth_animator
    d = a.displacement({"jaw": 0.6})
    chin = prototype.landmarks["pogonion"]
    brow = prototype.landmarks["glabella"]
    assert d[chin, 1] < -4.0 and d[chin, 2] < 0.0          # down and back
    assert np.linalg.norm(d[brow]) < 0.2


def _identity_skin(prototype, rng):
    from anatoface import assets

    z = np.load(assets.fetch("ict/ict_identity_modes.npz"))
    w = rng.normal(size=8)
    d = np.tensordot(w, z["deltas"][:8, : len(prototype.skin.vertices)], axes=1) * 10.0
    return prototype.skin.vertices + d


def _transfer(proto_v, new_v, faces, muscles):
    try:
        from anatoface.muscles.adapt import adapt_muscles
    except ImportError:  # pragma: no cover - fallback while the adaptation is missing
        pytest.skip("anatoface.muscles.adapt not available")
    return adapt_muscles(proto_v, new_v, faces, muscles)


@pytest.mark.slow
def test_same_activation_same_expression_on_another_face(synth_animator, synth_head, prototype, rng):
    sv, sf, _, _, ms = synth_head
    new_v = _identity_skin(prototype, rng)
    assert np.linalg.norm(new_v - sv, axis=1).max() > 5.0       # a really different face
    kv, kf = synthetic_skull(new_v, sf)
    ms2 = _transfer(sv, new_v, sf, ms)
    other = Animator(new_v, sf, ms2, kv, kf, landmarks=prototype.landmarks)
    assert other.controls == synth_animator.controls
    face = prototype.skin.face_region
    for act in ({"zygomaticus_major_R": 0.8}, {"frontalis_R": 0.6, "frontalis_L": 0.6},
                {"depressor_anguli_oris_L": 0.8}, {"jaw": 0.5}):
        d0 = synth_animator.displacement(act)[face].ravel()
        d1 = other.displacement(act)[face].ravel()
        cos = d0 @ d1 / np.linalg.norm(d0) / np.linalg.norm(d1)
        ratio = np.linalg.norm(d1) / np.linalg.norm(d0)
        assert cos > 0.9, (act, cos)
        assert 0.7 < ratio < 1.4, (act, ratio)
