"""The reconstruction stage: HDR images, ``calibration.json`` and a mesh in; lumitexels,
clusters and the per-lumitexel assignment out (``docs/formats.md``, "Reconstruction").

Each step is skipped when its output exists with the same inputs, config and software
version: ``lumitexels.npz`` (resampling), ``clusters.json`` with ``assignment.npz``
(fitting and clustering). Outputs are written atomically; a file in OUT that lumirig did not
write is never replaced.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from reconstruct.brdf_error import ErrorMetric
from reconstruct.chunk_map import ChunkMap
from reconstruct.cluster import (
    ClusterSettings,
    assign_all,
    choose_subset,
    refit_on_sample,
    rms_under,
)
from reconstruct.config import ReconstructConfig
from reconstruct.heap import release_free_memory
from reconstruct.inputs import load_inputs
from reconstruct.lafortune import Lafortune
from reconstruct.lumitexels import Lumitexels, save_npz
from rig import __version__
from rig.atomic import sha256_file, write_atomic
from rig.errors import LumirigError
from rig.lock_file import directory_lock

if TYPE_CHECKING:
    from reconstruct.material_count import CountRule

log = logging.getLogger("lumirig.reconstruct")
FORMAT_VERSION = 1
LUMITEXELS, CLUSTERS, ASSIGNMENT = "lumitexels.npz", "clusters.json", "assignment.npz"
HELDOUT = "heldout.npz"
PROJECTION, BASES = "projection.npz", "bases.json"
TEXTURES, BASE_COLOUR, GLB = "textures.exr", "base_colour.png", "object.glb"


@dataclass(frozen=True)
class Outputs:
    """What the stage wrote: paths, which steps were up to date, and the summary."""

    lumitexels: Path
    clusters: Path
    assignment: Path
    projection: Path
    bases: Path
    redone: list[str]
    summary: dict[str, Any]


def load_mesh(path: Path):
    """A triangle mesh file (PLY, OBJ, STL, glTF, ...) in the object frame, metres, with the
    vertex normals it carries (shading uses them; computed from the faces when it has none)."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise LumirigError(f"{path}: no such mesh file")
    try:
        # A file of one mesh keeps the vertex normals it carries (force="mesh" drops them);
        # a scene of several is joined into one.
        mesh = trimesh.load(path, process=False)
        if not isinstance(mesh, trimesh.Trimesh):
            mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise LumirigError(f"{path}: not a mesh file trimesh can read ({exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise LumirigError(f"{path}: expected a triangle mesh, found no triangles")
    if not np.all(np.isfinite(mesh.vertices)):
        raise LumirigError(f"{path}: vertices: expected finite coordinates, found NaN or inf")
    return mesh


def _guard(path: Path, ours: bool) -> None:
    if path.exists() and not ours:
        raise LumirigError(f"{path}: exists and was not written by lumirig reconstruct; "
                           "choose another --out (lumirig never replaces files it did not "
                           "create)")


def _old_lumitexels(path: Path) -> dict[str, Any] | None:
    """The meta of the lumitexel file at ``path``, None where there is none of ours: only
    the meta, so that a rerun does not hold the old samples while it resamples."""
    if not path.exists():
        return None
    try:
        return Lumitexels.read_meta(path)
    except LumirigError:
        return None


def _old_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) and data.get("format_version") == FORMAT_VERSION \
        else None


def run(config: ReconstructConfig, capture_dir: Path, mesh_path: Path, out: Path | None = None,
        calibration_path: Path | None = None, progress=None,
        force: bool = False, chunks: ChunkMap | None = None) -> Outputs:
    """Resample, fit and cluster the object of ``capture_dir`` on the mesh ``mesh_path``.

    ``out`` defaults to ``DIR/reconstruction``; ``calibration_path`` to the capture's
    ``calibration/calibration.json``; ``progress`` (optional) is called with (stage, done,
    total); ``force`` redoes every step; ``chunks`` runs the pieces of resampling,
    assignment and projection (default: in this process; the results do not depend on it).
    OUT is locked while it runs: a second reconstruction into it is refused naming the first.
    """
    capture_dir = Path(capture_dir)
    out = Path(out) if out is not None else capture_dir / "reconstruction"
    if out.exists() and not out.is_dir():
        raise LumirigError(f"{out}: --out must be a directory, found a file")
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        with directory_lock(out, "reconstruct"):
            return _run(config, capture_dir, mesh_path, out, calibration_path, progress,
                        force, chunks)
    except LumirigError:
        if made and not any(out.iterdir()):
            out.rmdir()  # refused before writing anything: leave no empty folder behind
        raise


