"""The calibration targets that belong to a rig: the plate's print, the free board, the spheres.

These are physical facts a lab measures once (a printed board's squares, a sphere's radius);
calibration reads them from the rig config that ``capture.json`` holds, never from a simulator.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from rig.configfile import StrictModel


class CharucoTarget(StrictModel):
    """A printed ChArUco board with DICT_APRILTAG_36h11 markers (OpenCV's layout and ids)."""

    dictionary: Literal["DICT_APRILTAG_36h11"] = Field(
        "DICT_APRILTAG_36h11", description="OpenCV aruco dictionary of the markers"
    )
    squares_x: int = Field(ge=2, le=100, description="chessboard squares along the board's x")
    squares_y: int = Field(ge=2, le=100, description="chessboard squares along the board's y")
    square_m: float = Field(gt=0, le=0.5, description="printed square edge, m")
    marker_m: float = Field(gt=0, le=0.5, description="printed marker edge (black border), m")
    first_id: int = Field(0, ge=0, le=586, description="id of the board's first marker")

    @model_validator(mode="after")
    def _marker_fits(self) -> CharucoTarget:
        if self.marker_m >= self.square_m:
            raise ValueError(
                f"marker_m ({self.marker_m} m) must be smaller than square_m ({self.square_m} m)"
            )
        return self


class PlateTarget(CharucoTarget):
    """The board printed on the plate top, centred on the axis and clipped by the plate edge.

    Object frame (z = 0 on the plate top): ``x = bx - squares_x * square / 2``,
    ``y = squares_y * square / 2 - by`` for board coordinates (bx, by).
    """

    paper_albedo: float | None = Field(
        None, gt=0, le=1, description="diffuse albedo of the white print, if measured"
    )


class SphereTargets(StrictModel):
    """The chrome spheres on the plate for light calibration."""

    radius_m: float = Field(gt=0, le=0.2, description="sphere radius, m")
    count: int = Field(ge=1, le=16, description="number of spheres on the plate")


class Targets(StrictModel):
    """Every calibration target of the rig."""

    plate: PlateTarget = Field(description="the print on the turntable plate")
    board: CharucoTarget | None = Field(None, description="the free board for intrinsics")
    spheres: SphereTargets | None = Field(None, description="chrome spheres for the lights")
