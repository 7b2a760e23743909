"""calli.formats.regular, the check without JSON Schema: it may say "not sure" of a good file
(the schema then runs), never "regular" of a file the schema refuses."""

import copy
import json

import pytest
from conftest import EXAMPLES

from calli import formats as F
from calli.errors import FormatError
from calli.formats import regular as R
from calli.formats.schema import _validator

ODD = [None, True, False, "x", "", -1, 0, 0.5, 2, -20000, 20000, 1.5e9, 10**400, [], {}, [1, 2]]


def _paths(obj, path=()):
    yield path
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:3]):  # the first few items of a list are enough
            yield from _paths(v, (*path, i))


def _set(doc, path, value, delete=False):
    out = copy.deepcopy(doc)
    node = out
    for p in path[:-1]:
        node = node[p]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


def _schema_ok(doc) -> bool:
    return not list(_validator(doc["format"], doc["version"]).iter_errors(doc))


def _mutants(doc):
    for path in list(_paths(doc))[1:]:
        for v in ODD:
            yield _set(doc, path, v)
        if isinstance(path[-1], str):
            yield _set(doc, path, None, delete=True)


def _small(doc: dict) -> dict:
    """The example cut to a few strokes of a few items each, for speed."""
    out = copy.deepcopy(doc)
    out["strokes"] = out["strokes"][:2]
    for st in out["strokes"]:
        for k in ("segments", "points"):
            if k in st:
                st[k] = st[k][:2]
    if "glyph" in out:
        out["glyph"]["data"] = out["glyph"]["data"][:8]
    return out


def _examples():
    strokes = json.loads((EXAMPLES / "strokes.v2.json").read_text())
    traj = json.loads((EXAMPLES / "trajectory.v2.json").read_text())
    single = {k: v for k, v in strokes.items() if k != "page"}
    single["strokes"] = [{"segments": st["segments"]} for st in single["strokes"]]
    traj["provenance"] = {"method": "m", "weights": None, "source": None, "ink_coverage": 0.5}
    traj["glyph"] = strokes["glyph"]
    return {"strokes page": strokes, "strokes": single, "trajectory": traj}


@pytest.mark.parametrize("name", ["strokes page", "strokes", "trajectory"])
def test_examples_are_regular(name):
    doc = _examples()[name]
    assert _schema_ok(doc)
    assert R.regular(doc, doc["format"], doc["version"])


@pytest.mark.parametrize("name", ["strokes page", "strokes", "trajectory"])
def test_never_regular_where_the_schema_refuses(name):
    doc = _small(_examples()[name])
    assert R.regular(doc, doc["format"], doc["version"])
    refused = 0
    for m in _mutants(doc):
        if not isinstance(m.get("version"), int) or m.get("format") != doc["format"]:
            continue
        if m["version"] != doc["version"]:
            assert not R.regular(m, doc["format"], doc["version"])
            continue
        ok = _schema_ok(m)
        refused += not ok
        if R.regular(m, m["format"], m["version"]):
            assert ok, m
    assert refused > 100  # the mutations do break the schema


def test_errors_still_name_the_field():
    doc = _examples()["trajectory"]
    doc["strokes"][1]["points"][3][2] = -1.0
    with pytest.raises(FormatError, match=r"strokes\[1\]\.points\[3\]\[2\]: must be >= 0"):
        F.loads(json.dumps(doc))
    doc = _examples()["trajectory"]
    doc["tool"]["name"] = "pencil"
    with pytest.raises(FormatError, match=r"tool\.name: must be one of"):
        F.loads(json.dumps(doc))


def test_a_refine_round_trip_needs_no_jsonschema(tmp_path):
    """Reading strokes and writing a trajectory, as `calli refine` does, imports no
    jsonschema (nor pydantic: see calli.cli._base)."""
    import subprocess
    import sys

    code = (
        "import sys, json\n"
        "from calli import formats as F\n"
        f"s = F.load({str(EXAMPLES / 'strokes.v2.json')!r})\n"
        f"t = F.loads(open({str(EXAMPLES / 'trajectory.v2.json')!r}).read())\n"
        "F.dumps(s); F.dumps(t)\n"
        "print('jsonschema' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_non_finite_numbers_outside_the_fast_checks_are_named():
    """The poses' non-finite walk is cut to one pose only when the strokes hold nothing else."""
    import math

    doc = _examples()["trajectory"]
    n = len(doc["strokes"]) - 1
    doc["strokes"][n]["note"] = [0.5, math.inf]
    with pytest.raises(FormatError, match=rf"strokes\[{n}\]\.note\[1\]: must be a finite"):
        F.loads(json.dumps(doc))
    doc = _examples()["trajectory"]
    doc["tool"]["params"]["r_max"] = math.nan
    with pytest.raises(FormatError, match=r"tool\.params\.r_max: must be a finite"):
        F.loads(json.dumps(doc))
    doc = _examples()["trajectory"]
    doc["strokes"][n]["points"][-1][0] = math.inf
    with pytest.raises(FormatError, match=rf"strokes\[{n}\]\.points\[\d+\]\[0\]"):
        F.loads(json.dumps(doc))