def _run(config: ReconstructConfig, capture_dir: Path, mesh_path: Path, out: Path,
         calibration_path: Path | None, progress, force: bool,
         chunks: ChunkMap | None) -> Outputs:
    """:func:`run` with OUT locked."""
    inputs = load_inputs(capture_dir, calibration_path)
    mesh = load_mesh(mesh_path)
    redone: list[str] = []
    timings: dict[str, float] = {}
    stamp = {"inputs": inputs.digest, "mesh_sha256": sha256_file(Path(mesh_path)),
             "config": config.lumitexels.model_dump(mode="json"),
             "software": {"lumirig": __version__}}
    lt_path = out / LUMITEXELS
    old = _old_lumitexels(lt_path)
    _guard(lt_path, old is not None)
    if old is not None and old.get("stamp") == stamp and not force:
        lumitexels = Lumitexels.load(lt_path)
    else:
        from reconstruct.mesh_check import check_mesh
        from reconstruct.provenance import recorded_paths
        from reconstruct.resample import resample

        cal_path = Path(calibration_path or capture_dir / "calibration" / "calibration.json")
        mesh_check = check_mesh(mesh, Path(mesh_path), capture_dir, inputs.camera, inputs.views,
                                cal_path)
        t0 = time.perf_counter()
        lumitexels, heldout = resample(mesh, inputs, config.lumitexels, progress, chunks)
        extra = {"stamp": stamp, **recorded_paths(capture_dir, mesh_path),
                 "skipped_images": inputs.skipped, "mesh_check": mesh_check}
        if heldout is not None:
            _guard(out / HELDOUT, _old_lumitexels(out / HELDOUT) is not None)
            heldout.meta.update(extra)
            heldout.save(out / HELDOUT)
        elif (out / HELDOUT).exists() and _old_lumitexels(out / HELDOUT) is not None:
            (out / HELDOUT).unlink()  # ours, and stale: this run holds nothing out
        lumitexels.meta.update(extra)
        lumitexels.save(lt_path)
        del heldout  # saved; the held-out figures read it back
        release_free_memory()
        timings["resampling"] = time.perf_counter() - t0
        redone.append("resampling")
    if len(lumitexels) == 0 or lumitexels.n_samples == 0:
        raise LumirigError(f"{mesh_path}: no lumitexel has a sample: does the mesh lie where "
                           "the calibrated cameras see the object (object frame, metres)?")
    cl_path, as_path = out / CLUSTERS, out / ASSIGNMENT
    old_clusters = _old_json(cl_path)
    _guard(cl_path, old_clusters is not None)
    _guard(as_path, old_clusters is not None or not as_path.exists())
    cl_stamp = {"lumitexels": lumitexels.meta["stamp"],
                "lumitexels_sha256": sha256_file(lt_path),
                "config": config.model_dump(mode="json", include={"seed", "fitting",
                                                                  "clustering", "lumitexels"}),
                "software": {"lumirig": __version__}}
    if old_clusters is not None and old_clusters.get("stamp") == cl_stamp and \
            as_path.exists() and not force:
        summary = old_clusters["summary"]
    else:
        t0 = time.perf_counter()
        summary = _cluster(config, lumitexels, cl_path, as_path, cl_stamp, progress, chunks)
        timings["clustering"] = time.perf_counter() - t0
        redone.append("clustering")
    pj_path, bs_path = out / PROJECTION, out / BASES
    old_bases = _old_json(bs_path)
    _guard(bs_path, old_bases is not None)
    _guard(pj_path, old_bases is not None or not pj_path.exists())
    pj_stamp = {"clusters_sha256": sha256_file(cl_path), "assignment_sha256": sha256_file(as_path),
                "config": config.projection.model_dump(mode="json"),
                "software": {"lumirig": __version__}}
    if old_bases is not None and old_bases.get("stamp") == pj_stamp and pj_path.exists() \
            and not force:
        projected = old_bases["summary"]
    else:
        t0 = time.perf_counter()
        projected = _project(config, lumitexels, cl_path, as_path, pj_path, bs_path,
                             pj_stamp, progress, chunks)
        timings["projection"] = time.perf_counter() - t0
        redone.append("projection")
    tx_stamp = {"projection_sha256": sha256_file(pj_path), "bases_sha256": sha256_file(bs_path),
                "mesh_sha256": stamp["mesh_sha256"], "texture_size": config.texture_size,
                "software": {"lumirig": __version__}}
    tx_path = out / TEXTURES
    old_meta = _old_exr_meta(tx_path)
    _guard(tx_path, old_meta is not None)
    for name in (BASE_COLOUR, GLB):
        _guard(out / name, old_meta is not None or not (out / name).exists())
    if old_meta is not None and old_meta.get("stamp") == tx_stamp and not force and \
            all((out / n).exists() for n in (BASE_COLOUR, GLB)):
        textured = old_meta["summary"]
    else:
        t0 = time.perf_counter()
        textured = _textures(config, mesh, lumitexels, pj_path, bs_path, out, tx_stamp)
        timings["textures"] = time.perf_counter() - t0
        redone.append("textures")
    summary = {**summary, **projected, **textured, **_heldout(out, pj_path, bs_path, config),
               "timings_s": timings}
    old_report = _old_json(out / "report.json")
    _guard(out / "report.json", old_report is not None)
    _guard(out / "report.html", old_report is not None or not (out / "report.html").exists())
    if redone or old_report is None or not (out / "report.html").exists():
        t0 = time.perf_counter()
        _report(out, summary, config, inputs)
        timings["report"] = time.perf_counter() - t0
        redone.append("report")
    return Outputs(lt_path, cl_path, as_path, pj_path, bs_path, redone, summary)


