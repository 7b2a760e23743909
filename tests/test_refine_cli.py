"""`calli refine` start-up: no pydantic, jsonschema or rich on a plain call, and the option
values typer would give (calli.cli._base._plain_values_without_pydantic)."""

from __future__ import annotations

import subprocess
import sys

import pytest
import typer.main

from calli.cli import app


def _params():
    def walk(cmd):
        for p in cmd.params:
            if hasattr(p, "type_descriptor"):
                yield p
        for sub in getattr(cmd, "commands", {}).values():
            yield from walk(sub)

    return list(walk(typer.main.get_command(app)))


VALUES = ["0", "5", "-3", "007", "1.5", "-0.25", "1e3", "abc", "", " 5", "5.", "99999", 3, 2.5]


def test_plain_values_are_what_typer_gives():
    """Every option of every command, on values good and bad: the same value, or the same
    error, as typer's own pydantic coercion."""
    from typer import core

    checked = 0
    for p in _params():
        ours = p.get_runtime_param()
        theirs = core.build_runtime_param(p.type_descriptor)
        assert "Plain" in repr(ours)  # calli.cli._base's, not typer's
        for v in [*VALUES, p.default]:
            results = []
            for rt in (ours, theirs):
                try:
                    results.append(("ok", rt.coerce(v, param=p, ctx=None)))
                except typer.BadParameter as e:
                    results.append(("error", e.format_message()))
                except Exception as e:
                    results.append(("raised", type(e).__name__))
            assert results[0] == results[1], (p.name, v, results)
            assert type(results[0][1]) is type(results[1][1])
            checked += 1
    assert checked > 500


@pytest.mark.parametrize("tool", ["brush", "marker"])
def test_refine_imports_no_pydantic_jsonschema_or_rich(tmp_path, tool):
    from calli.formats import dumps
    from calli.refine.env import synthetic_glyphs

    src = tmp_path / "g.json"
    src.write_text(dumps(synthetic_glyphs(1, seed=3)[0]))
    code = (
        "import sys\n"
        "from calli.cli import main\n"
        f"sys.argv = ['calli', 'refine', {str(src)!r}, '-o', {str(tmp_path / 't.json')!r},"
        f" '--tool', {tool!r}]\n"
        "try:\n    main()\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
        "heavy = [m for m in ('pydantic', 'jsonschema', 'rich', 'torch', 'gymnasium')"
        " if m in sys.modules]\n"
        "print(heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stderr
    assert (tmp_path / "t.json").stat().st_size > 100
