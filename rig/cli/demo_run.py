"""What ``lumirig demo`` runs: the whole pipeline on the simulated rig, through the real drivers
(capture, HDR, calibration, the object scanned by the simulated scanner and registered by its
silhouettes, reconstruction on the registered scan), with the accuracy of each stage against
the simulator's truth, which the evaluation alone reads; ``metrics.json`` and
``report.html``."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from calibration import calibrate
from reconstruct import geometry, reconstruction
from reconstruct.lumitexels import Lumitexels
from reconstruct.relight import predict
from reconstruct.relit_views import Relightable
from rig import __version__
from rig.atomic import write_atomic
from rig.capture_dir import CaptureDir
from rig.cli import capture_cmd
from rig.cli.config_kinds import load_any
from rig.cli.demo_cmd import DemoScene, Scale
from rig.cli.demo_report import write_demo_report
from rig.cli.seed_table import seed_table
from rig.cli.stage_times import StageTimes
from rig.errors import ConfigError
from rig.exr import read_exr, read_exr_meta
from sim.calibration_errors import calibration_errors, calibration_z_scores
from sim.material_map import write_material_maps
from sim.reconstruction_errors import cluster_errors, lumitexel_brdf_errors
from sim.registration_errors import registration_errors
from sim.relight_errors import relight_errors
from sim.scanner import ScannerSettings, scan_object
from sim.scene_config import PROCEDURAL
from sim.truth import material_field
from sim.virtual_rig import load_scene

FULL_SIZE = (2048, 1536)


class Stages:
    """The demo's rows (stage, result, against truth), for the console and the report."""

    def __init__(self) -> None:
        self.rows: list[tuple[str, str, str]] = []

    def add_row(self, stage: str, result: str, truth: str) -> None:
        """One stage's row."""
        self.rows.append((stage, result, truth))

    def rich(self, title: str) -> Table:
        """The rows as a console table."""
        table = Table(title=title)
        for col in ("stage", "result", "against truth"):
            table.add_column(col)
        for row in self.rows:
            table.add_row(*row)
        return table


def _replace(text: str, pattern: str, value: str, where: Path) -> str:
    new, n = re.subn(pattern, value, text, count=1, flags=re.MULTILINE)
    if n != 1:
        raise ConfigError(f"{where}: the demo expects a line matching {pattern!r} to change")
    return new


def demo_configs(configs: Path, into: Path, scale: Scale, seed: int,
                 scene_name: DemoScene = DemoScene.default) -> tuple[Path, Path]:
    """The rig config and the scene of this demo run, written into ``into`` from the shipped
    ones with the seed and (full scale) the image size set; rewritten only when their content
    changes, so a rerun resumes the same session. The plan is the scale's for the default
    scene and the scene's own (``session/NAME.toml``) for a figurine. Returns (rig, plan)."""
    rig_src = configs / "rig" / "sim.toml"
    scene_src = configs / "scene" / f"{scene_name.value}.toml"
    scene_text = scene_src.read_text()
    if scale is Scale.full:
        w, h = FULL_SIZE
        factor = w / 1280
        for key, value in (("width", w), ("height", h)):
            scene_text = _replace(scene_text, rf"^{key} = \d+$", f"{key} = {value}", scene_src)
        for key in ("fx", "fy", "cx", "cy"):
            m = re.search(rf"^{key} = ([0-9.]+)$", scene_text, flags=re.MULTILINE)
            if m:
                scene_text = _replace(scene_text, rf"^{key} = [0-9.]+$",
                                      f"{key} = {float(m.group(1)) * factor}", scene_src)
    scene_text = _replace(scene_text, r"^seed = \d+$", f"seed = {seed}", scene_src)
    into.mkdir(parents=True, exist_ok=True)
    scene = into / "scene.toml"
    mesh = re.search(r'^mesh = "([^"]+)"$', scene_text, flags=re.MULTILINE)
    if mesh and mesh.group(1) not in PROCEDURAL and not Path(mesh.group(1)).is_absolute():
        scene_text = _replace(scene_text, r'^mesh = "[^"]+"$',
                              f'mesh = "{(scene_src.parent / mesh.group(1)).resolve()}"',
                              scene_src)
    rig_text = _replace(rig_src.read_text(), r'^scene = "[^"]+"$',
                        f'scene = "{scene.resolve()}"', rig_src)
    rig_text = _replace(rig_text, r"^seed = \d+$", f"seed = {seed}", rig_src)
    rig = into / "rig.toml"
    for path, text in ((scene, scene_text), (rig, rig_text)):
        if not path.is_file() or path.read_text() != text:
            write_atomic(path, text.encode())
    if scene_name is not DemoScene.default:
        return rig, configs / "session" / f"{scene_name.value}.toml"
    return rig, configs / "session" / ("quick.toml" if scale is Scale.quick else "full.toml")


