import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calli import formats as F
from calli.errors import FormatError, InputError, VersionError


def _doc(path):
    return json.loads(path.read_text())


@pytest.mark.parametrize(
    "name",
    [
        "strokes.v1.json",
        "trajectory.v1.json",
        "calibration.v1.json",
        "strokes.v2.json",
        "trajectory.v2.json",
    ],
)
def test_examples_validate_and_round_trip(name):
    from conftest import EXAMPLES

    obj = F.load(EXAMPLES / name)
    doc = F.to_dict(obj)
    again = F.to_dict(F.loads(F.dumps(obj)))
    assert doc == again  # read → write → read is idempotent
    assert doc["format"] == obj.format


def test_strokes_example_content(strokes_example):
    s = F.load_as(strokes_example, F.Strokes)
    assert s.canvas == F.Canvas(256, 256)
    assert len(s.strokes) == 5
    mask = F.decode_glyph(s.glyph_png)
    assert mask.shape == (256, 256) and 0.05 < mask.mean() < 0.3


def _bad(doc, name="x.json"):
    with pytest.raises(FormatError) as e:
        F.loads(json.dumps(doc, allow_nan=True), name)
    return str(e.value)


def test_negative_width_names_path(strokes_example):
    doc = _doc(strokes_example)
    doc["strokes"][3]["segments"][0]["w1"] = -1
    assert _bad(doc) == "x.json: strokes[3].segments[0].w1: must be >= 0"


@pytest.mark.parametrize(
    "field, value, says",
    [
        ("w0", -0.5, "w0: must be >= 0"),
        ("p1", [3.0, True], "p1[1]: must be of type number"),
        ("p2", [3.0], "p2: has 1 items, at least 2 allowed"),
        ("w1", "4", "w1: must be of type number"),
        ("p0", [1e5, 2.0], "p0[0]: must be <= 16384"),
    ],
)
def test_a_bad_later_segment_is_named(strokes_example, field, value, says):
    # the segments are checked all at once; whatever fails there goes to the schema for its words
    doc = _doc(strokes_example)
    n = next(i for i, st in enumerate(doc["strokes"]) if len(st["segments"]) > 1)
    last = len(doc["strokes"][n]["segments"]) - 1
    doc["strokes"][n]["segments"][last][field] = value
    assert f"strokes[{n}].segments[{last}].{says}" in _bad(doc)
    del doc["strokes"][n]["segments"][last][field]
    assert f"strokes[{n}].segments[{last}]: missing required field {field!r}" in _bad(doc)


def test_a_bad_later_stroke_is_named(strokes_example):
    doc = _doc(strokes_example)
    doc["strokes"][-1]["segments"] = []
    n = len(doc["strokes"]) - 1
    assert f"strokes[{n}].segments: has 0 items, at least 1 allowed" in _bad(doc)
    doc = _doc(strokes_example)
    doc["strokes"][-1]["glyph"] = -2
    assert f"strokes[{n}].glyph: must be >= 0" in _bad(doc)


def test_extra_keys_on_a_later_stroke_are_read_in_full(strokes_example):
    # the schema allows more keys on a stroke or segment; what they hold is still checked
    doc = _doc(strokes_example)
    n = len(doc["strokes"]) - 1
    doc["strokes"][n]["note"] = {"pressure": [0.5, math.inf]}
    assert f"strokes[{n}].note.pressure[1]" in _bad(doc)
    doc["strokes"][n]["note"] = {"pressure": [0.5, 0.7]}
    doc["strokes"][n]["segments"][-1]["ink"] = "wet"
    back = F.loads(json.dumps(doc), "x.json")
    assert len(back.strokes) == len(doc["strokes"])


def test_nan_coordinate_names_path(strokes_example):
    doc = _doc(strokes_example)
    doc["strokes"][1]["segments"][2]["p1"][0] = math.nan
    msg = _bad(doc)
    assert "strokes[1].segments[2].p1[0]" in msg and "finite" in msg


def test_absurd_canvas_states_limit(strokes_example):
    doc = _doc(strokes_example)
    doc["canvas"]["width"] = 10**6
    assert _bad(doc) == "x.json: canvas.width: must be <= 16384 (the limit calli accepts)"


