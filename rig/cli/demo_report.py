"""``report.html`` of a demo run: one self-contained page (images embedded) with the session
summary, each stage against the simulator's truth, the calibration's figures and plots, and the
reconstruction's error table, relit images and texture maps."""

from __future__ import annotations

import base64
import html
import json
import os
import platform
from pathlib import Path
from typing import Any

from reconstruct.report import STYLE, body
from rig.atomic import write_atomic
from rig.cli.seed_table import HEADER, table_rows, truth_rows

CALIBRATION_ROWS = [
    ("reprojection_rms_px", "reprojection RMS, px", "{:.3f}"),
    ("focal_rel_err", "focal length error, relative", "{:.2e}"),
    ("rotation_err_deg_max", "worst view rotation error, deg", "{:.4f}"),
    ("center_err_mm_max", "worst view centre error, mm", "{:.3f}"),
    ("axis_err_deg", "turntable axis error, deg", "{:.4f}"),
    ("light_err_rel_max", "worst LED position error, relative to its distance", "{:.2e}"),
]


def machine() -> str:
    """The machine the figures came from, in words."""
    cpu = platform.processor() or platform.machine()
    return f"{platform.node()}: {os.cpu_count()} CPUs ({cpu}), {platform.system()} " \
        f"{platform.release()}, Python {platform.python_version()}"


def _table(header: list[str], rows: list[list[str]], ident: str) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    cells = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
                    for row in rows)
    return f'<table id="{ident}"><tr>{head}</tr>{cells}</table>'


def _png(path: Path, caption: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return (f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def _geometry(folder: Path | None) -> str:
    """The geometry section: the overlays of the first views."""
    if folder is None:
        return ""
    shots = sorted((Path(folder) / "overlays").glob("*.png"))[:2]
    return ("<h2>Geometry: masks and the registered scan</h2><p>The object's mask (green) "
            "and the registered scan's silhouette (magenta) over the image.</p>"
            + "".join(_png(p, p.stem.replace("_", "/")) for p in shots))


def _seed_table(out: Path, metrics: dict[str, Any], reconstruction: Path) -> str:
    """The seed's table with our row, the truth columns, the material maps and the first
    held-out view beside its relit rendering."""
    table = metrics.get("seed_table")
    if table is None:
        return ""
    truth = table["truth"]
    lines = [f"adjusted Rand index {truth['cluster_ari']:.4f} against the "
             f"{truth['materials_true']} true materials"]
    if truth["heldout_vs_floor"] is not None:
        lines.append(f"held-out relighting RMS {truth['heldout_rms']:.5f} against the "
                     f"noise-free radiance, {truth['heldout_vs_floor']:.2f}x the noise floor")
    lines.append(f"each lumitexel's BRDF: median {truth['lumitexel_brdf_err_median'] * 100:.2f}%"
                 f", 90th percentile {truth['lumitexel_brdf_err_p90'] * 100:.2f}% off the truth")
    pictures = []
    maps = table.get("material_map")
    if maps and (out / maps["file"]).is_file():
        pictures.append(_png(out / maps["file"], f"{maps['view']}: true materials | recovered "
                             f"(clusters mapped to materials) | differing pixels; "
                             f"{maps['agree'] * 100:.1f}% agree"))
    compares = sorted((Path(reconstruction) / "renders").glob("*_compare.png"))[:1]
    pictures += [_png(p, f"{p.stem.removesuffix('_compare')}: captured | relit | error")
                 for p in compares]
    return f"""<h2>The seed's table</h2>
<p>The seed's RMS values are in its images' units and lumirig's in 1/sr: compare the ratios
between columns, not the values. T of lumirig's row counts the registered scan it
reconstructed on; the simulated object has {table['lumirig']['object_triangles']} triangles.</p>
{_table(HEADER, table_rows(table), "seed-table")}
<p>{'; '.join(html.escape(x) for x in lines)}.</p>
{_table(["material", "model", "cluster BRDF error", "lumitexels' BRDF error (median)"],
        truth_rows(table), "truth-table")}
{''.join(pictures)}"""


def write_demo_report(out: Path, metrics: dict[str, Any], stages: list[tuple[str, str, str]],
                      timings: list[list[str]], calibration: Path, reconstruction: Path,
                      geometry: Path | None = None) -> Path:
    """Write ``out/report.html`` from the demo's ``metrics`` (as in ``metrics.json``), its
    ``stages`` rows (stage, result, against truth), the ``timings`` rows
    (:meth:`rig.cli.stage_times.StageTimes.rows`), the ``calibration.json`` it calibrated,
    the reconstruction folder (its ``report.json`` and pictures) and the geometry folder (its
    overlay pictures: mask border green, registered scan's silhouette magenta)."""
    cal = json.loads(Path(calibration).read_text())
    plots = [_png(Path(calibration).parent / name, name.removesuffix(".png").replace("_", " "))
             for name in cal.get("plots", []) if (Path(calibration).parent / name).is_file()]
    figures = metrics["calibration"]
    cal_rows = [[label, fmt.format(figures[key])] for key, label, fmt in CALIBRATION_ROWS
                if figures.get(key) is not None]

    doc = json.loads((Path(reconstruction) / "report.json").read_text())
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>lumirig demo</title>
<style>{STYLE} #stages td,td:first-child{{text-align:left}}</style></head><body>
<h1>lumirig demo: a simulated session end to end</h1>
<p>lumirig {html.escape(metrics['software']['lumirig'])}; scene
{html.escape(str(metrics.get('scene', 'default')))}, scale
{html.escape(str(metrics['scale']))}, seed {metrics['seed']}; on {html.escape(machine())}.
The simulated rig is driven through the real drivers, capture engine, HDR merge,
calibration and reconstruction; the simulator's truth is read by the evaluation alone.</p>
{_seed_table(Path(out), metrics, Path(reconstruction))}
<h2>Stages against the truth</h2>
{_table(["stage", "result", "against truth"], [list(r) for r in stages], "stages")}
<h2>Time and memory per stage</h2>
<p>Each stage's time and peak memory when it last did its work; a stage found up to date by
this run says so, with the seconds this run spent checking it.</p>
{_table(["stage", "seconds", "peak MB", "when", "this run"], timings, "timings")}
<h2>Calibration</h2>
{_table(["quantity", "value"], cal_rows, "calibration")}
{''.join(plots)}
{_geometry(geometry)}
<h2>Reconstruction</h2>
{body(Path(reconstruction), doc)}
</body></html>
"""
    path = Path(out) / "report.html"
    write_atomic(path, page.encode())
    return path
