"""Resampling and clustering of a simulated three-material capture against the truth.

The capture goes through the virtual rig and the HDR merge; the calibration is made of the
simulator's truth (``sim.truth_calibration``) so that these tests see resampling and
clustering alone. The truth is read only here, never by the stage.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from reconstruct.brdf_error import ErrorMetric
from reconstruct.camera import Camera, transform
from reconstruct.config import ReconstructConfig
from reconstruct.lumitexels import Lumitexels
from reconstruct.material_count import count_and_cluster
from reconstruct.reconstruction import clustering_settings, run
from reconstruct.relight import predict
from reconstruct.textures import Atlas, texels
from rig.exr import read_exr
from rig.lock_file import directory_lock
from sim.reconstruction_errors import cluster_errors, lumitexel_brdf_errors
from sim.relight_errors import relight_errors
from sim.truth import material_field
from tests.materials_scene import capture_three_materials

# The module's first test also waits for its capture and reconstruction (60-120 s each on
# two loaded cores), which the default per-test limit would count against it.
pytestmark = pytest.mark.timeout(360)

CONFIG = ReconstructConfig(name="test", clustering={"materials": 3},
                           lumitexels={"heldout_every": 8})


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    return capture_three_materials(tmp_path_factory.mktemp("three_materials"))


@pytest.fixture(scope="module")
def reconstruction(capture: Path):
    return run(CONFIG, capture, capture / "truth" / "object.ply")


def _truth(capture: Path) -> dict:
    return json.loads((capture / "truth" / "truth.json").read_text())


def _sample_geometry(capture: Path, lt: Lumitexels) -> dict[str, np.ndarray]:
    """Per sample, from the truth alone: unit directions to the LED and the camera in the
    object frame, and their distances."""
    truth = _truth(capture)
    names = lt.meta["hdr_views"]
    angle_index = np.array([int(n[1:4]) for n in names])[lt.view]
    light_index = np.array([int(n.split("_l")[1][:2]) for n in names])[lt.view]
    angles = np.radians([v["angle_deg"] for v in truth["views"]])[angle_index]
    c, s = np.cos(-angles), np.sin(-angles)

    def to_object(p: np.ndarray) -> np.ndarray:  # world -> object frame at each angle
        return np.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]], 1)

    leds = np.array([led["position_world_m"] for led in truth["leds"]])
    light = to_object(leds[light_index])  # the plan's light i is SCPI channel i + 1
    eye = to_object(np.tile(truth["camera"]["centre_world_m"], (len(angles), 1)))
    p = lt.position[lt.sample_owner()]
    out = {}
    for name, target in (("light", light), ("eye", eye)):
        d = target - p
        out[f"{name}_dist"] = np.linalg.norm(d, axis=1)
        out[name] = d / out[f"{name}_dist"][:, None]
    return out


def _blocked(origin: np.ndarray, direction: np.ndarray, t_max: np.ndarray,
             triangles: np.ndarray, spheres: list[tuple[np.ndarray, float]]) -> np.ndarray:
    """Whether each ray meets a triangle or sphere before ``t_max``: brute force, all
    triangles against all rays, independent of the rasterizer."""
    e1, e2 = triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
    out = np.zeros(len(origin), dtype=bool)
    for k in range(0, len(origin), 256):
        o, d = origin[k:k + 256, None], direction[k:k + 256, None]
        p = np.cross(d, e2[None])
        det = (e1[None] * p).sum(-1)
        inv = 1.0 / np.where(np.abs(det) < 1e-14, 1e-14, det)
        tv = o - triangles[None, :, 0]
        u = (tv * p).sum(-1) * inv
        q = np.cross(tv, e1[None])
        v = (d * q).sum(-1) * inv
        t = (e2[None] * q).sum(-1) * inv
        hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-7) & (t < t_max[k:k + 256, None])
        out[k:k + 256] = (hit & (np.abs(det) > 1e-14)).any(axis=1)
    for centre, radius in spheres:
        oc = origin - centre
        b = (oc * direction).sum(1)
        disc = b * b - ((oc * oc).sum(1) - radius**2)
        t = -b - np.sqrt(np.maximum(disc, 0))
        out |= (disc > 0) & (t > 0) & (t < t_max)
    return out


def test_lumitexels_sit_on_pixel_centres_of_their_best_view_on_the_surface(
        capture: Path, reconstruction) -> None:
    lt = Lumitexels.load(reconstruction.lumitexels)
    truth = _truth(capture)
    cam = truth["camera"]
    camera = Camera(np.array(cam["K"]), np.array(cam["distortion_k1_k2_p1_p2_k3"]),
                    cam["width"], cam["height"])
    mesh = trimesh.load(capture / "truth" / "object.ply", process=False)
    assert len(lt) > 50000 and lt.meta["faces_covered"] > 0.8 * len(mesh.faces)
    for v, view in enumerate(truth["views"]):
        on = lt.best_view == v
        uv = camera.project(transform(np.array(view["cam_from_object"]), lt.position[on]))
        assert np.abs(uv - np.rint(uv)).max() < 1e-3
    assert lt.bary.min() > -1e-6
    np.testing.assert_allclose(lt.bary.sum(axis=1), 1.0, atol=1e-6)
    corners = np.asarray(mesh.vertices)[np.asarray(mesh.faces)[lt.face]]
    np.testing.assert_allclose(np.einsum("nk,nkj->nj", lt.bary.astype(float), corners),
                               lt.position, atol=1e-7)


def test_sample_directions_match_the_truth_geometry(capture: Path, reconstruction) -> None:
    lt = Lumitexels.load(reconstruction.lumitexels)
    g = _sample_geometry(capture, lt)
    n = lt.normal[lt.sample_owner()].astype(np.float64)
    u, v = lt.light_dir.astype(np.float64), lt.view_dir.astype(np.float64)

    def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.degrees(np.arccos(np.clip((a * b).sum(axis=1), -1, 1)))

    # Incidence, exitance and the angle between the two fix a pair up to the azimuth
    # about the normal, which an isotropic BRDF ignores.
    assert np.abs(np.degrees(np.arccos(np.clip(u[:, 2], -1, 1))) - angle(g["light"], n)).max() \
        < 0.1
    assert np.abs(np.degrees(np.arccos(np.clip(v[:, 2], -1, 1))) - angle(g["eye"], n)).max() \
        < 0.1
    assert np.abs(angle(u, v) - angle(g["light"], g["eye"])).max() < 0.1


def test_no_sample_comes_from_an_occluded_or_shadowed_view(capture: Path,
                                                          reconstruction) -> None:
    lt = Lumitexels.load(reconstruction.lumitexels)
    truth = _truth(capture)
    mesh = trimesh.load(capture / "truth" / "object.ply", process=False)
    triangles = np.asarray(mesh.vertices)[np.asarray(mesh.faces)]
    spheres = [(np.array(s["centre_object_m"]), s["radius_m"]) for s in truth["spheres"]]
    g = _sample_geometry(capture, lt)
    owner = lt.sample_owner()
    pick = np.random.default_rng(0).choice(lt.n_samples, 1500, replace=False)
    origin = lt.position[owner[pick]] + 1e-6 * lt.normal[owner[pick]]
    assert not _blocked(origin, g["eye"][pick], g["eye_dist"][pick], triangles, spheres).any()
    assert not _blocked(origin, g["light"][pick], g["light_dist"][pick], triangles,
                        spheres).any()
    # The scene does hide and shadow: among (lumitexel, image) pairs facing camera and LED,
    # a few percent are occluded or shadowed, and those were left out.
    rng = np.random.default_rng(1)
    lum, image = rng.integers(0, len(lt), 20000), rng.integers(0, len(lt.meta["hdr_views"]),
                                                               20000)
    fake = Lumitexels(lt.position, lt.normal, lt.face, lt.bary, lt.best_view,
                      np.r_[0, np.cumsum(np.bincount(lum, minlength=len(lt)))],
                      lt.light_dir, lt.view_dir, lt.value, lt.sigma,
                      image[np.argsort(lum, kind="stable")].astype(np.int16), lt.meta)
    fg = _sample_geometry(capture, fake)
    lum = np.sort(lum)
    n = lt.normal[lum].astype(np.float64)
    limit = np.cos(np.radians(CONFIG.lumitexels.grazing_limit_deg))
    facing = np.nonzero(((fg["light"] * n).sum(1) > limit) & ((fg["eye"] * n).sum(1) > limit))
    facing = facing[0][:2000]
    o = lt.position[lum[facing]] + 1e-6 * n[facing]
    hidden = _blocked(o, fg["eye"][facing], fg["eye_dist"][facing], triangles, spheres)
    dark = _blocked(o, fg["light"][facing], fg["light_dist"][facing], triangles, spheres)
    assert hidden.mean() > 0.01 and dark.mean() > 0.01


def test_sample_values_are_the_truth_brdf_within_the_noise(capture: Path,
                                                          reconstruction) -> None:
    """Away from material borders and highlights (where a pixel's area averages what a point
    does not), a sample is f_r cos(theta_i) of the truth to within its sigma."""
    lt = Lumitexels.load(reconstruction.lumitexels)
    field = material_field(_truth(capture))
    s = lt.samples()
    p = lt.position[s.owner]
    truth = field.brdf(p, s.cos_i, s.cos_o, s.cos_io) * s.cos_i[:, None]
    border = np.abs(field.region_waves(p)[:, None] - np.array(field.region_thresholds)).min(1)
    mirror = 2 * s.cos_i * s.cos_o - s.cos_io
    calm = (border > 0.03) & (mirror < 0.9)
    z = np.abs((s.value - truth) / s.sigma)[calm]
    assert calm.mean() > 0.5
    # 0.674 for unit normal errors; the sigma is the photosite's, a little above that of the
    # demosaiced and interpolated value, so somewhat less is expected, never more.
    assert 0.4 < np.median(z) < 0.75
    assert (z < 4).mean() > 0.97


def test_clusters_match_the_materials(capture: Path, reconstruction) -> None:
    lt = Lumitexels.load(reconstruction.lumitexels)
    doc = json.loads(reconstruction.clusters.read_text())
    labels = np.load(reconstruction.assignment)["labels"]
    params = np.array([c["params"] for c in doc["clusters"]])
    assert len(params) == 5
    errors = cluster_errors(params, labels, lt.position, material_field(_truth(capture)))
    assert sorted(set(errors["mapping"])) == [0, 1, 2]
    assert errors["ari"] >= 0.95, errors
    assert max(errors["brdf_err_rel"]) <= 0.05, errors
    s = reconstruction.summary
    assert s["materials_found"] == 3 and s["materials_remark"] is None
    assert s["unphysical_clusters"] == [] and s["unphysical_remark"] is None
    assert s["c_rms"] < 0.25 * s["one_rms"]
    assert s["unassigned"] == (lt.counts == 0).sum() < 0.01 * len(lt)
    np.testing.assert_array_equal(labels < 0, lt.counts == 0)


def test_auto_finds_the_three_materials_and_the_clustering_given_three(reconstruction) -> None:
    lt = Lumitexels.load(reconstruction.lumitexels)
    saved = np.load(reconstruction.assignment)
    auto = CONFIG.model_copy(update={"clustering": CONFIG.clustering.model_copy(
        update={"materials": "auto"})})
    settings, rule = clustering_settings(auto)
    state, count = count_and_cluster(lt, saved["subset"], ErrorMetric(), settings, None, rule)
    assert count.found == count.chosen == 3 and len(state.fits) == 5
    np.testing.assert_array_equal(state.labels, saved["subset_labels"])
    assert [r["new_material"] for r in count.splits] == [False, True, True, False, False]


def test_projection_and_pfa_lower_the_error_in_the_seeds_order(reconstruction) -> None:
    """F-RMS <= P-RMS <= C-RMS <= 1-RMS, and projection clearly helps: every material varies
    by 10% within itself, which one BRDF per cluster cannot follow."""
    s = reconstruction.summary
    assert s["f_rms"] <= s["p_rms"] <= s["c_rms"] <= s["one_rms"]
    assert s["p_rms"] < 0.8 * s["c_rms"]
    bases = json.loads(reconstruction.bases.read_text())
    projection = np.load(reconstruction.projection)
    assert np.array(bases["bases"]).shape == (5, CONFIG.projection.basis_size, 12)
    assert projection["weights"].shape == (s["L"], CONFIG.projection.basis_size)
    assert np.all(projection["weights"] >= 0)
    assert all(p["error_after"] <= p["error_before"] for p in bases["pfa"])


def test_projection_follows_the_variation_within_each_material(capture: Path,
                                                                reconstruction) -> None:
    """Per lumitexel, its projected BRDF is nearer the truth at its point than its cluster's
    BRDF is (the truth varies by 10% within each material)."""
    lt = Lumitexels.load(reconstruction.lumitexels)
    projection = np.load(reconstruction.projection)
    bases = np.array(json.loads(reconstruction.bases.read_text())["bases"])
    field = material_field(_truth(capture))
    own = lumitexel_brdf_errors(lt.position, projection["labels"], projection["weights"],
                                bases, field)
    plain = np.zeros_like(projection["weights"])
    plain[:, 0] = 1.0
    cluster = lumitexel_brdf_errors(lt.position, projection["labels"], plain, bases, field)
    assert own["median"] < 0.8 * cluster["median"], (own, cluster)
    assert own["median"] < 0.04


def test_held_out_relighting_is_within_twice_the_noise_floor(capture: Path,
                                                              reconstruction) -> None:
    """One image in 8 (a different LED at each angle) is kept out of fitting; the relit
    prediction there, against the simulator's noise-free radiance, is at most twice as far
    off as the measured HDR samples themselves are (the noise floor)."""
    s = reconstruction.summary
    assert len(s["heldout_views"]) == 6
    assert len({name.split("_")[1] for name in s["heldout_views"]}) == 6
    heldout = Lumitexels.load(reconstruction.lumitexels.parent / "heldout.npz")
    projection = np.load(reconstruction.projection)
    bases = np.array(json.loads(reconstruction.bases.read_text())["bases"])
    predicted, known = predict(heldout, projection["labels"], projection["weights"], bases)
    errors = relight_errors(capture, heldout, predicted, known)
    assert errors["samples"] > 20000
    assert errors["ratio_to_floor"] <= 2.0, errors
    assert s["heldout_rms"] == pytest.approx(
        float(np.sqrt(((predicted - heldout.value[known]) ** 2).mean())), rel=1e-6)


def test_texture_maps_show_the_materials_and_mark_what_no_view_saw(capture: Path,
                                                                   reconstruction) -> None:
    out = reconstruction.lumitexels.parent
    channels, meta = read_exr(out / "textures.exr")
    size = CONFIG.texture_size
    assert channels["cluster"].shape == (size, size) and meta["stamp"]["texture_size"] == size
    mesh = trimesh.load(capture / "truth" / "object.ply", process=False)
    grid = texels(mesh, Atlas.of(mesh, size), size)
    on = np.zeros(size * size, dtype=bool)
    on[grid.index] = True
    np.testing.assert_array_equal(channels["cluster"].ravel() >= 0, on & (
        channels["known"].ravel() > 0))
    known = channels["known"].ravel()[grid.index] > 0
    cluster = channels["cluster"].ravel()[grid.index].astype(int)
    doc = json.loads(reconstruction.clusters.read_text())
    labels = np.load(reconstruction.assignment)["labels"]
    lt = Lumitexels.load(reconstruction.lumitexels)
    field = material_field(_truth(capture))
    mapping = np.array(cluster_errors(np.array([c["params"] for c in doc["clusters"]]), labels,
                                      lt.position, field)["mapping"])
    agree = mapping[cluster[known]] == field.region(grid.point[known])
    assert agree.mean() > 0.95
    # The undersides touch the plate: no camera sees them, so their texels are unknown.
    low = grid.point[:, 2] < 0.001
    assert low.any() and not known[low].any()
    assert reconstruction.summary["texels_unknown"] == (~known).sum() > 0
    bottom = (np.asarray(mesh.triangles_center)[:, 2] < 0.001).sum()
    assert bottom <= reconstruction.summary["faces_unknown"] < 0.2 * len(mesh.faces), bottom
    scene = trimesh.load(out / "object.glb")
    textured = next(iter(scene.geometry.values()))
    assert len(textured.faces) == len(mesh.faces)
    assert textured.visual.material.baseColorTexture.size == (size, size)
    extras = textured.metadata["lumirig"]  # the glTF mesh's extras, read back
    assert extras["textures"]["file"] == "textures.exr"
    assert {c.split(".")[0] for c in extras["textures"]["channels"]} == set(channels)
    np.testing.assert_allclose(extras["bases"], json.loads((out / "bases.json").read_text())[
        "bases"])


def test_the_gltf_shows_each_point_of_the_mesh_in_its_true_colour(capture: Path,
                                                                  reconstruction) -> None:
    """Read as any glTF viewer reads it (each vertex's UV, the image's first row at v = 1),
    the textured mesh's base colour at every face centre is the true diffuse albedo there:
    a texture upside down, or a UV of another chart, shows another material's colour."""
    scene = trimesh.load(reconstruction.lumitexels.parent / "object.glb")
    mesh = next(iter(scene.geometry.values()))
    image = np.asarray(mesh.visual.material.baseColorTexture.convert("RGB"), dtype=np.float64)
    h, w = image.shape[:2]
    uv = np.asarray(mesh.visual.uv)[np.asarray(mesh.faces)].mean(axis=1)
    centre = np.asarray(mesh.triangles_center)
    row = np.clip(((1.0 - uv[:, 1]) * h).astype(int), 0, h - 1)
    col = np.clip((uv[:, 0] * w).astype(int), 0, w - 1)
    srgb = image[row, col] / 255.0
    linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    unknown = np.all(np.abs(image[row, col] - np.array([255.0, 0.0, 255.0])) < 1, axis=1)
    field = material_field(_truth(capture))
    region = field.region(centre)
    true = np.zeros_like(linear)
    for m in np.unique(region):
        true[region == m] = field.params(int(m), centre[region == m]).rho_d
    seen = ~unknown
    assert seen.mean() > 0.7
    error = np.linalg.norm(linear[seen] - true[seen], axis=1) / np.linalg.norm(true[seen], axis=1)
    assert np.median(error) < 0.1 and np.mean(error < 0.25) > 0.9, np.percentile(error, [50, 90])


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_rerun_redoes_exactly_the_steps_whose_inputs_changed(capture: Path, reconstruction,
                                                                tmp_path: Path) -> None:
    """The same mesh under another name redoes nothing (its content is the input, not its
    path); a projection setting redoes projection, textures and report, never resampling or
    clustering. (Under the doubled prior PFA once kept a lobe of 1e176/sr at grazing, whose
    held-out renderings overflowed: no step may overflow.)"""
    out = tmp_path / "again"
    shutil.copytree(reconstruction.lumitexels.parent, out)
    mesh = tmp_path / "same.ply"
    shutil.copyfile(capture / "truth" / "object.ply", mesh)
    assert run(CONFIG, capture, mesh, out=out).redone == []
    other = CONFIG.model_copy(update={"projection": CONFIG.projection.model_copy(
        update={"weight_prior": CONFIG.projection.weight_prior * 2})})
    assert run(other, capture, mesh, out=out).redone == ["projection", "textures", "report"]
    assert run(other, capture, mesh, out=out).redone == []


