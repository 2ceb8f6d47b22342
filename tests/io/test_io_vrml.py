"""read_vrml: VRML97 scenes (transforms, DEF/USE, PROTO, switches) as one scan."""

from __future__ import annotations

import gzip

import numpy as np
import pytest
from damage import damage, read_or_refuse
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from anatoface.errors import InputError
from anatoface.io import read_scan
from anatoface.io.vrml import read_vrml
from anatoface.mesh import face_normals

HYP = settings(max_examples=60, deadline=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

QUAD = """Shape {
      appearance Appearance {
        material Material { diffuseColor 1 0 0 }
        texture ImageTexture { url [ "missing.png" "F0001_NE00WH_F3D.bmp" ] }
      }
      geometry DEF IFS IndexedFaceSet {
        ccw TRUE solid FALSE creaseAngle 1.0
        coord DEF C Coordinate { point [ 0 0 0, 100 0 0, 100 100 0, 0 100 0 # a comment inside an array
          ] }
        texCoord TextureCoordinate { point [ 0 0, 1 0, 1 1, 0 1 ] }
        coordIndex [ 0 1 2 3 -1 ]
        texCoordIndex [ 0, 1, 2, 3, -1 ]
      }
    }"""


def _wrl(path, body, header="#VRML V2.0 utf8"):
    path.write_text(f"{header}\n{body}\n")
    return path


def test_a_textured_scene_with_a_transform(tmp_path):
    """A BU-3DFE-style file: one textured shape under a Transform, a second shape re-using its points."""
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(tmp_path / "F0001_NE00WH_F3D.bmp")
    p = _wrl(tmp_path / "F0001_NE00WH_F3D.wrl", f"""
WorldInfo {{ title "F0001 \\"neutral\\" # not a comment" info [ "a, b", "c ] d" ] }}
NavigationInfo {{ type [ "EXAMINE", "ANY" ] }}
DEF Cam Viewpoint {{ position 0 0 500 orientation 0 0 1 0 }}
Transform {{
  translation 10 0 0
  rotation 0 1 0 1.5707963267948966
  scale 2 2 2
  children [
    {QUAD}
    Shape {{ geometry IndexedFaceSet {{ coord USE C coordIndex [ 0 2 1 ]
             color Color {{ color [ 1 0 0, 0 1 0, 0 0 1 ] }} colorPerVertex TRUE }} }}
  ]
}}
ROUTE Cam.bindTime TO Cam.set_bind
""")
    s = read_scan(p, units="mm")
    # rotation of 90 degrees about y takes x to -z; scale 2; then the translation
    np.testing.assert_allclose(s.vertices[:4], [[10, 0, 0], [10, 0, -200], [10, 200, -200], [10, 200, 0]], atol=1e-9)
    assert s.faces.tolist() == [[0, 1, 2], [0, 2, 3], [4, 6, 5]]  # the quad as a fan, then the second shape
    assert s.texture.name == "F0001_NE00WH_F3D.bmp"
    np.testing.assert_allclose(s.corner_uv[1], [[0, 0], [1, 1], [0, 1]])
    assert np.isnan(s.corner_uv[2]).all()  # the second shape has no texture coordinates
    np.testing.assert_allclose(s.colors[:4], np.tile([1, 0, 0], (4, 1)))  # the material's colour
    np.testing.assert_allclose(s.colors[4:7], np.eye(3))


def test_winding_follows_ccw_and_mirroring_transforms(tmp_path):
    tri = "geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0, 100 0 0, 0 100 0 ] } coordIndex [ 0 1 2 ] %s }"
    p = _wrl(tmp_path / "w.wrl", "\n".join([
        "Shape { %s }" % (tri % ""),
        "Shape { %s }" % (tri % "ccw FALSE"),
        "Transform { scale -1 1 1 children Shape { %s } }" % (tri % ""),
    ]))
    d = read_vrml(p)
    n = face_normals(d["vertices"], d["faces"])
    assert np.allclose(n[0], [0, 0, 1]) and np.allclose(n[1], [0, 0, -1])
    # mirrored: the points are reflected, and the winding turned so the face still points +z
    assert np.allclose(n[2], [0, 0, 1])


def test_def_use_switch_lod_proto_and_inline(tmp_path):
    tri = "IndexedFaceSet { coord Coordinate { point [ 0 0 0, 100 0 0, 0 100 0 ] } coordIndex [ 0 1 2 -1 ] }"
    p = _wrl(tmp_path / "g.wrl", f"""
PROTO Thing [ field SFFloat size 1 exposedField SFColor c 1 1 1 ] {{ Shape {{ geometry Box {{ size 1 1 1 }} }} }}
EXTERNPROTO Ext [ field SFFloat x ] [ "ext.wrl#Ext" ]
Thing {{ size 3 }}
Group {{ children [ DEF S Shape {{ geometry {tri} }}
                   Transform {{ translation 0 0 50 children USE S }} ] }}
Switch {{ whichChoice 1 choice [ Shape {{ geometry {tri.replace('100 0 0', '7 0 0')} }} Shape {{ geometry {tri} }} ] }}
Switch {{ whichChoice -1 choice [ Shape {{ geometry {tri} }} ] }}
LOD {{ range [ 100 ] level [ Shape {{ geometry {tri} }} Shape {{ geometry {tri} }} ] }}
Inline {{ url "other.wrl" }}
""")
    with pytest.warns(UserWarning, match="Inline node"):
        d = read_vrml(p)
    assert len(d["vertices"]) == 12 and len(d["faces"]) == 4  # S twice, the chosen switch child, LOD level 0
    np.testing.assert_allclose(d["vertices"][3:6, 2], 50)
    assert not np.isclose(d["vertices"][:, 0], 7).any()


def test_per_face_colours_indexed_colours_and_file_normals(tmp_path):
    p = _wrl(tmp_path / "c.wrl", """
Shape { geometry IndexedFaceSet {
  coord Coordinate { point [ 0 0 0, 100 0 0, 100 100 0, 0 100 0 ] }
  normal Normal { vector [ 0 0 2, 0 0 1, 0 0 1, 0 0 1 ] }
  coordIndex [ 0 1 2 -1 0 2 3 -1 ]
  color Color { color [ 1 0 0, 0 0 1 ] } colorPerVertex FALSE colorIndex [ 1 0 ] } }
Shape { geometry IndexedFaceSet {
  coord Coordinate { point [ 0 0 10, 100 0 10, 0 100 10 ] }
  normal Normal { vector [ 0 0 1, 0 0 1, 0 0 1 ] }
  coordIndex [ 0 1 2 -1 ]
  color Color { color [ 0 1 0, 1 1 1 ] } colorIndex [ 0 1 1 -1 ] } }
""")
    s = read_scan(p, units="mm")
    # per face: vertex 0 takes the colour of its first face (index 1: blue), vertex 3 of the second (red)
    np.testing.assert_allclose(s.colors[:4], [[0, 0, 1], [0, 0, 1], [0, 0, 1], [1, 0, 0]])
    np.testing.assert_allclose(s.colors[4:], [[0, 1, 0], [1, 1, 1], [1, 1, 1]])
    assert s.normals_source == "file" and np.allclose(s.normals, [0, 0, 1])


@pytest.mark.parametrize("name, compress", [("s.wrl.gz", True), ("s.wrz", True), ("s.wrl", False)])
def test_compressed_files_and_point_sets(tmp_path, name, compress):
    text = (b"#VRML V2.0 utf8\nShape { geometry PointSet { coord Coordinate { point [ 0 0 0, 100 0 0, 0 100 0, "
            b"0 0 100 ] } color Color { color [ 1 0 0, 1 0 0, 1 0 0, 1 0 0 ] } } }\n")
    p = tmp_path / name
    p.write_bytes(gzip.compress(text) if compress else text)
    s = read_scan(p, units="mm")
    assert s.faces is None and len(s.vertices) == 4 and np.allclose(s.colors, [1, 0, 0])


@pytest.mark.parametrize("body, header, match", [
    ("Separator { }", "#VRML V1.0 ascii", "VRML 1.0"),
    ("Shape { }", "solid x", "not a VRML97 file"),
    ("Group { children [ Shape { geometry IndexedFaceSet { coordIndex [ 0 1 2 ] ", "#VRML V2.0 utf8", "ends inside a node"),
    ("Shape { geometry USE Nothing }", "#VRML V2.0 utf8", "no DEF names"),
    ("Shape { geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } coordIndex [ 0 1 5 ] } }",
     "#VRML V2.0 utf8", "coordIndex of 5 for 3 points"),
    ("Shape { geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 1 0 ] } coordIndex [ 0 1 2 ] } }",
     "#VRML V2.0 utf8", "3-vectors"),
    ("Shape { geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 1 x 0 0 1 0 ] } } }", "#VRML V2.0 utf8",
     "not a number"),
    ("Viewpoint { position 0 0 10 }", "#VRML V2.0 utf8", "no IndexedFaceSet"),
    ("Shape { geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } coordIndex [ 0 1 2 ] "
     "texCoord TextureCoordinate { point [ 0 0 1 1 ] } texCoordIndex [ 0 1 ] } }", "#VRML V2.0 utf8",
     "texCoordIndex whose polygons"),
])
def test_bad_files_give_one_clear_error(tmp_path, body, header, match):
    p = _wrl(tmp_path / "bad.wrl", body, header=header)
    with pytest.raises(InputError, match=match):
        read_scan(p)


@pytest.mark.filterwarnings("ignore::anatoface.io.UnitsWarning", "ignore::anatoface.io.ScanWarning")
@given(st.data())
@HYP
def test_damaged_vrml_gives_an_input_error_or_a_scan(tmp_path, data):
    body = f"DEF T Transform {{ translation 1 2 3 children [ {QUAD} ] }}\nTransform {{ children USE T }}"
    p = _wrl(tmp_path / "d.wrl", body)
    p.write_bytes(damage(data, p.read_bytes(), b"{}[]#\",-0123 .eEx\n"))
    read_or_refuse(p)


def test_deep_nesting_and_self_reference_are_refused(tmp_path):
    deep = "Group { children [ " * 300 + "] }" * 300
    with pytest.raises(InputError, match="nested more than"):
        read_scan(_wrl(tmp_path / "deep.wrl", deep))
    # a group that lists itself (USE of a DEF inside its own body)
    loop = ("DEF G Group { children [ Shape { geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 100 0 0 "
            "0 100 0 ] } coordIndex [ 0 1 2 ] } } USE G ] }")
    with pytest.raises(InputError, match="contains itself"):
        read_scan(_wrl(tmp_path / "loop.wrl", loop))


def test_comments_with_brackets_and_quotes_inside_numeric_arrays(tmp_path):
    p = _wrl(tmp_path / "c.wrl", """Shape { geometry IndexedFaceSet {
  coord Coordinate { point [ 0 0 0,  # the "origin" [see below] {x}
                             100 0 0, 0 100 0 ] }
  coordIndex [ 0 1 2 -1 # one triangle ]
  ] } }""")
    d = read_vrml(p)
    np.testing.assert_allclose(d["vertices"], [[0, 0, 0], [100, 0, 0], [0, 100, 0]])
    assert d["faces"].tolist() == [[0, 1, 2]]


X3D = """<?xml version="1.0" encoding="UTF-8"?>
<!DOCTYPE X3D PUBLIC "ISO//Web3D//DTD X3D 3.3//EN" "https://www.web3d.org/specifications/x3d-3.3.dtd">
<X3D profile="Interchange" version="3.3" xmlns:xsd="http://www.w3.org/2001/XMLSchema-instance">
  <head><meta name="generator" content="scanner"/></head>
  <Scene>
    <!-- the VRML scene of test_a_textured_scene_with_a_transform, in X3D's XML encoding -->
    <Transform translation="10 0 0" rotation="0 1 0 1.5707963267948966" scale="2 2 2">
      <Shape>
        <Appearance><Material diffuseColor="1 0 0"/>
          <ImageTexture url='"missing.png" "F0001_NE00WH_F3D.bmp"'/></Appearance>
        <IndexedFaceSet DEF="IFS" ccw="true" solid="false" creaseAngle="1.0" coordIndex="0 1 2 3 -1"
                        texCoordIndex="0, 1, 2, 3, -1">
          <Coordinate DEF="C" point="0 0 0, 100 0 0, 100 100 0, 0 100 0"/>
          <TextureCoordinate point="0 0, 1 0, 1 1, 0 1"/>
        </IndexedFaceSet>
      </Shape>
      <Shape>
        <IndexedFaceSet coordIndex="0 2 1" colorPerVertex="true">
          <Coordinate USE="C"/><Color color="1 0 0, 0 1 0, 0 0 1"/>
        </IndexedFaceSet>
      </Shape>
    </Transform>
  </Scene>
</X3D>
"""


def test_x3d_xml_reads_as_the_same_scene_in_vrml(tmp_path):
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(tmp_path / "F0001_NE00WH_F3D.bmp")
    (tmp_path / "a.x3d").write_text(X3D)
    _wrl(tmp_path / "a.wrl", f"""Transform {{ translation 10 0 0 rotation 0 1 0 1.5707963267948966 scale 2 2 2
  children [ {QUAD}
    Shape {{ geometry IndexedFaceSet {{ coord USE C coordIndex [ 0 2 1 ]
             color Color {{ color [ 1 0 0, 0 1 0, 0 0 1 ] }} colorPerVertex TRUE }} }} ] }}""")
    x, w = read_scan(tmp_path / "a.x3d", units="mm"), read_scan(tmp_path / "a.wrl", units="mm")
    for name in ("vertices", "faces", "uv", "corner_uv", "colors", "normals"):
        np.testing.assert_array_equal(getattr(x, name), getattr(w, name), err_msg=name)
    assert x.texture == w.texture


def test_x3d_indexed_triangle_sets_and_use(tmp_path):
    (tmp_path / "t.x3d").write_bytes(gzip.compress(b"""<X3D><Scene>
      <Shape DEF="S"><IndexedTriangleSet index="0 1 2 2 1 3">
        <Coordinate point="0 0 0 100 0 0 0 100 0 100 100 0"/></IndexedTriangleSet></Shape>
      <Transform translation="0 0 40"><Shape USE="S"/></Transform></Scene></X3D>"""))
    (tmp_path / "t.x3d").rename(tmp_path / "t.x3dz")
    s = read_scan(tmp_path / "t.x3dz", units="mm")
    assert s.faces.tolist() == [[0, 1, 2], [2, 1, 3], [4, 5, 6], [6, 5, 7]]
    np.testing.assert_allclose(s.vertices[4:, 2], 40)


@pytest.mark.parametrize("text, match", [
    ("<X3D><Scene><Shape>", "not a readable X3D file"),
    ("<html><body/></html>", "not an X3D document"),
    ("<X3D><head/></X3D>", "without a <Scene>"),
    ("<X3D><Scene><Shape USE='S'/></Scene></X3D>", "no DEF names"),
    ("<X3D><Scene><Shape><IndexedTriangleSet index='0 1'><Coordinate point='0 0 0 1 0 0'/>"
     "</IndexedTriangleSet></Shape></Scene></X3D>", "not whole triangles"),
    ("<X3D><Scene><Shape><IndexedFaceSet coordIndex='0 1 2'><Coordinate point='0 0 0 1 0 0 0 1 x'/>"
     "</IndexedFaceSet></Shape></Scene></X3D>", "is not a list of numbers"),
    ("<X3D><Scene><Viewpoint/></Scene></X3D>", "no IndexedFaceSet"),
])
def test_bad_x3d_files(tmp_path, text, match):
    p = tmp_path / "bad.x3d"
    p.write_text(text)
    with pytest.raises(InputError, match=match):
        read_scan(p)


@pytest.mark.filterwarnings("ignore::anatoface.io.UnitsWarning", "ignore::anatoface.io.ScanWarning")
@given(st.data())
@HYP
def test_damaged_x3d_gives_an_input_error_or_a_scan(tmp_path, data):
    p = tmp_path / "d.x3d"
    p.write_bytes(damage(data, X3D.encode(), b"<>/=\"' -0123.,eE\n"))
    read_or_refuse(p)
