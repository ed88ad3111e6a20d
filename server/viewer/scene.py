"""The seated leg with the orthosis, as a viser frame tree.

World frame: z up, x forward, y to the subject's left. The thigh lies along +x from the
hip to the knee; the knee frame ``/leg/knee`` sits at the knee and rotates about the
knee axis (y) with the knee angle. In the knee frame the shank points along +x and the
foot along +z, so with the angle convention of the plant (q = 0 shank horizontal,
q = -pi/2 hanging straight down) the knee frame's rotation is ``R_y(-q)``:
``wxyz = (cos(q/2), 0, -sin(q/2), 0)`` (:func:`knee_wxyz`, inverse :func:`knee_angle_rad`).

Nodes (viser has no capsule primitive: limbs are cylinders with spheres at the ends):

- ``/leg``: root; ``/leg/seat``, ``/leg/hip``, ``/leg/thigh``, ``/leg/thigh_cuff``,
  ``/leg/knee_joint``, ``/leg/motor`` (the orthosis' actuator on the knee axis),
  ``/leg/upright_thigh`` (the orthosis' thigh bar);
- ``/leg/knee``: frame rotating with the measured angle, holding ``shank``,
  ``shank_cuff``, ``upright_shank``, ``ankle``, ``foot``, ``heel``, ``toe``;
- ``/leg/target_knee``: sibling frame at the desired angle, holding a translucent
  ``shank`` and ``foot`` (hidden when no session runs).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import viser

SKIN = (224, 178, 148)
ORTHOSIS = (60, 110, 200)
MOTOR = (40, 40, 48)
TARGET = (40, 200, 120)
SEAT = (150, 150, 150)

LEG_NODE_NAMES: tuple[str, ...] = (
    "/leg",
    "/leg/thigh",
    "/leg/knee",
    "/leg/knee/shank",
    "/leg/knee/foot",
    "/leg/thigh_cuff",
    "/leg/knee/shank_cuff",
    "/leg/motor",
    "/leg/target_knee",
    "/leg/target_knee/shank",
)
"""Nodes every scene holds (tests check them)."""


@dataclass(frozen=True, slots=True)
class LegDimensions:
    """Segment sizes in metres (defaults: Winter's fractions of a 1.75 m subject).

    Attributes:
        thigh_length_m: Hip to knee (0.245 H).
        shank_length_m: Knee to ankle (0.246 H).
        foot_length_m: Heel to toe (0.152 H).
        seat_height_m: Height of the hip above the floor.
    """

    thigh_length_m: float = 0.43
    shank_length_m: float = 0.43
    foot_length_m: float = 0.26
    seat_height_m: float = 0.55

    @classmethod
    def for_height(cls, height_m: float) -> LegDimensions:
        """Dimensions scaled from body height."""
        return cls(0.245 * height_m, 0.246 * height_m, 0.152 * height_m, 0.3 * height_m + 0.03)


def knee_wxyz(angle_rad: float) -> tuple[float, float, float, float]:
    """Quaternion of the knee frame for knee angle ``angle_rad`` (rotation about y by -q)."""
    half = 0.5 * angle_rad
    return (math.cos(half), 0.0, -math.sin(half), 0.0)


def knee_angle_rad(wxyz: Iterable[float]) -> float:
    """Knee angle shown by a knee-frame quaternion (inverse of :func:`knee_wxyz`)."""
    w, _, y, _ = (float(v) for v in wxyz)
    return -2.0 * math.atan2(y, w)


_Z_TO_X = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)  # R_y(+90 deg): cylinder axis z -> x
_Z_TO_Y = (math.cos(math.pi / 4), -math.sin(math.pi / 4), 0.0, 0.0)  # R_x(-90 deg): z -> y


@dataclass(frozen=True)
class LegHandles:
    """Handles of the moving frames."""

    knee: viser.FrameHandle
    target: viser.FrameHandle


def build_leg(scene: viser.SceneApi, dims: LegDimensions, angle_rad: float) -> LegHandles:
    """Add the seated leg and the orthosis to ``scene`` with the knee at ``angle_rad``."""
    lt, ls, lf, hs = dims.thigh_length_m, dims.shank_length_m, dims.foot_length_m, dims.seat_height_m
    thigh_r, shank_r = 0.065, 0.045
    scene.add_grid("/floor", width=2.0, height=2.0, cell_size=0.1, position=(0.4, 0.0, 0.0))
    scene.add_frame("/leg", show_axes=False, position=(0.0, 0.0, hs))
    scene.add_box("/leg/seat", SEAT, (0.45, 0.45, 0.04), position=(0.0, 0.0, -thigh_r - 0.02))
    scene.add_icosphere("/leg/hip", thigh_r, SKIN)
    scene.add_cylinder("/leg/thigh", thigh_r, lt, SKIN, wxyz=_Z_TO_X, position=(lt / 2, 0.0, 0.0))
    scene.add_cylinder(
        "/leg/thigh_cuff", thigh_r + 0.012, 0.12, ORTHOSIS, opacity=0.9, wxyz=_Z_TO_X, position=(lt - 0.14, 0.0, 0.0)
    )
    scene.add_box("/leg/upright_thigh", ORTHOSIS, (0.2, 0.012, 0.03), position=(lt - 0.1, -thigh_r - 0.015, 0.0))
    scene.add_icosphere("/leg/knee_joint", shank_r + 0.01, SKIN, position=(lt, 0.0, 0.0))
    scene.add_cylinder("/leg/motor", 0.05, 0.05, MOTOR, wxyz=_Z_TO_Y, position=(lt, -thigh_r - 0.04, 0.0))

    knee = scene.add_frame("/leg/knee", show_axes=False, position=(lt, 0.0, 0.0), wxyz=knee_wxyz(angle_rad))
    scene.add_cylinder("/leg/knee/shank", shank_r, ls, SKIN, wxyz=_Z_TO_X, position=(ls / 2, 0.0, 0.0))
    scene.add_cylinder(
        "/leg/knee/shank_cuff", shank_r + 0.012, 0.1, ORTHOSIS, opacity=0.9, wxyz=_Z_TO_X, position=(0.14, 0.0, 0.0)
    )
    scene.add_box("/leg/knee/upright_shank", ORTHOSIS, (0.2, 0.012, 0.03), position=(0.1, -thigh_r - 0.015, 0.0))
    scene.add_icosphere("/leg/knee/ankle", 0.035, SKIN, position=(ls, 0.0, 0.0))
    scene.add_cylinder("/leg/knee/foot", 0.03, lf, SKIN, position=(ls + 0.03, 0.0, lf / 2 - 0.05))
    scene.add_icosphere("/leg/knee/heel", 0.03, SKIN, position=(ls + 0.03, 0.0, -0.05))
    scene.add_icosphere("/leg/knee/toe", 0.03, SKIN, position=(ls + 0.03, 0.0, lf - 0.05))

    target = scene.add_frame(
        "/leg/target_knee", show_axes=False, position=(lt, 0.0, 0.0), wxyz=knee_wxyz(angle_rad), visible=False
    )
    scene.add_cylinder(
        "/leg/target_knee/shank", shank_r * 0.9, ls, TARGET, opacity=0.35, wxyz=_Z_TO_X, position=(ls / 2, 0.0, 0.0)
    )
    scene.add_cylinder(
        "/leg/target_knee/foot", 0.025, lf, TARGET, opacity=0.35, position=(ls + 0.03, 0.0, lf / 2 - 0.05)
    )
    return LegHandles(knee=knee, target=target)