def test_an_hdr_image_rewritten_in_place_redoes_the_resampling(capture: Path, reconstruction,
                                                               tmp_path: Path) -> None:
    """An HDR image merged again (`lumirig hdr --force` with a new noise model) may keep its
    size; its new time alone must redo the resampling and what follows, in a copy of the
    capture whose files keep their times."""
    copy = tmp_path / "capture"
    shutil.copytree(capture, copy, ignore=shutil.ignore_patterns("raw", "reconstruction"))
    out = tmp_path / "out"
    shutil.copytree(reconstruction.lumitexels.parent, out)
    mesh = copy / "truth" / "object.ply"
    assert run(CONFIG, copy, mesh, out=out).redone == []
    image = sorted((copy / "hdr").rglob("*.exr"))[3]
    stat = image.stat()
    os.utime(image, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000))
    assert run(CONFIG, copy, mesh, out=out).redone[0] == "resampling"


def test_rendering_a_captured_view_matches_the_capture(cli, capture: Path,
                                                     reconstruction) -> None:
    out = reconstruction.lumitexels.parent
    code, stdout, _ = cli("render", str(out), "--view", "object/a001", "--light", "2")
    assert code == 0 and "RMS against the captured image" in stdout
    rendered, meta = read_exr(out / "renders" / "object_a001_l02.exr")
    captured, _ = read_exr(capture / "hdr" / "object" / "a001_l02.exr")
    known = (rendered["known"] > 0) & (captured["saturated"] == 0)
    for axis in (0, 1):  # interior pixels: a border pixel of the capture mixes in the plate
        for shift in (-2, -1, 1, 2):
            known &= np.roll(known, shift, axis=axis)
    assert known.sum() > 5000 and meta["units"].startswith("DN/s")
    rgb, ref = rendered["RGB"][known], captured["RGB"][known]
    assert np.sqrt(((rgb - ref) ** 2).mean()) < 0.08 * np.sqrt((ref**2).mean())
    assert (out / "renders" / "object_a001_l02_compare.png").stat().st_size > 1000
    code, _, err = cli("render", str(out), "--view", "object/a099", "--light", "2")
    assert code == 2 and "--view: expected one of" in err