def _project(config: ReconstructConfig, lumitexels: Lumitexels, cl_path: Path,
             as_path: Path, pj_path: Path, bs_path: Path, stamp: dict[str, Any],
             progress, chunks: ChunkMap | None) -> dict[str, Any]:
    from reconstruct.fit_check import fit_by_light, misfit_line
    from reconstruct.pfa import pfa, projection_error
    from reconstruct.projection import cluster_adjacency, cluster_bases, project
    from reconstruct.threads import thread_map

    metric = _metric(config)
    pc = config.projection
    params = np.array([c["params"] for c in json.loads(cl_path.read_text())["clusters"]])
    labels = np.load(as_path)["labels"]
    adjacency = cluster_adjacency(lumitexels.position, labels, len(params), seed=config.seed)
    initial = cluster_bases(params, pc.basis_size, adjacency)
    first = project(lumitexels, labels, initial, metric, pc.min_samples, pc.weight_prior,
                    progress, chunks)
    bases, refined = initial, []
    if pc.pfa and metric.intensity_weight == 1.0:
        rng = np.random.default_rng(config.seed)
        bases = initial.copy()
        halves = []
        for j in range(len(bases)):
            members = np.nonzero((labels == j) & (lumitexels.counts >= pc.min_samples))[0]
            if len(members) < 4 * pc.basis_size:
                continue
            # Half refines the basis, half judges it (by the plain error the RMS figures
            # report): with few samples per lumitexel the weights can follow noise, and a
            # basis tuned to that would generalize worse.
            members = rng.permutation(members)[: 2 * pc.pfa_lumitexels]
            halves.append((j, np.sort(members[::2]), np.sort(members[1::2])))

        lock, done = threading.Lock(), []

        def refine(half: tuple[int, np.ndarray, np.ndarray]) -> dict[str, Any]:
            j, fit_on, judge = half
            result = pfa(initial[j], lumitexels.samples(fit_on), len(fit_on), metric,
                         max_rounds=pc.pfa_rounds, prior=pc.weight_prior)
            held = lumitexels.samples(judge)
            before = projection_error(initial[j], held, len(judge), metric, False,
                                      pc.weight_prior)
            after = projection_error(result.basis, held, len(judge), metric, False,
                                     pc.weight_prior)
            if after < before:
                bases[j] = result.basis
            if progress:
                with lock:
                    done.append(j)
                    progress("pfa", len(done), len(halves))
            return {"cluster": j, "lumitexels": len(fit_on), "rounds": result.rounds,
                    "error_before": result.error_before, "error_after": result.error_after,
                    "heldout_error_before": before, "heldout_error_after": after,
                    "kept": bool(after < before)}

        # The clusters' refinements are independent; Ceres lets go of the GIL while it
        # solves, so they run side by side.
        refined = thread_map(refine, halves)
        final = project(lumitexels, labels, bases, metric, pc.min_samples, pc.weight_prior,
                        progress, chunks)
    elif pc.pfa:
        log.warning("reconstruct: PFA skipped: it needs fitting.intensity_weight = 1")
        final = first
    else:
        final = first
    fit = fit_by_light(lumitexels, labels, final.weights, bases)
    if (line := misfit_line(fit)) is not None:
        log.warning("reconstruct: %s", line)
    summary = {"B": pc.basis_size, "p_rms": first.rms, "p_rms_rel": first.rms_rel,
               "f_rms": final.rms, "f_rms_rel": final.rms_rel,
               "fallback": int(final.fallback.sum()), "fit_by_light": fit}
    save_npz(pj_path, {"labels": labels, "weights": final.weights.astype(np.float32),
                       "weights_before_pfa": first.weights.astype(np.float32),
                       "fallback": final.fallback})
    doc = {"format_version": FORMAT_VERSION, "software": {"lumirig": __version__},
           "config": config.model_dump(mode="json"), "stamp": stamp,
           "model": "Lafortune vectors as in clusters.json; a lumitexel's BRDF is "
                    "sum_k weights[k] * bases[cluster][k]",
           "bases": bases.tolist(), "bases_initial": initial.tolist(), "pfa": refined,
           "summary": summary}
    write_atomic(bs_path, json.dumps(doc, indent=1).encode() + b"\n")
    return summary