@pytest.mark.parametrize("value", [1e300, -1e6, 16385])
def test_coordinate_beyond_canvas_cap_refused(strokes_example, trajectory_example, value):
    doc = _doc(strokes_example)
    doc["strokes"][0]["segments"][0]["p2"][1] = value
    assert "strokes[0].segments[0].p2[1]: must be" in _bad(doc)
    assert "limit calli accepts" in _bad(doc)
    doc = _doc(trajectory_example)
    doc["strokes"][0]["points"][0][0] = value
    assert "strokes[0].points[0][0]: must be" in _bad(doc)


def test_v1_files_upgrade_to_v2(strokes_example, trajectory_example):
    """The frozen v1 examples are single glyphs in v2: same strokes, no page."""
    for path in (strokes_example, trajectory_example):
        old = _doc(path)
        assert old["version"] == 1
        obj = F.load(path)
        assert obj.page is None
        new = F.to_dict(obj)
        assert new["version"] == 2 and "page" not in new
        assert len(new["strokes"]) == len(old["strokes"])
        assert all("glyph" not in st for st in new["strokes"])


def _page_doc(strokes_example):
    doc = _doc(strokes_example)
    doc["version"] = 2
    w, h = doc["canvas"]["width"], doc["canvas"]["height"]
    doc["page"] = {
        "width_mm": 60.0,
        "height_mm": 60.0 * h / w,
        "glyphs": [
            {"char": "永", "box": [0, 0, w / 2, h]},
            {"char": None, "box": [w / 2, 0, w, h]},
        ],
    }
    for i, stroke in enumerate(doc["strokes"]):
        stroke["glyph"] = 0 if i < 3 else 1
    return doc


def test_page_examples(strokes_example):
    from conftest import EXAMPLES

    page = F.load_as(EXAMPLES / "strokes.v2.json", F.Strokes)
    traj = F.load_as(EXAMPLES / "trajectory.v2.json", F.Trajectory)
    assert [g.char for g in page.page.glyphs] == ["永", "字"] == [g.char for g in traj.page.glyphs]
    assert page.canvas.width_px / page.page.width_mm == pytest.approx(256 / 24)
    assert sorted({s.glyph for s in page.strokes}) == [0, 1]
    assert len(traj.glyph_of) == len(traj.strokes) and set(traj.glyph_of) == {0, 1}


def test_page_round_trips(strokes_example):
    obj = F.loads(json.dumps(_page_doc(strokes_example)))
    assert obj.page.width_mm == 60.0 and [g.char for g in obj.page.glyphs] == ["永", None]
    assert [s.glyph for s in obj.strokes] == [0, 0, 0, 1, 1]
    assert F.to_dict(F.loads(F.dumps(obj))) == F.to_dict(obj)


def test_page_stroke_glyph_checked(strokes_example):
    doc = _page_doc(strokes_example)
    doc["strokes"][4]["glyph"] = 2
    assert _bad(doc) == "x.json: strokes[4].glyph: the page has 2 glyphs"
    del doc["strokes"][4]["glyph"]
    assert _bad(doc) == "x.json: strokes[4]: a page's strokes each name their glyph"
    doc = _page_doc(strokes_example)
    del doc["page"]
    assert "only on a page" in _bad(doc)


@pytest.mark.parametrize("version", [1, 2])
def test_provenance_coverage_and_fallback_round_trip(strokes_example, version):
    doc = _doc(strokes_example)
    doc["version"] = version
    doc["provenance"]["ink_coverage"] = 0.9731
    doc["provenance"]["fallback"] = "reference: low confidence 0.71"
    obj = F.loads(json.dumps(doc))
    assert obj.provenance.ink_coverage == 0.9731
    assert obj.provenance.fallback == "reference: low confidence 0.71"
    again = F.loads(F.dumps(obj)).provenance
    assert (again.ink_coverage, again.fallback) == (0.9731, "reference: low confidence 0.71")
    doc["provenance"]["ink_coverage"] = 1.5
    assert "provenance.ink_coverage: must be <= 1" in _bad(doc)


def test_missing_field(strokes_example):
    doc = _doc(strokes_example)
    del doc["strokes"][0]["segments"][0]["p2"]
    assert "strokes[0].segments[0]: missing required field 'p2'" in _bad(doc)


