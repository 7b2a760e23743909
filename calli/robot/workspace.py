"""Where the Magician's pen can go: its arm geometry, inverse/forward kinematics and limits.

Shared by the emulator (which refuses what the arm would refuse) and by the writer's pre-flight
checks (which refuse it before a single byte is sent), so the two can never disagree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Point = tuple[float, float, float]  # x_mm, y_mm, z_mm
Joints = tuple[float, float, float, float]  # j1..j4 in degrees

ALARM_OUT_OF_WORKSPACE = 0x11
ALARM_JOINT_LIMIT = 0x12


@dataclass(frozen=True)
class Workspace:
    """Geometry and limits of the Magician, shared by the emulator and by pre-flight checks.

    Figures are secondary sources (magician_ros2, pydobotlab); ``tool_offset_mm`` is the
    horizontal distance from the forearm tip to the pen, an assumption to calibrate. Joint
    convention: j2 is the rear arm's tilt from vertical, j3 the forearm's tilt below horizontal,
    r = j1 + j4, and the Cartesian origin sits at the shoulder.
    """

    rear_arm_mm: float = 135.0
    forearm_mm: float = 147.0
    tool_offset_mm: float = 60.0
    radius_min_mm: float = 80.0
    radius_max_mm: float = 320.0
    z_min_mm: float = -90.0
    z_max_mm: float = 150.0
    j1_limits_deg: tuple[float, float] = (-125.0, 125.0)
    j2_limits_deg: tuple[float, float] = (-5.0, 90.0)
    j3_limits_deg: tuple[float, float] = (-15.0, 60.0)
    j4_limits_deg: tuple[float, float] = (-150.0, 150.0)

    def inverse(self, x_mm: float, y_mm: float, z_mm: float, r_deg: float = 0.0) -> Joints | None:
        """Joint angles (elbow up) that put the pen at the point; None if the arms cannot."""
        l1, l2 = self.rear_arm_mm, self.forearm_mm
        j1 = math.atan2(y_mm, x_mm)
        wr, wz = math.hypot(x_mm, y_mm) - self.tool_offset_mm, z_mm
        d = math.hypot(wr, wz)
        if d > l1 + l2 or d < abs(l1 - l2) or d == 0.0:
            return None
        rear = math.atan2(wz, wr) + math.acos((l1 * l1 + d * d - l2 * l2) / (2 * l1 * d))
        ex, ez = l1 * math.cos(rear), l1 * math.sin(rear)
        j1_deg = math.degrees(j1)
        j2_deg = 90.0 - math.degrees(rear)
        j3_deg = -math.degrees(math.atan2(wz - ez, wr - ex))
        return (j1_deg, j2_deg, j3_deg, r_deg - j1_deg)

    def forward(self, j1_deg: float, j2_deg: float, j3_deg: float, j4_deg: float) -> Joints:
        """The pen pose (x_mm, y_mm, z_mm, r_deg) for joint angles."""
        j1, j2, j3 = (math.radians(a) for a in (j1_deg, j2_deg, j3_deg))
        radial = self.rear_arm_mm * math.sin(j2) + self.forearm_mm * math.cos(j3)
        radial += self.tool_offset_mm
        z = self.rear_arm_mm * math.cos(j2) - self.forearm_mm * math.sin(j3)
        return (radial * math.cos(j1), radial * math.sin(j1), z, j1_deg + j4_deg)

    def violation(
        self, x_mm: float, y_mm: float, z_mm: float, r_deg: float | None = None
    ) -> tuple[int, str] | None:
        """``(alarm code, reason)`` for an unreachable point, or None when it is fine."""
        radius = math.hypot(x_mm, y_mm)
        if not self.radius_min_mm <= radius <= self.radius_max_mm:
            return ALARM_OUT_OF_WORKSPACE, (
                f"radius {radius:.1f} mm is outside {self.radius_min_mm:g}..{self.radius_max_mm:g}"
                " mm"
            )
        if not self.z_min_mm <= z_mm <= self.z_max_mm:
            return ALARM_OUT_OF_WORKSPACE, (
                f"z {z_mm:.1f} mm is outside {self.z_min_mm:g}..{self.z_max_mm:g} mm"
            )
        joints = self.inverse(x_mm, y_mm, z_mm, 0.0 if r_deg is None else r_deg)
        if joints is None:
            return ALARM_OUT_OF_WORKSPACE, f"({x_mm:.1f}, {y_mm:.1f}, {z_mm:.1f}) is out of reach"
        limits = (self.j1_limits_deg, self.j2_limits_deg, self.j3_limits_deg, self.j4_limits_deg)
        for n, (angle, (lo, hi)) in enumerate(zip(joints, limits, strict=True), start=1):
            if n == 4 and r_deg is None:
                continue
            if not lo <= angle <= hi:
                return ALARM_JOINT_LIMIT, f"joint J{n} at {angle:.1f} deg is outside {lo:g}..{hi:g}"
        return None

    def check(
        self, x_mm: float, y_mm: float, z_mm: float, r_deg: float | None = None
    ) -> str | None:
        """Why the point is unreachable, or None when the arm can get there.

        J4 is only checked when ``r_deg`` is given.
        """
        found = self.violation(x_mm, y_mm, z_mm, r_deg)
        return None if found is None else found[1]


MAGICIAN = Workspace()