def test_rendering_at_any_plate_angle_follows_the_calibrated_turntable(
        cli, capture: Path, reconstruction) -> None:
    """--angle at a calibrated view's adjusted angle gives that view's rendering (the
    turntable model reproduces its pose); between views the object turns with the plate."""
    out = reconstruction.lumitexels.parent
    cal = json.loads((capture / "calibration" / "calibration.json").read_text())
    view = next(v for v in cal["views"] if v["name"] == "object/a001")
    assert cli("render", str(out), "--view", "object/a001", "--light", "2")[0] == 0
    code, stdout, _ = cli("render", str(out), "--angle", str(view["angle_deg"]), "--light", "2")
    assert code == 0 and "compare" not in stdout
    by_view, _ = read_exr(out / "renders" / "object_a001_l02.exr")
    (by_angle_file,) = (out / "renders").glob("angle*_l02.exr")
    by_angle, meta = read_exr(by_angle_file)
    assert meta["angle_deg"] == pytest.approx(view["angle_deg"])
    np.testing.assert_allclose(by_angle["RGB"], by_view["RGB"], rtol=1e-4, atol=1e-6)
    code, _, _ = cli("render", str(out), "--angle", str(view["angle_deg"] + 25.0), "--light",
                     "2")
    turned = [p for p in (out / "renders").glob("angle*_l02.exr") if p != by_angle_file]
    assert code == 0 and len(turned) == 1
    other, _ = read_exr(turned[0])
    assert other["known"].sum() > 5000
    moved = (other["known"] > 0) != (by_angle["known"] > 0)
    assert moved.sum() > 200, "the object's silhouette turns with the plate"
    code, _, err = cli("render", str(out), "--light", "2")
    assert code == 2 and "either --view" in err
    code, _, err = cli("render", str(out), "--angle", "nan", "--light", "2")
    assert code == 2 and "--angle" in err