def test_wrong_type(strokes_example):
    doc = _doc(strokes_example)
    doc["strokes"][0]["segments"][0]["w0"] = "wide"
    assert "strokes[0].segments[0].w0: must be of type number" in _bad(doc)


def test_future_version_refused(strokes_example):
    doc = _doc(strokes_example)
    doc["version"] = 3
    with pytest.raises(VersionError, match="newer calli.*reads up to v2"):
        F.loads(json.dumps(doc))


def test_other_format_refused():
    assert "not a calli file" in _bad({"format": "geojson", "version": 1})
    assert "not a calli file" in _bad([1, 2, 3])


@pytest.mark.parametrize(
    ("data", "needle"),
    [(b"", "empty"), (b"   \n", "empty"), (b"{not json", "not JSON"), (b"\xff\xfe", "UTF-8")],
)
def test_unparseable(data, needle):
    with pytest.raises(InputError, match=needle):
        F.loads(data, "f")


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        F.load(tmp_path / "nope.json")


def test_load_as_wrong_kind(calibration_example):
    with pytest.raises(InputError, match="is a calli.calibration file, expected calli.strokes"):
        F.load_as(calibration_example, F.Strokes)


def test_unknown_keys_survive(strokes_example):
    doc = _doc(strokes_example)
    doc["x-notes"] = {"by": "me"}
    doc["strokes"][0]["extra"] = 1  # allowed by the schema; not kept at stroke level
    obj = F.loads(json.dumps(doc))
    assert F.to_dict(obj)["x-notes"] == {"by": "me"}


def test_upgrade_registry_mechanism(monkeypatch, strokes_example):
    """A frozen v1 fixture read as if calli wrote v2: the one-step upgrade runs first."""
    monkeypatch.setitem(F.CURRENT, F.STROKES, 2)

    def v1_to_v2(doc):
        doc = dict(doc, version=2)
        doc["upgraded"] = True
        return doc

    monkeypatch.setitem(F.UPGRADES, (F.STROKES, 1), v1_to_v2)
    doc = F.upgrade(_doc(strokes_example))
    assert doc["version"] == 2 and doc["upgraded"]


def test_upgrade_missing_step_is_clear(monkeypatch, strokes_example):
    monkeypatch.setitem(F.CURRENT, F.STROKES, 3)
    monkeypatch.setitem(F.UPGRADES, (F.STROKES, 1), lambda d: dict(d, version=2))
    with pytest.raises(VersionError, match="no upgrade to v3"):
        F.upgrade(_doc(strokes_example))


def test_calibration_knots_must_increase(calibration_example):
    doc = _doc(calibration_example)
    doc["width_to_z"]["knots"] = [[0, -4], [3, -6], [2, -7]]
    with pytest.raises(FormatError, match="width_to_z.knots: knot widths must increase"):
        F.loads(json.dumps(doc))


def test_width_to_z_interpolates_and_clamps(calibration_example):
    cal = F.load_as(calibration_example, F.Calibration)
    wz = cal.width_to_z
    assert wz.z_mm(0.0) == pytest.approx(-4.0)
    assert wz.z_mm(1.5) == pytest.approx(-5.25)
    assert wz.z_mm(100.0) == pytest.approx(-9.0)  # clamped to the domain
    xy = cal.page_to_robot_xy(np.array([[0.0, 0.0], [10.0, 0.0]]))
    assert xy.tolist() == [[290.0, 40.0], [290.0, 30.0]]


def test_glyph_png_round_trip():
    rng = np.random.default_rng(0)
    mask = rng.random((37, 53)) > 0.7
    assert (F.decode_glyph(F.encode_glyph(mask)) == mask).all()


_coord = st.floats(-1000, 1000, allow_nan=False)
_width = st.floats(0, 100, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.lists(
            st.tuples(_coord, _coord, _coord, _coord, _coord, _coord, _width, _width),
            min_size=1,
            max_size=4,
        ),
        max_size=5,
    )
)
def test_strokes_round_trip_property(raw):
    strokes = tuple(
        F.Stroke(
            tuple(F.Segment((a, b), (c, d), (e, f), w0, w1) for a, b, c, d, e, f, w0, w1 in st_)
        )
        for st_ in raw
    )
    obj = F.Strokes(F.Canvas(300, 200), strokes)
    once = F.to_dict(obj)
    assert F.to_dict(F.loads(F.dumps(obj))) == once
