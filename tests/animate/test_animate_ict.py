"""Plausibility against data nobody here wrote: the ICT-FaceKit expression shapes.

On the prototype (authored skull and muscles), the muscle-driven displacement of
smile, brow raise, lip-corner depressor and jaw drop correlates with the ICT shape
(cosine of stacked per-vertex displacements over the face region) at the activation
level that best matches the ICT amplitude. Slow: builds the full prototype head.
"""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.animate import Animator, activations_from_aus, facs_table, resolve_controls

pytestmark = pytest.mark.slow

CASES = [
    ({"AU12": 1.0}, ("mouthSmile_L", "mouthSmile_R")),
    ({"AU1": 1.0, "AU2": 1.0}, ("browInnerUp_L", "browInnerUp_R", "browOuterUp_L", "browOuterUp_R")),
    ({"AU15": 1.0}, ("mouthFrown_L", "mouthFrown_R")),
    ({"AU27": 1.0}, ("jawOpen",)),
]


@pytest.fixture(scope="module")
def proto_animator(prototype):
    sk = prototype.skull
    return Animator(prototype.skin.vertices, prototype.skin.faces, prototype.muscles, sk.vertices, sk.faces)


@pytest.fixture(scope="module")
def ict_shapes(data_dir):
    from anatoface import assets

    z = np.load(assets.fetch("ict/ict_expression_shapes.npz"))
    return [str(s) for s in z["names"]], z["deltas"]


def test_facs_table_names_exist_in_prototype(proto_animator):
    controls = set(proto_animator.controls)
    missing = set()
    for row in facs_table()["au"].values():
        for name in row["muscles"]:
            if name not in controls:
                missing.add(name)
    assert not missing, missing


@pytest.mark.parametrize("aus, ict_names", CASES, ids=["AU12", "AU1+2", "AU15", "jaw"])
def test_expression_matches_ict_shape(proto_animator, ict_shapes, prototype, aus, ict_names):
    names, deltas = ict_shapes
    a = proto_animator
    n = a.n_vertices
    target = sum(deltas[names.index(k), :n].astype(np.float64) for k in ict_names) * 10.0
    face = prototype.skin.face_region
    t_rms = np.sqrt((target[face] ** 2).sum(axis=1).mean())
    full = resolve_controls(activations_from_aus(aus), a.controls)
    x = a.rest.copy()
    res = []
    for lv in (0.25, 0.5, 0.75, 1.0):
        x = a.solve({k: v * lv for k, v in full.items()}, start=x).vertices
        d = x - a.rest
        cos = d[face].ravel() @ target[face].ravel() / np.linalg.norm(d[face]) / np.linalg.norm(target[face])
        rms = np.sqrt((d[face] ** 2).sum(axis=1).mean())
        res.append((abs(rms - t_rms), cos))
    _, cos = min(res)
    assert cos >= 0.6, res


def test_real_skull_not_penetrated(proto_animator, prototype):
    from anatoface.animate import preset
    from anatoface.animate.geometry import _closest_on_mesh
    from anatoface.mesh import face_areas, flipped_faces

    a = proto_animator
    sk = prototype.skull
    _, d0 = _closest_on_mesh(sk.vertices, sk.faces, a.rest)
    real = face_areas(a.rest, a.faces) > 0.01
    # presets without the jaw (the skull mesh here is the closed-jaw skull); disgust is
    # left out: its nose-wing pull slides skin onto the nasal aperture (known gap)
    for name in ("happiness", "sadness", "anger"):
        act = resolve_controls(preset(name), a.controls)
        x = a.pose(act)
        _, d = _closest_on_mesh(sk.vertices, sk.faces, x)
        deep = d0 >= 2.0
        assert (d[deep] >= 0.5).all(), (name, np.sort(d[deep])[:5])
        # happiness: 6 (a mouth-corner pair from AU12, two eye-corner pairs from AU6); the
        # target of issue #4 is 0, see test_animate_symmetry.py
        assert flipped_faces(a.rest, x, a.faces)[real].sum() <= 6, name