def _report(out: Path, summary: dict[str, Any], config: ReconstructConfig, inputs) -> None:
    """Render the held-out images (or the first image, when none is held out) beside their
    captures, and write report.json and report.html."""
    from reconstruct.relit_views import Relightable, render_view
    from reconstruct.report import write_report

    names = summary.get("heldout_views") or [inputs.images[0].path.name]
    source = Relightable.load(out, inputs)
    renders = []
    for name in names[:4]:
        view, light = f"object/{name[:4]}", int(name.split("_l")[1][:2])
        rendered = render_view(source, view, light)
        renders.append((f"{view}, LED {light}", rendered.compare, rendered.rms_vs_captured))
    write_report(out, summary, config.model_dump(mode="json"), renders)


def _old_exr_meta(path: Path) -> dict[str, Any] | None:
    from rig.exr import read_exr_meta

    if not path.is_file():
        return None
    try:
        meta = read_exr_meta(path)
    except Exception:  # not an EXR at all: not ours
        return None
    return meta if meta.get("format_version") == FORMAT_VERSION and "stamp" in meta else None


def _textures(config: ReconstructConfig, mesh, lumitexels: Lumitexels, pj_path: Path,
              bs_path: Path, out: Path, stamp: dict[str, Any]) -> dict[str, Any]:
    from reconstruct.picture import png_bytes
    from reconstruct.textures import (
        Atlas,
        base_colour_image,
        nearest_lumitexel,
        texels,
        texture_maps,
        textured_mesh,
    )
    from rig.exr import write_exr

    projection = np.load(pj_path)
    bases = np.array(json.loads(bs_path.read_text())["bases"])
    atlas = Atlas.of(mesh, config.texture_size)
    grid = texels(mesh, atlas, config.texture_size)
    nearest = nearest_lumitexel(lumitexels.position,
                                np.vstack([grid.point, np.asarray(mesh.triangles_center)]))
    maps = texture_maps(grid, nearest[:len(grid.point)], projection["labels"],
                        projection["weights"], bases)
    unseen_faces = nearest[len(grid.point):] < 0
    summary = {"texture_size": config.texture_size, "texels_on_mesh": len(grid.index),
               "texels_unknown": int(maps["unknown_on_mesh"].sum()),
               "faces_unknown": int(unseen_faces.sum())}
    channels: dict[str, np.ndarray] = {"cluster": maps["cluster"], "known": maps["known"]}
    for k in range(maps["weights"].shape[2]):
        channels[f"weight{k}"] = maps["weights"][:, :, k]
    for name in ("diffuse", "cxy", "cz", "n"):
        for c, letter in enumerate("RGB"):
            channels[f"{name}.{letter}"] = maps[name][:, :, c]
    write_exr(out / TEXTURES, channels, {
        "format_version": FORMAT_VERSION, "software": {"lumirig": __version__},
        "config": config.model_dump(mode="json"), "stamp": stamp, "summary": summary,
        "layout": "row 0 is v = 1 (top), column 0 is u = 0; see docs/formats.md"})
    image = base_colour_image(maps)
    write_atomic(out / BASE_COLOUR, png_bytes(image))
    extras = {"lumirig": {
        "software": __version__, "model": "lafortune",
        "brdf": "f_r = rho_d / pi + sum over lobes of (Cxy (ux vx + uy vy) + Cz uz vz)^N, per "
                "colour channel; each texel's BRDF is the weighted sum of its cluster's basis",
        "textures": {"file": TEXTURES, "channels": sorted(channels)},
        "bases": bases.tolist(), "summary": summary}}
    glb = textured_mesh(mesh, atlas, image, extras).export(file_type="glb")
    write_atomic(out / GLB, glb)
    return summary