def test_a_light_the_reconstruction_does_not_fit_is_named_with_its_worst_view(
        reconstruction) -> None:
    """One LED 1 m off in calibration.json went through with full textures; its samples
    sat 0.63-1.0 (relative RMS) off the fit against 0.03-0.04 under the others. The same
    misfit is made here by scaling the samples of one light."""
    from reconstruct.fit_check import fit_by_light, misfit_line

    good = reconstruction.summary["fit_by_light"]
    assert not good["misfit"] and misfit_line(good) is None
    assert max(p["rms_rel"] for p in good["per_light"].values()) < 0.15
    lt = Lumitexels.load(reconstruction.lumitexels)
    projection = np.load(reconstruction.projection)
    bases = np.array(json.loads(reconstruction.bases.read_text())["bases"])
    lights = np.array([int(n.split("_l")[1][:2]) for n in lt.meta["hdr_views"]])[lt.view]
    lt.value[lights == 1] *= 2.5
    bad = fit_by_light(lt, projection["labels"], projection["weights"], bases)
    assert bad["misfit"] and bad["worst"]["light"] == 1
    assert bad["worst"]["view"].endswith("_l01.exr")
    line = misfit_line(bad)
    assert "light 1" in line and "\n" not in line


def test_the_fit_by_light_summed_a_chunk_at_a_time_is_the_fit_over_all_samples(
        reconstruction, monkeypatch) -> None:
    """Per light and per view, residual sums taken over chunks of 2000 samples (the default
    is a million) give what the residuals of every sample at once give."""
    import reconstruct.fit_check as fit_check
    from reconstruct.cluster import sample_chunks
    from reconstruct.relight import predict

    lt = Lumitexels.load(reconstruction.lumitexels)
    projection = np.load(reconstruction.projection)
    bases = np.array(json.loads(reconstruction.bases.read_text())["bases"])
    labels, weights = projection["labels"], projection["weights"]
    predicted, known = predict(lt, labels, weights, bases)
    d = predicted - lt.value[known]
    value, view = lt.value[known].astype(np.float64), lt.view[known]
    z = d / np.maximum(lt.sigma[known].astype(np.float64), 1e-12)
    lights = np.array([int(n.split("_l")[1][:2]) for n in lt.meta["hdr_views"]])
    monkeypatch.setattr("reconstruct.cluster.CHUNK_SAMPLES", 2000)
    assert len(sample_chunks(lt)) > 10
    got = fit_check.fit_by_light(lt, labels, weights, bases)
    assert set(got["per_light"]) == {str(k) for k in np.unique(lights[view])}
    for k, entry in got["per_light"].items():
        sel = lights[view] == int(k)
        assert entry["samples"] == sel.sum()
        assert entry["rms_rel"] == pytest.approx(
            np.sqrt((d[sel] ** 2).mean() / (value[sel] ** 2).mean()), rel=1e-9)
        assert entry["rms_sigma"] == pytest.approx(np.sqrt((z[sel] ** 2).mean()), rel=1e-9)
    worst = got["worst"]
    mine = lights[view] == worst["light"]
    per_view = {v: np.sqrt((d[mine & (view == v)] ** 2).mean()
                           / (value[mine & (view == v)] ** 2).mean())
                for v in np.unique(view[mine])}
    best = max(per_view, key=per_view.get)
    assert worst["view"] == lt.meta["hdr_views"][best]
    assert worst["view_rms_rel"] == pytest.approx(per_view[best], rel=1e-9)


