import json

from calli.resources import data_dir, formats_dir, weights_dir


def test_package_data_is_found():
    """formats/ and weights/ ship inside the package (calli/_formats, calli/_weights)."""
    names = {p.name for p in formats_dir().glob("*.schema.json")}
    assert {"calli.strokes.v1.schema.json", "calli.trajectory.v1.schema.json"} <= names
    assert "calli.calibration.v1.schema.json" in names
    for p in formats_dir().glob("*.schema.json"):
        assert json.loads(p.read_text())["$schema"].endswith("2020-12/schema")
    assert weights_dir().is_dir()
    assert (data_dir() / "examples" / "yong.png").is_file()