def _heldout(out: Path, pj_path: Path, bs_path: Path,
             config: ReconstructConfig) -> dict[str, Any]:
    """RMS of the reconstruction's prediction against the held-out images' samples."""
    from reconstruct.relight import predict

    path = out / HELDOUT
    if config.lumitexels.heldout_every == 0 or not path.exists():
        return {"heldout_rms": None, "heldout_rms_rel": None, "heldout_samples": 0}
    heldout = Lumitexels.load(path)
    projection = np.load(pj_path)
    bases = np.array(json.loads(bs_path.read_text())["bases"])
    predicted, known = predict(heldout, projection["labels"], projection["weights"], bases)
    value = heldout.value[known].astype(np.float64)
    d = predicted - value
    rms = float(np.sqrt((d**2).mean())) if len(d) else float("nan")
    scale = float(np.sqrt((value**2).mean())) if len(d) else float("nan")
    return {"heldout_rms": rms, "heldout_rms_rel": rms / scale if scale > 0 else None,
            "heldout_samples": int(known.sum()), "heldout_views": heldout.meta["heldout_views"]}


def _metric(config: ReconstructConfig) -> ErrorMetric:
    return ErrorMetric(config.fitting.intensity_weight, config.fitting.sigma_floor_rel)


def given_materials(config: ReconstructConfig) -> int | None:
    """The material count the config gives, None for "auto" (from the data)."""
    materials = config.clustering.materials
    return None if materials == "auto" else int(materials)


def clustering_settings(config: ReconstructConfig) -> tuple[ClusterSettings, CountRule]:
    """The clustering's settings and the rule that judges its splits, from ``config``."""
    from reconstruct.material_count import CountRule

    cc = config.clustering
    settings = ClusterSettings(clusters=2 * (given_materials(config) or 1) - 1,
                               lobes=config.fitting.lobes, tau=cc.split_tau,
                               max_rounds=cc.max_split_iterations,
                               settled=cc.settled_fraction,
                               max_iterations=config.fitting.max_iterations,
                               max_samples=config.fitting.max_samples)
    rule = CountRule(cc.material_gain, cc.material_share, cc.material_lookahead,
                     config.projection.basis_size, config.projection.weight_prior)
    return settings, rule


