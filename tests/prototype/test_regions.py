"""prototype.regions: the nostril linings and the neck of the prototype skin."""

import numpy as np
from scipy.spatial import cKDTree

from anatoface.mesh import openness
from anatoface.prototype import LANDMARK_NAMES
from anatoface.prototype.regions import LINING_OPENNESS, NOSE_RADIUS_MM


def test_the_nostril_linings_are_two_symmetric_pockets_inside_the_nose(prototype):
    skin, lm = prototype.skin, prototype.landmarks
    lining = prototype.nostril_lining
    assert lining.shape == (len(skin.vertices),) and lining.dtype == bool
    v = skin.vertices[lining]
    right, left = (v[:, 0] < 0).sum(), (v[:, 0] > 0).sum()
    assert right > 100 and left > 100
    assert abs(right - left) <= 0.1 * max(right, left)
    # inside the nose: behind the tip, above the upper lip, between the alae (rest frame, mm)
    tip, sub = skin.vertices[lm["pronasale"]], skin.vertices[lm["subnasale"]]
    ar, al = skin.vertices[lm["alare_R"]], skin.vertices[lm["alare_L"]]
    assert (v[:, 2] < tip[2]).all()
    assert (v[:, 1] > sub[1] - 5.0).all()
    assert (np.abs(v[:, 0]) < 0.5 * (al[0] - ar[0]) + 2.0).all()
    assert (np.linalg.norm(v - 0.5 * (ar + al), axis=1) <= NOSE_RADIUS_MM).all()
    # no landmark and no vertex of the face's outside is in it
    assert not lining[list(lm.values())].any()
    assert skin.face_region[lining].all()


def test_the_linings_are_hidden_and_their_rims_are_not(prototype):
    skin = prototype.skin
    lining = prototype.nostril_lining
    op = openness(skin.vertices, skin.faces)
    assert np.median(op[lining]) <= LINING_OPENNESS
    # the one-ring around the linings (the nostril rims) is mostly open to the scanner
    rim = np.zeros_like(lining)
    rim[skin.faces[lining[skin.faces].any(axis=1)].ravel()] = True
    rim &= ~lining
    assert rim.sum() > 20 and np.median(op[rim]) > LINING_OPENNESS


def test_the_coarse_level_maps_to_its_nearest_skin_vertices(prototype):
    near = prototype.coarse_nearest
    assert near.shape == (len(prototype.coarse.vertices),)
    cv, sv = prototype.coarse.vertices, prototype.skin.vertices
    pick = np.random.default_rng(0).choice(len(cv), 40, replace=False)
    brute = np.linalg.norm(cv[pick, None] - sv[None], axis=2).min(axis=1)
    assert np.allclose(np.linalg.norm(sv[near[pick]] - cv[pick], axis=1), brute)


def test_below_the_mandible_is_the_neck_and_the_underside_of_the_chin(prototype):
    from anatoface.prototype.regions import below_mandible

    v, lm = prototype.skin.vertices, prototype.landmarks
    below = below_mandible(v, lm)
    # every landmark but the three that span the plane lies above it (on the face)
    for n in LANDMARK_NAMES:
        if n not in ("gonion_R", "gonion_L", "gnathion"):
            assert not below[lm[n]], n
    # the lowest skin vertex (the neck's rim) is below it, the top of the head above it
    assert below[np.argmin(v[:, 1])] and not below[np.argmax(v[:, 1])]
    # it is a band of the face region: the neck, not half the face
    share = below[prototype.skin.face_region].mean()
    assert 0.1 < share < 0.4
    # mirror-symmetric like the prototype: a vertex and its mirror image agree
    mirror = cKDTree(v).query(v * [-1.0, 1.0, 1.0])[1]
    assert (below == below[mirror]).mean() > 0.99
    # it follows the skin's own landmarks: rotated and moved with the skin, it is the same set
    from scipy.spatial.transform import Rotation

    moved = Rotation.from_rotvec([0.3, -0.5, 0.2]).apply(v) * 1.1 + [10.0, -40.0, 5.0]
    assert np.array_equal(below_mandible(moved, lm), below)


def test_the_ears_are_two_symmetric_patches_beside_the_skull(prototype):
    from anatoface.prototype.regions import EAR_LATERAL_MM

    skin, lm, skull = prototype.skin, prototype.landmarks, prototype.skull
    ear = prototype.ears
    assert ear.shape == (len(skin.vertices),) and ear.dtype == bool
    v = skin.vertices[ear]
    right, left = (v[:, 0] < 0).sum(), (v[:, 0] > 0).sum()
    assert right > 100 and left > 100
    assert abs(right - left) <= 0.1 * max(right, left)
    # lateral of the skull (2 rings may reach a little in), at the height of the eyes to the jaw angles,
    # behind the cheekbones; an auricle is about 6 cm tall (Farkas 1994)
    xmax = np.abs(skull.vertices[:, 0]).max()
    assert (np.abs(v[:, 0]) > xmax + EAR_LATERAL_MM - 10.0).all()
    for side in (v[:, 0] < 0, v[:, 0] > 0):
        height = np.ptp(v[side, 1])
        assert 30.0 < height < 80.0
    assert (v[:, 2] < skin.vertices[lm["zygion_L"], 2]).all()
    assert (v[:, 1] > skin.vertices[lm["gonion_L"], 1]).all()
    assert (v[:, 1] < skin.vertices[lm["exocanthion_L"], 1] + 20.0).all()
    # no landmark, no nostril lining in it; mirror-symmetric about x = 0 (within 3 mm)
    assert not ear[list(lm.values())].any() and not (ear & prototype.nostril_lining).any()
    mirrored = v * [-1.0, 1.0, 1.0]
    assert np.percentile(cKDTree(v).query(mirrored)[0], 95) < 3.0


def test_a_template_shares_the_prototypes_ears(prototype):
    tpl = prototype.with_template(prototype.skin.vertices + [1.0, 0.0, 0.0])
    assert tpl.ears is prototype.ears
