"""Tests of anatoface.skin.contours: point-to-curve constraints (across the contour, free along it)."""

from __future__ import annotations

import numpy as np
import pytest
from test_skin_model import grid  # noqa: E402

from anatoface.errors import InputError
from anatoface.mesh import adjacency, vertex_normals
from anatoface.params import FlatParams
from anatoface.skin.contours import build_contours, vertex_polylines
from anatoface.skin.correspond import ScanIndex
from anatoface.skin.fit import Level, fit_skin
from anatoface.skin.model import SkinModel


def _sheet(n=13):
    v, f = grid(n)
    v = v - v.mean(axis=0)
    row = np.flatnonzero(np.isclose(v[:, 1], 0.0))  # the contour: the middle row, x from -6 to 6
    row = row[np.argsort(v[row, 0])]
    return v, f, row


def test_force_is_across_the_contour_only():
    """The target shift of a point off the line has no component along the line or the surface normal."""
    v, f, row = _sheet()
    c = build_contours(len(v), vertex_polylines({"lip": row}), {"lip": np.array([[0.3, 2.0, 0.7]])})
    target, k = c.targets(v, vertex_normals(v, f), 1.0)
    moved = np.flatnonzero(k > 0)
    assert set(moved) <= set(row) and len(moved) == 2  # the two nodes of the closest segment
    shift = target - v
    assert np.allclose(shift[moved, 0], 0) and np.allclose(shift[moved, 2], 0)
    assert np.allclose(shift[moved, 1], 2.0)
    assert np.allclose(c.residual_mm(v, vertex_normals(v, f)), 2.0)


def test_confidence_scales_the_stiffness():
    v, f, row = _sheet()
    pts = {"lip": np.array([[0.0, 1.0, 0.0]])}
    k1 = build_contours(len(v), vertex_polylines({"lip": row}), pts).targets(v, vertex_normals(v, f), 1.0)[1]
    kh = build_contours(len(v), vertex_polylines({"lip": row}), pts,
                        weights={"lip": np.array([0.5])}).targets(v, vertex_normals(v, f), 1.0)[1]
    assert np.isclose(kh.sum(), 0.5 * k1.sum())


@pytest.mark.parametrize("kind", ["contour", "points"])
def test_flat_sheet_contour_moves_across_and_slides_along(kind):
    """A flat sheet on a flat scan: contour points 1.5 mm off its middle row and 0.5 mm along it from the
    row's vertices move the row 1.5 mm across and leave it where it was along the line; the same points as
    point landmarks (fixed vertex correspondence) would drag it along too."""
    v, f, row = _sheet()
    sv, sf = grid(31, 1.0)
    scan = ScanIndex.build(sv - sv.mean(axis=0), sf)
    m = SkinModel.from_mesh(v, f)
    on = row[2:-2:2]  # every other vertex of the row, away from the ends
    pts = v[on] + np.array([0.5, 1.5, 0.0])
    # the sheet slides over the flat scan freely (point-to-plane data); a small motion tolerance lets it get there
    p = FlatParams(levels="full", fine_schedule=(0.2,), max_iterations=300, huber_mm=5.0, tol_mm=1e-3,
                  residual_rtol=1e-9)
    if kind == "contour":
        c = build_contours(len(v), vertex_polylines({"lip": row}), {"lip": pts}, q_ref=2, adjacency=adjacency(f, len(v)))
        lvl = Level("full", m, None, m.masses / m.masses.mean(), contours=c)
    else:
        from anatoface.skin.forces import build_features

        feat = build_features(m, np.repeat(on[:, None], 3, axis=1), np.tile([1.0, 0.0, 0.0], (len(on), 1)), pts,
                              tuple(f"p{i}" for i in range(len(on))), q_ref=2)
        lvl = Level("full", m, feat, m.masses / m.masses.mean())
    x = fit_skin([lvl], scan, v, params=p).vertices
    d = x[on] - v[on]
    assert np.abs(d[:, 1] - 1.5).max() < 0.1  # across: onto the scan's contour
    assert np.abs(x[:, 2]).max() < 0.05  # on the scan's plane
    if kind == "contour":
        assert np.abs(d[:, 0]).max() < 0.1  # along: free, so nothing pulls it there
    else:
        assert d[:, 0].mean() > 0.4