def _cluster(config: ReconstructConfig, lumitexels: Lumitexels, cl_path: Path,
             as_path: Path, stamp: dict[str, Any], progress,
             chunks: ChunkMap | None) -> dict[str, Any]:
    metric = _metric(config)
    rng = np.random.default_rng(config.seed)
    subset = choose_subset(lumitexels, config.clustering.subset_fraction,
                           config.lumitexels.min_samples, rng,
                           maximum=config.clustering.subset_max)
    if len(subset) == 0:
        raise LumirigError(f"no lumitexel has {config.lumitexels.min_samples} samples "
                           "(lumitexels.min_samples): capture more angles or LEDs, or lower it")
    from reconstruct.material_count import count_and_cluster

    settings, rule = clustering_settings(config)
    given = given_materials(config)
    state, count = count_and_cluster(lumitexels, subset, metric, settings, given, rule,
                                     progress)
    remark = count.remark()
    if remark is not None:
        log.warning("reconstruct: %s", remark)
    fits = refit_on_sample(state.fits, lumitexels, metric, settings, rng,
                           config.clustering.refit_lumitexels)
    params = np.stack([f.params for f in fits])
    from reconstruct.lobe_peak import unphysical

    unphysical_clusters, unphysical_remark = unphysical(params)
    if unphysical_remark is not None:
        log.warning("reconstruct: %s", unphysical_remark)
    labels, errors, assigned = assign_all(params, lumitexels, metric, progress, chunks)
    one_rms = rms_under(state.first.params[None], np.where(labels >= 0, 0, -1), lumitexels,
                        metric)
    c_rms = rms_under(params, labels, lumitexels, metric)
    counts = lumitexels.counts
    summary = {
        "T": int(lumitexels.meta.get("faces", 0)),
        "V": len(lumitexels.meta.get("views", [])),
        "L": len(lumitexels),
        "R": float(counts.mean()) if len(counts) else 0.0,
        "C": len(params),
        "M": count.chosen, "materials_found": count.found,
        "materials_given": given, "materials_remark": remark,
        "material_count": count.to_json(),
        "one_rms": one_rms[0], "one_rms_rel": one_rms[1],
        "c_rms": c_rms[0], "c_rms_rel": c_rms[1],
        "subset": len(subset),
        "unassigned": int((labels < 0).sum()),
        "assignment": {"decided": float(assigned.decided.mean()) if len(assigned.decided)
                       else None, "brightness_spread": assigned.spread.tolist()},
        "faces_covered": lumitexels.meta.get("faces_covered"),
        "mesh_check": lumitexels.meta.get("mesh_check"),
        "unphysical_clusters": unphysical_clusters, "unphysical_remark": unphysical_remark,
    }
    clusters = []
    for c, fit in enumerate(fits):
        brdf = Lafortune.from_vector(fit.params)
        clusters.append({
            "index": c, "lumitexels": int((labels == c).sum()),
            "subset_lumitexels": int((state.labels == c).sum()),
            "params": fit.params.tolist(),
            "rho_d": brdf.rho_d.tolist(), "cxy": brdf.cxy.tolist(), "cz": brdf.cz.tolist(),
            "n": brdf.n.tolist(), "covariance": fit.covariance.tolist(),
            "reduced_chi2": fit.reduced_chi2, "converged": fit.converged,
        })
    doc = {
        "format_version": FORMAT_VERSION, "software": {"lumirig": __version__},
        "config": config.model_dump(mode="json"), "stamp": stamp,
        "model": {"family": "lafortune", "lobes": config.fitting.lobes,
                  "params": "rho_d RGB, then per lobe Cxy RGB, Cz RGB, N RGB",
                  "units": "1/sr; f = rho_d / pi + sum_k max(0, Cxy (u.v - uz vz) + "
                           "Cz uz vz)^N per channel"},
        "error": {"intensity_weight": metric.intensity_weight,
                  "sigma_floor_rel": metric.sigma_floor_rel,
                  "definition": "see reconstruct.brdf_error and docs/formats.md"},
        "clusters": clusters, "history": state.history, "summary": summary,
    }
    save_npz(as_path, {"labels": labels, "errors": errors.astype(np.float32),
                       "subset": subset, "subset_labels": state.labels})
    write_atomic(cl_path, json.dumps(doc, indent=1).encode() + b"\n")
    return summary