def test_hdr_and_reconstruct_run_with_sim_blocked(capture: Path, reconstruction,
                                                  tmp_path: Path) -> None:
    """The offline commands on a capture, in a process where the simulator cannot be
    imported: both find everything up to date."""
    import subprocess
    import sys

    from tests.test_without_sim import BLOCKED

    config = tmp_path / "reconstruct.toml"
    config.write_text('kind = "reconstruct"\nname = "test"\n[clustering]\nmaterials = 3\n'
                      "[lumitexels]\nheldout_every = 8\n")
    for args in (["hdr", str(capture)],
                 ["reconstruct", str(capture), "--mesh", str(capture / "truth" / "object.ply"),
                  "--config", str(config)]):
        run = subprocess.run([sys.executable, "-c", BLOCKED, *args], capture_output=True,
                             text=True, timeout=300, cwd=Path(__file__).resolve().parents[1])
        assert run.returncode == 0, run.stdout[-1500:] + run.stderr[-1500:]
    assert "redone: nothing" in run.stdout


def test_a_refined_basis_worse_on_the_judging_half_is_not_kept(
        capture: Path, reconstruction, tmp_path: Path, monkeypatch) -> None:
    """PFA refines each basis on half of its cluster's lumitexels and is judged on the other
    half; a refinement that is worse there must leave the initial basis in place. Here PFA
    is made to return a degenerate basis (every BRDF the first one: the span of one)."""
    import dataclasses

    import reconstruct.pfa

    real = reconstruct.pfa.pfa

    def degenerate(basis, *args, **kwargs):
        refined = real(basis, *args, **kwargs)
        return dataclasses.replace(refined, basis=np.repeat(refined.basis[:1], len(basis), 0))

    from reconstruct.reconstruction import _project

    monkeypatch.setattr(reconstruct.pfa, "pfa", degenerate)
    out = reconstruction.lumitexels.parent
    _project(CONFIG, Lumitexels.load(reconstruction.lumitexels), out / "clusters.json",
             out / "assignment.npz", tmp_path / "projection.npz", tmp_path / "bases.json", {},
             None, None)
    doc = json.loads((tmp_path / "bases.json").read_text())
    assert doc["pfa"] and not any(p["kept"] for p in doc["pfa"])
    for p in doc["pfa"]:
        assert p["heldout_error_after"] > p["heldout_error_before"]
        assert doc["bases"][p["cluster"]] == doc["bases_initial"][p["cluster"]]


