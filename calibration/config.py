"""The calibration config: detection, solver and acceptance settings."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from rig.configfile import StrictModel


class Detection(StrictModel):
    """AprilTag and ChArUco detection settings."""

    dictionary: Literal["DICT_APRILTAG_36h11"] = Field(
        "DICT_APRILTAG_36h11", description="OpenCV aruco dictionary"
    )
    corner_refinement: Literal["subpix", "contour", "apriltag", "none"] = Field(
        "contour", description="tag corner refinement (OpenCV aruco); apriltag's 0.5 px offset "
        "is removed"
    )
    min_tags_per_view: int = Field(
        4, ge=1, le=500, description="a board needs this many of its tags in a view"
    )
    min_board_corners: int = Field(
        12, ge=6, le=10000, description="views with fewer board corners are skipped"
    )
    threshold_window_max_px: int = Field(
        33, ge=5, le=201, description="largest adaptive-threshold window, px (odd)"
    )
    min_perimeter_rate: float = Field(
        0.01, gt=0, le=1, description="smallest tag perimeter, as a fraction of the image's "
        "larger side"
    )
    min_saddle_contrast: float = Field(
        0.08, gt=0, le=1, description="contrast a board corner's squares must show, in the "
        "detection image's [0, 1] grey scale"
    )


class Solver(StrictModel):
    """Intrinsics and bundle adjustment settings."""

    max_iterations: int = Field(100, ge=1, le=10000, description="solver iterations")
    outlier_sigma: float = Field(
        5.0, ge=2, le=100, description="points beyond this many standard deviations are dropped"
    )
    view_outlier_factor: float = Field(
        3.0, gt=1, le=100, description="board views whose RMS exceeds this times the median "
        "are dropped from the intrinsics"
    )
    refine_intrinsics: bool = Field(
        True, description="refine the intrinsics jointly with the turntable views"
    )
    angle_prior_deg: float = Field(
        0.05, gt=0, le=90, description="standard deviation of a journaled turntable angle, deg"
    )


class Lights(StrictModel):
    """Light calibration from chrome-sphere highlights."""

    highlight_contrast: float = Field(
        30.0, gt=1, le=1e6, description="a highlight is brighter than this times the image's "
        "99.5th percentile"
    )


class Colmap(StrictModel):
    """The feature-based cross-check of the poses (pycolmap SIFT)."""

    enabled: bool = Field(True, description="run it when views are close enough to match")
    max_step_deg: float = Field(
        30.0, gt=0, le=90, description="largest turn between two views whose features match"
    )
    object_height_m: float = Field(
        0.3, gt=0, le=5, description="height above the plate that features may come from, m"
    )


class Acceptance(StrictModel):
    """What ``lumirig calibrate check`` accepts as unchanged."""

    k_sigma: float = Field(
        4.0, gt=0, le=100, description="a quantity drifts beyond this many combined standard "
        "deviations of the stored and the fresh calibration"
    )
    min_pixel_px: float = Field(0.05, ge=0, le=10, description="intrinsics differences below "
                                "this never drift, px")
    min_position_m: float = Field(0.0002, ge=0, le=0.1, description="position differences "
                                  "below this never drift, m")
    min_angle_deg: float = Field(0.005, ge=0, le=10, description="angle differences below this "
                                 "never drift, deg")
    max_rms_px: float = Field(0.5, gt=0, le=20, description="largest RMS reprojection error, px")
    max_intrinsics_rel: float = Field(0.005, gt=0, le=1, description="an intrinsics tolerance "
                                      "wider than this fraction of the focal length cannot show "
                                      "a change that matters: not measurable")
    max_position_m: float = Field(0.005, gt=0, le=1, description="a position tolerance wider "
                                  "than this cannot show a move that matters: not measurable, m")
    max_angle_deg: float = Field(0.1, gt=0, le=45, description="an angle tolerance wider than "
                                 "this cannot show a change that matters: not measurable, deg")


class CalibrationConfig(StrictModel):
    """Calibration parameters."""

    name: str = Field(description="name written into calibration.json")
    detection: Detection = Field(default_factory=Detection)
    solver: Solver = Field(default_factory=Solver)
    lights: Lights = Field(default_factory=Lights)
    colmap: Colmap = Field(default_factory=Colmap)
    acceptance: Acceptance = Field(default_factory=Acceptance)
