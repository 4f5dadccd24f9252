"""The reconstruction config: lumitexels, fitting, clustering, projection, outputs."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from rig.configfile import StrictModel


class Lumitexels(StrictModel):
    """Resampling of radiance samples onto surface points."""

    min_samples: int = Field(
        6, ge=1, le=10000, description="samples a lumitexel needs to take part in clustering")
    grazing_limit_deg: float = Field(
        75.0, gt=0, le=89, description="drop samples with light or view beyond this angle, deg")
    depth_tolerance_m: float = Field(
        0.0005, gt=0, le=0.1,
        description="depth test slack, m, on top of the surface's slope over a pixel")
    shadow_map_px: int = Field(2048, ge=64, le=16384, description="shadow map edge, px")
    shadow_bias_m: float = Field(0.0005, ge=0, le=0.1, description="shadow map depth bias, m")
    heldout_every: int = Field(
        0, ge=0, le=1000,
        description="keep every k-th HDR image (angle and LED) out of fitting, to measure "
                    "relighting on images the fit never saw; 0: none")

    @field_validator("heldout_every")
    @classmethod
    def _some_left(cls, value: int) -> int:
        if value == 1:
            raise ValueError("1 would hold out every image: use 0 (none) or 2 or more")
        return value


class Fitting(StrictModel):
    """Lafortune fitting with Levenberg-Marquardt."""

    lobes: int = Field(1, ge=1, le=3, description="Lafortune lobes per BRDF")
    max_iterations: int = Field(50, ge=1, le=10000, description="LM iterations per fit")
    max_samples: int = Field(
        50_000, ge=1000, le=1_000_000_000,
        description="samples one LM fit of a cluster uses at most (drawn at random from its "
                    "lumitexels'; assignment and covariance use all of them)")
    intensity_weight: float = Field(
        1.0, gt=0, le=100, description="weight s of the intensity term against the colour term")
    sigma_floor_rel: float = Field(
        0.01, ge=0, le=1,
        description="relative standard deviation added to every sample's (radiometric scale)")


class Clustering(StrictModel):
    """Split clustering after Lensch et al."""

    materials: int | Literal["auto"] = Field(
        "auto", description="number of materials M (2M-1 clusters), or auto: from the data, "
                            "split by split (docs/decisions/0020-material-count.md)")
    material_gain: float = Field(
        25.0, gt=0, le=1e6,
        description="noise variances per sample channel by which a lumitexel's projected "
                    "residual must fall for a split to explain it better")
    material_share: float = Field(
        0.03, gt=0, le=1,
        description="share of the clustering subset's lumitexels, net, that a split must "
                    "explain better to count as a new material")
    material_lookahead: int = Field(
        2, ge=1, le=16,
        description="splits in a row that find no new material before auto stops")
    subset_fraction: float = Field(
        0.1, gt=0, le=1, description="fraction of lumitexels used for clustering")
    subset_max: int = Field(
        50000, ge=100, le=10_000_000,
        description="at most this many lumitexels in the clustering subset (5 clusters of "
                    "12 parameters need far fewer; the time grows with it)")
    split_tau: float = Field(0.5, gt=0, le=10, description="split step along the eigenvector")
    max_split_iterations: int = Field(
        20, ge=1, le=1000, description="assignment and refit rounds per split")
    settled_fraction: float = Field(
        5e-3, ge=0, le=0.1,
        description="assignment and refit stop once at most this fraction of the lumitexels "
                    "changes cluster in a round (0: none may; a few on a boundary between "
                    "two near-equal fits can swap back and forth for every round allowed)")
    refit_lumitexels: int = Field(
        20000, ge=100, le=10_000_000,
        description="before the final assignment, each cluster's BRDF is refitted to the "
                    "lumitexels it wins among a random sample of this many per cluster")

    @field_validator("materials", mode="before")
    @classmethod
    def _count_or_auto(cls, value: object) -> int | str:
        if value == "auto" or (isinstance(value, int) and not isinstance(value, bool)
                               and 1 <= value <= 64):
            return value  # type: ignore[return-value]
        raise ValueError(f"expected \"auto\" or a whole number 1 to 64, got {value!r}")


class Projection(StrictModel):
    """Projection of each lumitexel onto its cluster's BRDF basis."""

    basis_size: int = Field(4, ge=1, le=16, description="BRDFs per cluster basis")
    min_samples: int = Field(
        3, ge=1, le=1000,
        description="a lumitexel with fewer samples keeps its plain cluster BRDF")
    weight_prior: float = Field(
        0.01, ge=0, le=100,
        description="pull of each lumitexel's weights towards its plain cluster BRDF, "
                    "relative to its data (holds weights its few samples leave open)")
    pfa: bool = Field(True, description="refine the bases by principal function analysis")
    pfa_lumitexels: int = Field(
        5000, ge=50, le=1_000_000,
        description="lumitexels per cluster (drawn at random) that PFA refines the basis on")
    pfa_rounds: int = Field(3, ge=1, le=100, description="PFA rounds of projection and refit")


class ReconstructConfig(StrictModel):
    """Reconstruction parameters."""

    name: str = Field(description="name written into every output")
    seed: int = Field(0, ge=0, description="seed of random subset choices")
    texture_size: int = Field(1024, ge=16, le=8192, description="texture map edge, px")
    lumitexels: Lumitexels = Field(default_factory=Lumitexels)
    fitting: Fitting = Field(default_factory=Fitting)
    clustering: Clustering = Field(default_factory=Clustering)
    projection: Projection = Field(default_factory=Projection)