def _scan(scene, path: Path, truth_path: Path, seed: int) -> dict:
    """The simulated scanner's scan of the scene's object at ``path`` (made once; a rerun
    reuses it) and its truth."""
    if not path.is_file() or not truth_path.is_file():
        result = scan_object(scene.scanned_surface(), ScannerSettings(), seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, result.mesh.export(file_type="ply"))
        write_atomic(truth_path, json.dumps(result.truth(), indent=1).encode() + b"\n")
    return json.loads(truth_path.read_text())


def _shots(capture_dir: Path) -> int:
    """Shots journaled in ``capture_dir`` so far (0 before it exists)."""
    if not (capture_dir / "capture.json").is_file():
        return 0
    return len(CaptureDir.open(capture_dir).shots())


def run_demo(out: Path, scale: Scale, seed: int, configs: Path,
             scene_name: DemoScene = DemoScene.default) -> None:
    """The whole simulated session into ``out`` (see :func:`rig.cli.demo_cmd.demo`)."""
    console = Console(soft_wrap=True)
    files = sorted(configs.glob("**/*.toml"))
    for path in files:
        load_any(path)
    console.print(f"[green]ok[/] {len(files)} configs valid")
    rig_file, plan_file = demo_configs(configs, out / "configs", scale, seed, scene_name)
    capture_dir = out / "capture"
    times = StageTimes.load(out)
    start = time.monotonic()
    shots_before = _shots(capture_dir)
    capture_cmd.capture(rig_file, plan_file, capture_dir, dry_run=True)
    capture_cmd.capture(rig_file, plan_file, capture_dir, dry_run=False)
    times.record("capture", time.monotonic() - start, _shots(capture_dir) > shots_before)
    start = time.monotonic()
    merged = capture_cmd.hdr(capture_dir, force=False)
    times.record("hdr", time.monotonic() - start, merged.merged > 0)
    start = time.monotonic()
    _, calib_config = load_any(configs / "calibration" / "default.toml", expect="calibration")
    with console.status("calibrating"):
        calibrated = calibrate.run(calib_config, capture_dir)
    times.record("calibrate", time.monotonic() - start, not calibrated.up_to_date)
    scene = load_scene(load_any(rig_file, expect="rig")[1], rig_file)
    scan = _scan(scene, out / "scan" / "scan.ply", capture_dir / "truth" / "scan.json", seed)
    start = time.monotonic()
    with console.status("masks, visual hull, registering the scan by its silhouettes"):
        geo = geometry.run(capture_dir, out / "scan" / "scan.ply", "mm")
    times.record("register", time.monotonic() - start, not geo.up_to_date)
    start = time.monotonic()
    rec_file = configs / "reconstruct" / f"{scene_name.value}.toml"
    _, rec_config = load_any(rec_file if rec_file.is_file() else
                             configs / "reconstruct" / "default.toml", expect="reconstruct")
    with console.status("reconstructing (resampling, fitting, clustering, projection)"):
        rec = reconstruction.run(rec_config, capture_dir, geo.mesh)
    times.record("reconstruct", time.monotonic() - start, bool(rec.redone))

    cap = CaptureDir.open(capture_dir)
    truth = json.loads((capture_dir / "truth" / "truth.json").read_text())
    shots = cap.shots()
    shot_truth = {}
    for line in (capture_dir / "truth" / "shots.jsonl").read_text().splitlines():
        entry = json.loads(line)
        shot_truth[entry["label"]] = entry
    at = {k: shot_truth[k.relpath()] for k in shots}
    angle_err = max(abs(((at[k]["plate_angle_deg"] - truth["views"][k.angle]["angle_deg"])
                         + 180) % 360 - 180) for k in shots if k.part != "intrinsics")
    moving = sum(bool(t["plate_moving"]) for t in at.values())
    exposure_dev = max(abs(t["exposure_s"] / t["exposure_nominal_s"] - 1) for t in at.values())
    problems = cap.verify()
    sat = []
    for exr in sorted((capture_dir / "hdr").rglob("*.exr")):
        fraction = read_exr_meta(exr).get("saturated_fraction")  # a header, not 75 MB of pixels
        sat.append(float(read_exr(exr)[0]["saturated"].mean() if fraction is None else fraction))
    table = Stages()
    table.add_row("configs", f"{len(files)} valid", "-")
    table.add_row("devices + capture", f"{len(shots)} shots journaled, files verified: "
                  f"{'ok' if not problems else problems[0]}",
                  f"worst plate angle error at exposure {angle_err:.4f} deg; {moving} shots "
                  "while moving")
    table.add_row("camera", "exposure used vs nominal",
                  f"worst deviation {exposure_dev * 100:.2f}% (third-stop shutter + jitter)")
    table.add_row("HDR merge", f"{len(sat)} EXR views",
                  f"saturated-everywhere pixels: {np.mean(sat) * 100:.3f}% on average")
    calib = json.loads(calibrated.calibration.read_text())
    errors = calibration_errors(calib, truth)
    z_scores = {kind: z.tolist() for kind, z in calibration_z_scores(calib, truth).items()}
    table.add_row("calibration: camera", f"RMS {errors['intrinsics_rms_px']:.3f} px",
                  f"focal {errors['focal_rel_err'] * 100:.3f}%, principal point "
                  f"{errors['principal_point_err_px']:.2f} px")
    table.add_row("calibration: turntable", f"{errors['views']} views, RMS "
                  f"{errors['reprojection_rms_px']:.3f} px",
                  f"rotation <= {errors['rotation_err_deg_max']:.4f} deg, centre <= "
                  f"{errors['center_err_mm_max']:.3f} mm, axis {errors['axis_err_deg']:.4f} deg; "
                  f"{errors['within_3_sigma'] * 100:.0f}% within 3 sigma")
    table.add_row("calibration: lights", f"held-out highlights <= "
                  f"{errors['highlight_heldout_err_px_max']:.3f} px",
                  f"LED positions <= {errors['light_err_rel_max'] * 100:.2f}% of their distance "
                  f"({errors['light_err_mm_max']:.2f} mm)")
    table.add_row("calibration: radiometry", "k per LED and channel (plate white print)",
                  f"<= {errors['radiometry_err_rel_max'] * 100:.2f}% off")
    import trimesh

    reg_err = registration_errors(geo.registration.pose.matrix(), scan,
                                  np.asarray(trimesh.load(geo.mesh, process=False).vertices),
                                  scene.object_mesh)
    reg_err["iou_min"] = min(a.iou for a in geo.registration.views)
    reg_err["rotation_std_deg"] = geo.registration.rotation_std_deg.tolist()
    table.add_row("geometry: registered scan",
                  f"{len(geo.masks)} masks; worst view IoU {reg_err['iou_min']:.4f}, residual "
                  f"RMS {geo.registration.rms_px:.3f} px",
                  f"rotation {reg_err['rotation_err_deg']:.3f} deg, translation "
                  f"{reg_err['translation_err_mm']:.3f} mm, surface RMS "
                  f"{reg_err['surface_rms_mm']:.3f} mm")
    lumitexels = np.load(rec.lumitexels)["position"]
    doc = json.loads(rec.clusters.read_text())
    params = np.array([c["params"] for c in doc["clusters"]])
    labels = np.load(rec.assignment)["labels"]
    rec_err = cluster_errors(params, labels, lumitexels, material_field(truth))
    summary = rec.summary
    table.add_row("reconstruction: lumitexels",
                  f"T {summary['T']}, V {summary['V']}, L {summary['L']}, R {summary['R']:.1f}",
                  f"{summary['unassigned']} without samples")
    brdf_max = max(e for e in rec_err["brdf_err_rel"] if e is not None)
    true_m = len(truth["materials"]["materials"])
    source = "from the data" if summary["materials_given"] is None else "given"
    table.add_row("reconstruction: material count",
                  f"M {summary['M']} ({source}), {summary['C']} clusters",
                  f"the scene has {true_m}")
    table.add_row("reconstruction: clusters",
                  f"C {summary['C']}: 1-RMS {summary['one_rms']:.4f}, C-RMS "
                  f"{summary['c_rms']:.4f} (1/sr)",
                  f"adjusted Rand index {rec_err['ari']:.3f}; material BRDFs <= "
                  f"{brdf_max * 100:.1f}% off")
    table.add_row("reconstruction: projection",
                  f"B {summary['B']}: P-RMS {summary['p_rms']:.4f}, after PFA F-RMS "
                  f"{summary['f_rms']:.4f} (1/sr)",
                  f"P-RMS / C-RMS {summary['p_rms'] / summary['c_rms']:.2f} (the seed's bird: "
                  "0.62)")
    projection = np.load(rec.projection)
    bases = np.array(json.loads(rec.bases.read_text())["bases"])
    own = lumitexel_brdf_errors(lumitexels, projection["labels"], projection["weights"],
                                bases, material_field(truth))
    table.add_row("reconstruction: BRDF per lumitexel",
                  f"{own['lumitexels']} lumitexels drawn at random",
                  f"median {own['median'] * 100:.1f}% off the truth at their point, 90th "
                  f"percentile {own['p90'] * 100:.1f}%")
    relit = None
    if summary.get("heldout_samples"):
        heldout = Lumitexels.load(rec.lumitexels.parent / "heldout.npz")
        predicted, known = predict(heldout, projection["labels"], projection["weights"], bases)
        relit = relight_errors(capture_dir, heldout, predicted, known)
        table.add_row("reconstruction: relighting",
                      f"{len(summary['heldout_views'])} held-out images: RMS "
                      f"{summary['heldout_rms']:.4f} against them",
                      f"{relit['heldout_vs_noise_free_rms']:.4f} against the noise-free "
                      f"radiance, {relit['ratio_to_floor']:.2f}x the noise floor "
                      f"{relit['noise_floor_rms']:.4f}")
    console.print(table.rich("lumirig demo: stages on the simulated rig"))
    metrics = {
        "format_version": 1, "scale": scale.value, "seed": seed,
        "software": {"lumirig": __version__},
        **times.metrics(),
        "calibration": {
            "reprojection_rms_px": errors["reprojection_rms_px"],
            "focal_rel_err": errors["focal_rel_err"],
            "rotation_err_deg_max": errors["rotation_err_deg_max"],
            "center_err_mm_max": errors["center_err_mm_max"],
            "axis_err_deg": errors["axis_err_deg"],
            "light_err_rel_max": errors["light_err_rel_max"],
            "details": errors,
            "z_scores": z_scores,
        },
        "registration": {**{k: reg_err[k] for k in (
            "rotation_err_deg", "translation_err_mm", "scale_err_rel", "surface_rms_mm",
            "iou_min")}, "units": "mm (given)", "symmetries": reg_err["symmetries"]},
        "reconstruction": {
            **{k: summary[k] for k in ("T", "V", "L", "R", "C", "B", "M", "materials_found")},
            "materials_true": true_m,
            **{k: summary[k] for k in ("one_rms", "c_rms", "p_rms", "f_rms")},
            "heldout_rms": None if relit is None else relit["heldout_vs_noise_free_rms"],
            "heldout_rms_vs_captured": summary.get("heldout_rms"),
            "noise_floor_rms": None if relit is None else relit["noise_floor_rms"],
            "cluster_ari": rec_err["ari"], "brdf_err_rel": rec_err["brdf_err_rel"],
            "brdf_err_lumitexel_median": own["median"], "brdf_err_lumitexel_p90": own["p90"],
            "brdf_err_lumitexel_by_material": own["per_material_median"],
            "details": summary,
        },
    }
    metrics["scene"] = scene_name.value
    metrics["seed_table"] = seed_table(scene_name.value, metrics["reconstruction"],
                                       len(scene.object_mesh.faces),
                                       [m["family"] for m in truth["materials"]["materials"]])
    source = Relightable.load(rec.bases.parent)
    view = source.inputs.views[0][0]
    metrics["seed_table"]["material_map"] = {
        "view": view, "file": "material_maps.png",
        "agree": write_material_maps(source, view, np.asarray(rec_err["mapping"]),
                                     material_field(truth), out / "material_maps.png")}
    write_atomic(out / "metrics.json", json.dumps(metrics, indent=1).encode() + b"\n")
    report = write_demo_report(out, metrics, table.rows, times.rows(), calibrated.calibration,
                               rec.bases.parent, geo.out)
    console.print(f"metrics: {out / 'metrics.json'}; report: {report}")