def test_the_report_has_the_seeds_table_and_the_pictures(reconstruction) -> None:
    out = reconstruction.lumitexels.parent
    report = json.loads((out / "report.json").read_text())
    assert [row["model"] for row in report["table"]] == ["this run", "angels", "bird", "bust"]
    ours = report["table"][0]
    assert ours["C"] == 5 and ours["f_rms"] == reconstruction.summary["f_rms"]
    assert len(report["renders"]) == 4  # the held-out images, captured against rendered
    page = (out / "report.html").read_text()
    assert '<table id="errors">' in page and "0.0387" in page
    assert '<table id="lights">' in page and "Every light is fitted alike" in page
    assert '<table id="materials">' in page and "M = 3 given; the data show 3" in page
    assert page.count("<img ") == 3 + len(report["renders"])
    assert page.count('src="data:image/png;base64,') == page.count("<img ")


def test_a_second_run_redoes_nothing_and_a_config_change_redoes_clustering(
        capture: Path, reconstruction, tmp_path: Path) -> None:
    t0 = time.perf_counter()
    again = run(CONFIG, capture, capture / "truth" / "object.ply")
    assert again.redone == [] and time.perf_counter() - t0 < 10
    assert again.summary["C"] == reconstruction.summary["C"]
    two = CONFIG.model_copy(update={
        "clustering": CONFIG.clustering.model_copy(update={"materials": 2}),
        "projection": CONFIG.projection.model_copy(update={"pfa": False})})
    (tmp_path / "two").mkdir()
    shutil.copy2(reconstruction.lumitexels, tmp_path / "two" / reconstruction.lumitexels.name)
    other = run(two, capture, capture / "truth" / "object.ply", out=tmp_path / "two")
    assert other.redone == ["clustering", "projection", "textures", "report"]
    assert other.summary["C"] == 3
    # Two materials given for three: it completes, and says so in one line.
    assert other.summary["materials_found"] == 3 and other.summary["M"] == 2
    assert other.summary["materials_remark"].startswith(
        "the data show at least 3 materials, not the 2 given")


