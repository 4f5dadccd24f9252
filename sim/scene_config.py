"""The simulated scene config: camera, plate pattern, LEDs, spheres, board, object, sensor."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from rig.configfile import StrictModel

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Rgb = Annotated[list[Annotated[float, Field(ge=0)]], Field(min_length=3, max_length=3)]


class SceneCamera(StrictModel):
    """The fixed camera: OpenCV intrinsics and distortion, and where it looks from."""

    width: int = Field(640, ge=16, le=8192, description="image width, px")
    height: int = Field(480, ge=16, le=8192, description="image height, px")
    fx: float = Field(1100.0, gt=0, description="focal length along x, px")
    fy: float = Field(1100.0, gt=0, description="focal length along y, px")
    cx: float | None = Field(None, description="principal point x, px (OpenCV); None: centre")
    cy: float | None = Field(None, description="principal point y, px (OpenCV); None: centre")
    distortion: list[float] = Field(
        [-0.05, 0.02, 0.0005, -0.0003, 0.0],
        min_length=5,
        max_length=5,
        description="OpenCV distortion k1, k2, p1, p2, k3 (dimensionless)",
    )
    distance_m: float = Field(0.6, gt=0.05, le=10, description="camera to look-at point, m")
    elevation_deg: float = Field(30.0, ge=-10, le=89, description="height angle above plate, deg")
    azimuth_deg: float = Field(-90.0, description="azimuth of the camera around +z, deg")
    look_at_m: Vec3 = Field([0.0, 0.0, 0.03], description="point the optical axis passes, m")
    offset_m: Vec3 = Field(
        [0.0, 0.0, 0.0], description="shift of the camera (orientation kept) in the world, m: "
        "a camera knocked between two sessions"
    )
    f_number: float = Field(8.0, ge=0.7, le=64, description="the lens's working f-number")
    pixel_pitch_um: float = Field(
        4.3, gt=0.5, le=50, description="photosite pitch, um (4.3: a 20-MP APS-C body, 23.5 mm "
        "over 5472 px)")
    wavelengths_nm: list[Annotated[float, Field(gt=200, le=2000)]] = Field(
        [600.0, 530.0, 460.0], min_length=3, max_length=3,
        description="effective wavelength of the R, G and B channels for diffraction, nm")
    focus_distance_m: float | None = Field(
        None, gt=0.05, le=100, description="depth (along the optical axis) the lens is focused "
        "at, m; every other depth is blurred by its circle of confusion (thin lens of focal "
        "length fx pitches at f_number); None: every depth in focus")


class PlatePattern(StrictModel):
    """The ChArUco board printed on the plate's top (world z = 0), markers from 36h11.

    The board is centred on the axis, covers the whole plate and is clipped by its edge.
    """

    dictionary: Literal["DICT_APRILTAG_36h11"] = Field(
        "DICT_APRILTAG_36h11", description="OpenCV aruco dictionary of the markers"
    )
    square_m: float = Field(0.04, gt=0, le=0.2, description="chessboard square edge, m")
    marker_m: float = Field(0.026, gt=0, le=0.2, description="marker edge (black border), m")
    first_id: int = Field(0, ge=0, le=586, description="id of the first marker")

    @model_validator(mode="after")
    def _fits(self) -> PlatePattern:
        if self.marker_m >= self.square_m:
            raise ValueError(
                f"marker_m ({self.marker_m} m) must be smaller than square_m ({self.square_m} m)"
            )
        return self


class Plate(StrictModel):
    """The turntable plate: a disc whose top surface is the world z = 0 plane."""

    diameter_m: float = Field(0.3, gt=0, le=2, description="plate diameter, m")
    thickness_m: float = Field(0.012, gt=0, le=0.2, description="plate thickness, m")
    paper_albedo: float = Field(0.8, gt=0, le=1, description="diffuse albedo of white print")
    ink_albedo: float = Field(0.04, ge=0, le=1, description="diffuse albedo of black print")
    pattern: PlatePattern = Field(default_factory=PlatePattern)


class LedMove(StrictModel):
    """One LED shifted from where the arc or ``positions_m`` puts it."""

    index: int = Field(ge=0, le=63, description="LED index, 0-based (SCPI channel - 1)")
    offset_m: Vec3 = Field(description="shift in the world frame, m")


class Leds(StrictModel):
    """The LEDs, fixed in the world frame; by default on an arc around and above the object."""

    count: int = Field(8, ge=1, le=64, description="number of LEDs (ignored if positions_m set)")
    distance_min_m: float = Field(0.4, gt=0.05, description="nearest LED distance from axis, m")
    distance_max_m: float = Field(0.8, gt=0.05, description="farthest LED distance, m")
    elevation_min_deg: float = Field(15.0, ge=-10, le=89, description="lowest LED elevation, deg")
    elevation_max_deg: float = Field(70.0, ge=-10, le=89, description="highest elevation, deg")
    azimuth_start_deg: float = Field(-150.0, description="azimuth of the first LED, deg")
    azimuth_span_deg: float = Field(300.0, ge=0, le=360, description="arc the LEDs span, deg")
    positions_m: list[Vec3] | None = Field(None, description="explicit LED positions, m")
    moves: list[LedMove] = Field([], description="LEDs moved from their place, for drift tests")
    intensity_w_sr: float = Field(
        0.5, gt=0, description="radiant intensity of an LED driven at nominal_current_a, W/sr"
    )
    nominal_current_a: float = Field(0.5, gt=0, le=10, description="current of that rating, A")
    emitter_radius_m: float = Field(
        0.004, gt=0, le=0.05, description="radius of the emitting sphere (an isotropic emitter of "
        "radiance I / (pi r^2)), m"
    )

    @model_validator(mode="after")
    def _ranges(self) -> Leds:
        if self.distance_min_m > self.distance_max_m:
            raise ValueError("distance_min_m must not exceed distance_max_m")
        if self.elevation_min_deg > self.elevation_max_deg:
            raise ValueError("elevation_min_deg must not exceed elevation_max_deg")
        count = self.count if self.positions_m is None else len(self.positions_m)
        for move in self.moves:
            if move.index >= count:
                raise ValueError(f"moves: LED {move.index} does not exist ({count} LEDs)")
        return self


class Sphere(StrictModel):
    """A chrome sphere resting on the plate, for light calibration."""

    position_m: list[float] = Field(
        min_length=2, max_length=2, description="x, y of the contact point on the plate, m"
    )
    radius_m: float = Field(0.0125, gt=0, le=0.1, description="sphere radius, m")
    reflectance: float = Field(0.9, gt=0, le=1, description="mirror reflectance")


class Board(StrictModel):
    """A ChArUco board shown to the camera in several poses for intrinsics sessions."""

    squares_x: int = Field(7, ge=3, le=40, description="squares along x")
    squares_y: int = Field(5, ge=3, le=40, description="squares along y")
    square_m: float = Field(0.03, gt=0, le=0.5, description="square edge, m")
    marker_m: float = Field(0.022, gt=0, le=0.5, description="marker edge, m")
    poses: int = Field(12, ge=1, le=200, description="number of random board poses")
    tilt_max_deg: float = Field(40.0, ge=0, le=80, description="largest tilt from the camera, deg")
    distance_min_m: float = Field(0.3, gt=0.05, le=5, description="nearest board distance, m")
    distance_max_m: float = Field(
        0.45, gt=0.05, le=5, description="farthest board distance, m (in front of the object)"
    )
    first_id: int = Field(100, ge=0, le=586, description="id of the board's first marker")
    paper_albedo: float = Field(0.85, gt=0, le=1, description="albedo of the white print")
    ink_albedo: float = Field(0.04, ge=0, le=1, description="albedo of the black print")

    @model_validator(mode="after")
    def _marker_fits(self) -> Board:
        if self.marker_m >= self.square_m:
            raise ValueError(f"marker_m {self.marker_m} must be smaller than square_m")
        return self


class LafortuneLobe(StrictModel):
    """One isotropic Lafortune lobe, [Cxy (ux vx + uy vy) + Cz uz vz]^N, per RGB channel."""

    cxy: list[float] = Field(min_length=3, max_length=3, description="Cx = Cy per channel")
    cz: list[float] = Field(min_length=3, max_length=3, description="Cz per channel")
    n: float = Field(gt=0, le=10000, description="specular exponent N (dimensionless)")


class Material(StrictModel):
    """One ground-truth material; its parameters vary smoothly within its region."""

    family: Literal["lafortune", "ggx"] = Field(description="BRDF model of the material")
    diffuse: Rgb = Field(
        description="diffuse albedo rho_d per RGB channel, in [0, 1]: the BRDF's diffuse term is "
        "rho_d / pi"
    )
    lobes: list[LafortuneLobe] = Field([], description="Lafortune lobes (lafortune only)")
    specular: Rgb = Field([0.04, 0.04, 0.04], description="GGX F0 per channel (ggx only)")
    roughness: float = Field(0.3, gt=0, le=1, description="GGX alpha (ggx only)")
    variation: float = Field(
        0.1, ge=0, le=0.5, description="relative amplitude of spatial variation of parameters"
    )

    @model_validator(mode="after")
    def _family_fields(self) -> Material:
        if self.family == "lafortune" and not self.lobes:
            raise ValueError("a lafortune material needs at least one entry in lobes")
        return self


class Layer(StrictModel):
    """One material region painted over the object (sim/svbrdf.py gives the fields)."""

    material: int = Field(ge=1, description="index of the material painted")
    pattern: Literal["patches", "stripes", "spots", "cap"] = Field(
        description="patches: blobs of a smooth random field; stripes: parallel bands; spots: "
        "round islands around points of the surface; cap: everything beyond a plane")
    area: float = Field(gt=0, lt=1, description="share of the surface the pattern covers "
                        "(before later layers paint over it)")
    count: int = Field(3, ge=1, le=64, description="number of spots (spots only)")
    wavelength_m: float = Field(0.03, gt=0, le=1, description="stripe period, m (stripes only)")
    direction: Vec3 | None = Field(None, description="normal of the stripes or of the cap's "
                                   "plane (object frame); None: a seeded random direction")


FIGURINES = ("bird", "angels", "bust")
PROCEDURAL = ("procedural", *FIGURINES)  # object.mesh values the simulator makes itself


class SceneObject(StrictModel):
    """The object on the plate: a mesh and its materials."""

    mesh: str = Field("procedural", description="'procedural' (the gourd), a figurine after "
                      "the seed's objects ('bird', 'angels', 'bust') or a mesh file trimesh "
                      "reads")
    height_m: float = Field(0.1, gt=0, le=1, description="object height after scaling, m")
    subdivisions: int = Field(5, ge=1, le=6, description="detail of the procedural gourd "
                              "(20 * 4**subdivisions faces)")
    triangles: int | None = Field(None, ge=500, le=2_000_000, description="a figurine's "
                                  "triangle count, within 4%; None: the seed's")
    materials: list[Material] = Field(min_length=1, description="materials, one region each")
    layers: list[Layer] = Field([], description="material regions painted over material 0 "
                                "in order; none: M bands of similar area (sim/svbrdf.py)")

    @property
    def procedural(self) -> bool:
        """Whether the simulator makes the mesh itself (no mesh file)."""
        return self.mesh in PROCEDURAL

    @model_validator(mode="after")
    def _layers_paint_materials(self) -> SceneObject:
        count = len(self.materials)
        for k, layer in enumerate(self.layers):
            if layer.material >= count:
                raise ValueError(f"layers[{k}].material is {layer.material}: there are "
                                 f"{count} materials (0 to {count - 1})")
        if self.layers:
            missing = sorted(set(range(1, count)) - {layer.material for layer in self.layers})
            if missing:
                raise ValueError(f"materials {missing} are in no layer: with layers, material 0 "
                                 "is the ground and every other one needs a layer")
        return self


class Sensor(StrictModel):
    """The simulated camera sensor: Bayer RGGB, noise, levels, quantisation."""

    bits: Literal[12, 14] = Field(14, description="ADC bits")
    black_level: int = Field(512, ge=0, le=4096, description="black level, DN")
    full_well_e: float = Field(30000.0, gt=0, description="full-well capacity, electrons")
    read_noise_e: float = Field(3.0, ge=0, description="read noise, electrons RMS")
    base_iso: int = Field(100, gt=0, description="ISO at which full well maps to white level")
    electrons_per_radiance_s: float = Field(
        4.0e6, gt=0, description="electrons per (W/(sr m^2) * s) of scene radiance at the pixel"
    )
    shutter_jitter: float = Field(
        0.002, ge=0, le=0.1, description="relative random error of the actual exposure"
    )
    quantum_colour: Rgb = Field(
        [0.9, 1.0, 0.8], description="relative response of the R, G, B filters"
    )


class Render(StrictModel):
    """Rendering quality settings."""

    supersample: int = Field(2, ge=1, le=8, description="samples per pixel along each axis")
    psf: bool = Field(
        True, description="form images through the lens's diffraction PSF (camera.f_number, "
        "pixel_pitch_um, wavelengths_nm) and its defocus (camera.focus_distance_m); false: "
        "pixel-area integration only")
    shadow_map_px: int = Field(1024, ge=64, le=8192, description="shadow depth map size, px")
    shadow_bias_m: float = Field(0.0015, ge=0, le=0.05, description="depth bias of shadows, m")
    ambient: float = Field(
        0.0, ge=0, description="ambient radiance, W/(sr m^2), reflected by the diffuse albedo "
        "everywhere: occlusion is ignored (no ambient shadowing)"
    )


class SceneConfig(StrictModel):
    """A complete simulated scene, the ground truth of every simulated capture."""

    name: str = Field(description="scene name written into every output")
    seed: int = Field(0, ge=0, description="seed of every random choice in the scene")
    camera: SceneCamera = Field(default_factory=SceneCamera)
    plate: Plate = Field(default_factory=Plate)
    leds: Leds = Field(default_factory=Leds)
    spheres: list[Sphere] = Field([], description="chrome spheres on the plate")
    board: Board | None = Field(None, description="ChArUco board for intrinsics sessions")
    object: SceneObject
    sensor: Sensor = Field(default_factory=Sensor)
    render: Render = Field(default_factory=Render)
