"""G-code for GRBL pen plotters.

The pen is driven either by the Z axis (``pen="z"``: a servo or a real Z) or by the spindle
commands M3 S<value> / M5 (``pen="servo"``), each followed by a dwell so the pen settles.
Strokes are written in their order and direction: never sorted, merged or reversed, since that
would destroy a calligraphy stroke. GRBL's Y usually points up, page Y points down: by default
the page is flipped about its height so the drawing is not mirrored.

Pen heights come from a plotter profile (:data:`PLOTTERS`), never from a robot calibration:
a Dobot's z (say −30 mm at the paper) means nothing to a plotter whose pen touches at Z0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calli.plan import Drawing


@dataclass(frozen=True)
class GcodeSettings:
    pen: str = "z"  # "z" or "servo"
    z_up_mm: float = 5.0
    z_down_mm: float = 0.0
    servo_up: int = 0  # S value for pen up (M3 S0 ≈ M5 on most servo builds)
    servo_down: int = 1000
    dwell_s: float = 0.15
    draw_mm_min: float = 1500.0
    travel_mm_min: float = 4000.0
    z_mm_min: float = 600.0
    flip_y: bool = True  # machine Y up: y_machine = page_height - y_page
    width_to_z: object | None = None  # a calli.formats.WidthToZ: z varies with stroke width


#: Plotter profiles by name: the pen axis and its heights for common GRBL builds.
PLOTTERS: dict[str, GcodeSettings] = {
    "grbl-z": GcodeSettings(pen="z", z_up_mm=5.0, z_down_mm=0.0),
    "grbl-servo": GcodeSettings(pen="servo"),
}


def plotter(name: str) -> GcodeSettings:
    """The profile called ``name`` (see :data:`PLOTTERS`)."""
    from calli.errors import InputError

    try:
        return PLOTTERS[name]
    except KeyError:
        known = ", ".join(PLOTTERS)
        raise InputError(f"unknown plotter {name!r}; choose one of {known}") from None


def to_gcode(drawing: Drawing, settings: GcodeSettings = GcodeSettings()) -> str:
    s = settings
    if s.pen not in ("z", "servo"):
        raise ValueError(f"pen must be 'z' or 'servo', not {s.pen!r}")
    height = drawing.at_mm[1] + drawing.extent_mm[1]

    def xy(p) -> str:
        y = height - p[1] if s.flip_y else p[1]
        return f"X{p[0]:.3f} Y{y:.3f}"

    def up() -> list[str]:
        if s.pen == "z":
            return [f"G0 Z{s.z_up_mm:.3f}"]
        return [f"M3 S{s.servo_up}", f"G4 P{s.dwell_s:.2f}"]

    def down(z: float) -> list[str]:
        if s.pen == "z":
            return [f"G1 Z{z:.3f} F{s.z_mm_min:.0f}"]
        return [f"M3 S{s.servo_down}", f"G4 P{s.dwell_s:.2f}"]

    lines = [
        f"; calli G-code: {len(drawing.strokes)} strokes from {drawing.source}",
        f"; drawing {drawing.extent_mm[0]:.1f} x {drawing.extent_mm[1]:.1f} mm, pen by {s.pen}",
        "G21 ; millimetres",
        "G90 ; absolute",
        "G17",
        *up(),
    ]
    for i, st in enumerate(drawing.strokes):
        zs = (
            s.width_to_z.z_mm(st.width_mm)
            if (s.width_to_z is not None and s.pen == "z")
            else np.full(len(st.xy_mm), s.z_down_mm)
        )
        lines.append(f"; stroke {i + 1}")
        lines.append(f"G0 {xy(st.xy_mm[0])} F{s.travel_mm_min:.0f}")
        lines += down(float(zs[0]))
        lines.append(f"G1 F{s.draw_mm_min:.0f}")
        for p, z in zip(st.xy_mm[1:], zs[1:], strict=True):
            zpart = f" Z{z:.3f}" if s.width_to_z is not None and s.pen == "z" else ""
            lines.append(f"G1 {xy(p)}{zpart}")
        lines += up()
    lines += ["G0 X0 Y0", "M5", "M2"]
    return "\n".join(lines) + "\n"