def test_bad_inputs_are_one_line_and_exit_2(cli, capture: Path, reconstruction,
                                            tmp_path: Path) -> None:
    mesh = capture / "truth" / "object.ply"
    code, _, err = cli("reconstruct", str(capture), "--mesh", str(tmp_path / "none.ply"))
    assert code == 2 and "none.ply: no such mesh file" in err and len(err.splitlines()) == 1
    (tmp_path / "bad.ply").write_text("not a mesh\n")
    code, _, err = cli("reconstruct", str(capture), "--mesh", str(tmp_path / "bad.ply"))
    assert code == 2 and "bad.ply" in err
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "clusters.json").write_text('{"mine": true}\n')
    shutil.copy2(reconstruction.lumitexels, foreign / "lumitexels.npz")
    code, _, err = cli("reconstruct", str(capture), "--mesh", str(mesh), "--out", str(foreign))
    assert code == 2 and "was not written by lumirig" in err
    assert (foreign / "clusters.json").read_text() == '{"mine": true}\n'
    calibration = json.loads((capture / "calibration" / "calibration.json").read_text())
    calibration["radiometry"] = None
    (tmp_path / "cal.json").write_text(json.dumps(calibration))
    code, _, err = cli("reconstruct", str(capture), "--mesh", str(mesh), "--calibration",
                       str(tmp_path / "cal.json"), "--out", str(tmp_path / "o"))
    assert code == 2 and "radiometry: missing" in err
    far = trimesh.load(mesh, process=False)
    far.apply_translation([5.0, 0, 0])
    far.export(tmp_path / "far.ply")
    code, _, err = cli("reconstruct", str(capture), "--mesh", str(tmp_path / "far.ply"),
                       "--out", str(tmp_path / "far"))
    assert code == 2 and "no lumitexel has a sample" in err
    out = reconstruction.lumitexels.parent
    written = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    with directory_lock(out, "reconstruct"):  # another run holds OUT
        code, _, err = cli("reconstruct", str(capture), "--mesh", str(mesh), "--force")
    assert code == 2 and f"is in use by pid {os.getpid()} (lumirig reconstruct)" in err
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == written