def test_invalid_input():
    v, f, row = _sheet()
    poly = vertex_polylines({"lip": row})
    with pytest.raises(InputError, match="unknown contours"):
        build_contours(len(v), poly, {"lid": np.zeros((1, 3))})
    with pytest.raises(InputError, match="shape"):
        build_contours(len(v), poly, {"lip": np.zeros((2, 2))})
    with pytest.raises(InputError, match="weights"):
        build_contours(len(v), poly, {"lip": np.zeros((2, 3))}, weights={"lip": np.array([0.5, 2.0])})
    with pytest.raises(InputError, match="finite"):
        build_contours(len(v), poly, {"lip": np.full((2, 3), np.nan)})
    with pytest.raises(InputError, match="q_ref"):
        build_contours(len(v), poly, {"lip": np.zeros((2, 3))}, q_ref=2)
    with pytest.raises(InputError, match="dict"):
        build_contours(len(v), poly, [np.zeros((2, 3))])


def test_reconstruct_takes_ibug68_contours(prototype):
    """The prototype fitted to itself with its own iBUG-68 contour points stays put; contour points moved
    across the upper lip line pull the lip's vertices that way; bad contours are input errors."""
    from anatoface.pipeline import reconstruct
    from anatoface.prototype.ibug68 import ibug68_contour_points, ibug68_indices

    skin = prototype.skin
    lm = dict(zip(prototype.landmarks, prototype.landmark_positions(), strict=True))
    p = FlatParams(levels="coarse", max_iterations=4)
    ib = skin.vertices[ibug68_indices()]
    same = reconstruct((skin.vertices, skin.faces), lm, params=p, adapt_layers=False,
                       contours=ibug68_contour_points(ib))
    assert np.abs(same.vertices - skin.vertices).max() < 0.5
    pts = ibug68_contour_points(ib)
    pts["upper_lip_outer"] = pts["upper_lip_outer"] + [0.0, 2.0, 0.0]  # 2 mm up, across the lip line
    up = reconstruct((skin.vertices, skin.faces), lm, params=p, adapt_layers=False, contours=pts)
    lip = ibug68_indices()[49:54]
    rise = up.vertices[lip, 1] - same.vertices[lip, 1]
    assert rise.mean() > 0.5, rise
    assert up.report["contours"]["upper_lip_outer"]["points"] == 7
    assert same.report["contours"]["upper_lip_outer"]["across_mm"] < 0.3
    with pytest.raises(InputError, match="unknown contours"):
        reconstruct((skin.vertices, skin.faces), lm, params=p, adapt_layers=False, contours={"lip": ib[:3]})
    with pytest.raises(InputError, match="need landmarks"):
        reconstruct((skin.vertices, skin.faces), None, params=p, adapt_layers=False,
                    contours=ibug68_contour_points(ib))
    with pytest.raises(InputError, match="weights"):
        reconstruct((skin.vertices, skin.faces), lm, params=p, adapt_layers=False,
                    contours={"jaw": ib[:17]}, contour_weights={"jaw": np.full(17, 2.0)})


def test_reconstruct_file_takes_an_ibug68_files_contours(prototype, tmp_path):
    """A 68-point iBUG file gives its 12 shared points as landmarks and its lid, lip, nose-base and brow
    points as contours (not the jaw silhouette); other landmark files give none."""
    import json

    from anatoface.io import write_landmarks_csv, write_landmarks_pts, write_ply
    from anatoface.outputs import ibug68_file_contours, reconstruct_file
    from anatoface.prototype.ibug68 import ibug68_indices

    skin = prototype.skin
    scan = write_ply(tmp_path / "face.ply", skin.vertices, skin.faces)
    pts = write_landmarks_pts(tmp_path / "face.pts", skin.vertices[ibug68_indices()])
    rec = reconstruct_file(scan, pts, tmp_path / "out", units="mm", pictures=False, layers=False,
                           config={"levels": "coarse", "max_iterations": 3})
    assert len(rec.landmark_names) == 12
    got = json.loads((tmp_path / "out" / "report.json").read_text())["contours"]
    assert "jaw" not in got and "nose_bridge" not in got and len(got) == 11
    assert got["upper_lid_R"]["points"] == 4 and got["upper_lid_R"]["across_mm"] < 0.5
    csv = write_landmarks_csv(tmp_path / "lm.csv", dict(zip(prototype.landmarks, prototype.landmark_positions(),
                                                            strict=True)))
    assert ibug68_file_contours(csv, units="mm") is None
