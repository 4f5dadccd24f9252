"""Simulator radiometry against closed forms: Lambertian sphere, cast shadows."""

from __future__ import annotations

import numpy as np
import pytest

from sim.render import SceneRenderer
from tests.scenes import scene, sphere_file

RADIUS = 0.05
CENTRE = np.array([0.0, 0.0, RADIUS])
LIGHT = np.array([0.25, -0.3, 0.45])


def ray_sphere(origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit distance along unit ``dirs`` (nan for a miss) and the hit points."""
    oc = origin - CENTRE
    b = dirs @ oc
    disc = b**2 - (oc @ oc - RADIUS**2)
    t = -b - np.sqrt(np.where(disc >= 0, disc, np.nan))
    return t, origin + t[:, None] * dirs


@pytest.fixture(scope="module")
def lambert_render(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("sphere")
    sc = scene(
        object={"mesh": str(sphere_file(tmp, RADIUS)), "height_m": 2 * RADIUS},
        leds={"positions_m": [LIGHT.tolist()], "intensity_w_sr": 0.8, "nominal_current_a": 0.5},
        plate={"diameter_m": 0.3},
    )
    with SceneRenderer(sc) as renderer:
        image = renderer.radiance(0.0, {0: 0.5})
        yield sc, renderer, image


def closed_form(sc, rays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per supersample the analytic sphere's ray discriminant (> 0: inside its disc, in m^2)
    and cosine to the LED; per pixel the closed-form radiance rho/pi I cos / d^2 (n_pix, 3)."""
    world_from_cam = np.linalg.inv(sc.cam_from_world)
    dirs = rays.dirs @ world_from_cam[:3, :3].T
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    oc = sc.eye - CENTRE
    disc = (dirs @ oc) ** 2 - (oc @ oc - RADIUS**2)
    _, hit = ray_sphere(sc.eye, dirs)
    to_light = LIGHT - hit
    d2 = np.einsum("ij,ij->i", to_light, to_light)
    cos_i = np.einsum("ij,ij->i", (hit - CENTRE) / RADIUS, to_light) / np.sqrt(d2)
    rho = np.array([0.6, 0.5, 0.4])
    sample = rho[None] / np.pi * 0.8 * (np.maximum(cos_i, 0) / d2)[:, None]
    n_pix = sc.camera.width * sc.camera.height
    expected = np.stack([
        np.bincount(rays.pixel, weights=np.nan_to_num(sample[:, c]), minlength=n_pix)
        for c in range(3)
    ], axis=1) / rays.supersample**2
    return disc, cos_i, expected


def per_pixel(rays, values: np.ndarray, reduce) -> np.ndarray:
    """``reduce`` (np.minimum or np.maximum) of per-supersample ``values`` over each pixel."""
    out = np.full(int(rays.pixel.max()) + 1, np.inf if reduce is np.minimum else -np.inf)
    reduce.at(out, rays.pixel, values)
    return out


def test_lambertian_sphere_matches_closed_form(lambert_render) -> None:
    """rho/pi * I * cos(theta) / d^2 per pixel within 0.5%, away from silhouette and terminator."""
    sc, renderer, image = lambert_render
    rays = renderer.rays
    disc, cos_i, expected = closed_form(sc, rays)
    min_cos = per_pixel(rays, np.where(np.isfinite(cos_i), cos_i, -1), np.minimum)
    # Full pixels well inside the disc, lit at more than 0.15 of normal incidence.
    interior = (per_pixel(rays, disc, np.minimum) > 0) & (min_cos > 0.15)
    grid = interior.reshape(sc.camera.height, sc.camera.width)
    for _ in range(2):  # two pixels away from the silhouette, where mesh and sphere differ
        grid[1:-1, 1:-1] &= grid[:-2, 1:-1] & grid[2:, 1:-1] & grid[1:-1, :-2] & grid[1:-1, 2:]
    mask = grid.ravel()
    assert mask.sum() > 1500
    got = image.reshape(-1, 3)[mask]
    rel = np.abs(got / expected[mask] - 1)
    assert rel.max() < 0.005, f"worst relative error {rel.max():.4f}"


def test_no_pixel_inside_the_sphere_is_off_at_its_occlusion_edge(lambert_render) -> None:
    """Every pixel whose supersamples all lie inside the analytic disc (to 0.99 of the radius)
    and are lit, the rim pixels before the plate included, within 1% of the closed form: the
    icosphere's facets leave 0.61% there, a supersample that took the plate behind or was
    dropped without reweighting costs 25% or more."""
    sc, renderer, image = lambert_render
    rays = renderer.rays
    disc, cos_i, expected = closed_form(sc, rays)
    inside = per_pixel(rays, disc, np.minimum) > 0.02 * RADIUS**2
    lit = per_pixel(rays, np.where(np.isfinite(cos_i), cos_i, -1), np.minimum) > 0.15
    mask = inside & lit
    assert mask.sum() > 5000
    rel = np.abs(image.reshape(-1, 3)[mask] / expected[mask] - 1)
    assert rel.max() < 0.01, f"worst relative error {rel.max():.4f}"


def test_led_radiance_is_linear_in_current_and_the_dark_side_is_black(lambert_render) -> None:
    """Half the nominal current gives half the radiance everywhere (an intensity growing with
    current squared would give a quarter); sphere pixels facing away from the LED are black."""
    sc, renderer, image = lambert_render
    half = renderer.radiance(0.0, {0: 0.25})
    lit = image > 1e-6
    assert lit.sum() > 1000
    np.testing.assert_allclose(half[lit], 0.5 * image[lit], rtol=1e-6)
    rays = renderer.rays
    disc, cos_i, _ = closed_form(sc, rays)
    on_sphere = per_pixel(rays, disc, np.minimum) > 0
    dark = on_sphere & (per_pixel(rays, np.where(np.isfinite(cos_i), cos_i, np.inf),
                                  np.maximum) < -0.1)
    assert dark.sum() > 200
    assert np.all(image.reshape(-1, 3)[dark] == 0.0)


def test_point_in_cast_shadow_receives_no_direct_light(lambert_render) -> None:
    """Plate samples whose path to the LED crosses the sphere are dark; clear ones are lit."""
    _, renderer, _ = lambert_render
    view = renderer.view(0.0)
    values = renderer.sample_radiance(0.0, 0)
    on_plate = np.nonzero(view.label == 1)[0]
    p = view.point[on_plate]
    to_light = LIGHT - p
    length = np.linalg.norm(to_light, axis=1)
    u = to_light / length[:, None]
    s = np.clip(np.einsum("ij,ij->i", CENTRE - p, u), 0, length)
    miss = np.linalg.norm(p + s[:, None] * u - CENTRE, axis=1)
    umbra = miss < RADIUS - 0.003
    clear = miss > RADIUS + 0.003
    assert umbra.sum() > 200 and clear.sum() > 1000
    assert np.all(values[on_plate[umbra]] == 0.0)
    assert np.all(values[on_plate[clear]].min(axis=1) > 0.0)


def test_ambient_light_adds_albedo_times_radiance(lambert_render) -> None:
    """With no LED lit, a uniform ambient radiance A gives rho * A on a Lambertian surface."""
    sc, _, _ = lambert_render
    lit = scene(object=sc.config.object.model_dump(), render={"supersample": 1, "ambient": 2.0})
    with SceneRenderer(lit) as renderer:
        image = renderer.radiance(0.0, {})
        view = renderer.view(0.0)
    on_object = view.pixel[view.label == 0]
    values = image.reshape(-1, 3)[on_object]
    np.testing.assert_allclose(values, np.tile([1.2, 1.0, 0.8], (len(values), 1)), rtol=1e-6)


def test_a_highlight_whose_mirror_point_the_object_hides_is_not_drawn() -> None:
    """Default scene at 30 deg, LED 8: sphere 0's mirror point lies behind the object (it was
    drawn onto object pixels, 274 W/(sr m^2) px of energy); sphere 1's is in sight."""
    from reconstruct.camera import transform
    from rig.configfile import load_config
    from sim.render import specular_points
    from sim.scene import build_scene
    from sim.scene_config import SceneConfig
    from tests.conftest import CONFIGS

    sc = build_scene(load_config(CONFIGS / "scene" / "default.toml", SceneConfig))
    with SceneRenderer(sc) as renderer:
        image = renderer.unit_image(30.0, 7)
        view = renderer.view(30.0)
    centres = transform(view.poses[0], sc.sphere_centres)
    points, _ = specular_points(centres, sc.sphere_radii, sc.led_positions[7], sc.eye)
    uv = np.rint(sc.camera.project(transform(sc.cam_from_world, points))).astype(int)
    around = [image[v - 1:v + 2, u - 1:u + 2].mean(axis=2).max() for u, v in uv]
    assert around[0] < 5.0, f"hidden highlight drawn: {around[0]:.1f}"
    assert around[1] > 50.0