@pytest.mark.parametrize("edit, key", [
    (lambda c: c["camera"].update(K="abc"), "camera.K"),
    (lambda c: c["camera"]["K"][0].__setitem__(0, float("nan")), "camera.K[0][0]"),
    (lambda c: c["views"][1]["cam_from_object"][2].__setitem__(3, float("nan")),
     "views[1].cam_from_object[2][3]"),
    (lambda c: c["lights"][0].update(position_world_m=[0.1, 0.2]), "lights[0].position_world_m"),
    (lambda c: c["camera"].update(width=-640), "camera.width"),
    (lambda c: c["radiometry"]["lights"][0].update(k_dn_per_s="bright"),
     "radiometry.lights[0].k_dn_per_s"),
])
def test_a_hand_edited_calibration_is_one_line_naming_the_key(cli, capture: Path, tmp_path: Path,
                                                              edit, key: str) -> None:
    """Wrong types and NaN in calibration.json gave 5 tracebacks, a NaN pose blamed on the
    mesh."""
    calibration = json.loads((capture / "calibration" / "calibration.json").read_text())
    edit(calibration)
    bad = tmp_path / "cal.json"
    bad.write_text(json.dumps(calibration))
    code, _, err = cli("reconstruct", str(capture), "--mesh", str(capture / "truth" / "object.ply"),
                       "--calibration", str(bad), "--out", str(tmp_path / "o"))
    assert code == 2 and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1 and f"cal.json: {key}" in err
    assert not (tmp_path / "o").exists()


def test_a_terminated_run_stops_cleanly_and_leaves_no_partial_file(capture: Path,
                                                                  tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys

    out = tmp_path / "interrupted"
    exe = Path(sys.executable).parent / "lumirig"
    proc = subprocess.Popen([str(exe), "reconstruct", str(capture), "--mesh",
                             str(capture / "truth" / "object.ply"), "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # the run has begun once its output folder exists
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err
    assert not [p for p in out.iterdir() if p.name.startswith(".tmp-")]


def test_the_report_pages_load_in_headless_chromium(reconstruction, capture: Path,
                                                    tmp_path: Path) -> None:
    """The reconstruction's report.html and a demo report.html built from the same run load
    in Chromium without console errors or failed loads; the tables are in the DOM and the
    screenshot shows the pictures (colour), not broken-image icons."""
    from rig import __version__
    from rig.cli.demo_report import CALIBRATION_ROWS, write_demo_report
    from tests.browser import chromium, colourful, load

    if chromium() is None:
        pytest.skip("chromium is not installed (make system-deps installs it)")
    out = reconstruction.lumitexels.parent
    calibration = capture / "calibration" / "calibration.json"  # made of truth: no errors
    metrics = {"software": {"lumirig": __version__}, "scale": "test", "seed": 0,
               "timings_s": {"reconstruct": 1.0, "total": 1.0},
               "calibration": {key: 0.0 for key, _, _ in CALIBRATION_ROWS}}
    stages = [("reconstruction", f"L {reconstruction.summary['L']}", "-")]
    demo = write_demo_report(tmp_path, metrics, stages,
                             [["reconstruct", "1.0", "900", "this run", "1.0"]], calibration,
                             out)
    for page, tables in ((out / "report.html", ["errors"]),
                         (demo, ["stages", "timings", "calibration", "errors"])):
        got = load(page, tmp_path / f"{page.parent.name}.png")
        problems = [line for line in got.log.splitlines()
                    if "CONSOLE" in line or "Failed to load" in line or "ERR_" in line]
        assert problems == [], problems
        for table in tables:
            assert f'<table id="{table}">' in got.dom
        assert got.dom.count("<tr>") >= 5
        assert got.dom.count("<img ") == page.read_text().count("<img ")
        assert colourful(got.screenshot) > 0.01, "the pictures are drawn"


@pytest.mark.slow
def test_a_calibration_with_one_led_1_m_off_reconstructs_with_a_warning_naming_it(
        cli, capture: Path, tmp_path: Path, caplog) -> None:
    """End to end: the capture's calibration with LED 1 moved 1 m. `reconstruct` completes
    (exit 0) and warns in one line that light 1 does not fit, naming its worst view;
    `bases.json` carries the same finding."""
    cal = json.loads((capture / "calibration" / "calibration.json").read_text())
    light = next(e for e in cal["lights"] if e["index"] == 1)
    light["position_world_m"][0] += 1.0
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(cal))
    config = tmp_path / "reconstruct.toml"
    config.write_text('kind = "reconstruct"\nname = "test"\n[clustering]\nmaterials = 3\n')
    with caplog.at_level("WARNING", logger="lumirig.reconstruct"):
        code, out, err = cli("reconstruct", str(capture), "--mesh",
                             str(capture / "truth" / "object.ply"), "--calibration",
                             str(path), "--config", str(config), "--out", str(tmp_path / "rec"))
    assert code == 0, err
    said = out + err + caplog.text
    lines = [line for line in said.splitlines() if "light 1" in line]
    assert lines and "_l01" in lines[0], said
    fit = json.loads((tmp_path / "rec" / "bases.json").read_text())["summary"]["fit_by_light"]
    assert fit["misfit"] and fit["worst"]["light"] == 1
