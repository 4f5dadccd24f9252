"""``report.json`` and ``report.html`` of a reconstruction: the seed's error table beside the
seed's own rows, held-out relighting, and pictures (texture maps, cluster map, BRDF lobes,
captured against rendered for the held-out images). The page is one self-contained file:
its images are embedded."""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from reconstruct.picture import png_bytes
from rig import __version__
from rig.atomic import write_atomic

FORMAT_VERSION = 1
SEED_ROWS = [  # Lensch et al., the results table
    {"model": "angels", "T": 47000, "V": 27, "L": 1606223, "R": 7.6, "C": 9, "B": 6,
     "one_rms": 0.2953, "c_rms": 0.1163, "p_rms": 0.1113, "f_rms": 0.1111},
    {"model": "bird", "T": 14000, "V": 25, "L": 1917043, "R": 6.3, "C": 5, "B": 4,
     "one_rms": 0.1513, "c_rms": 0.0627, "p_rms": 0.0387, "f_rms": 0.0387},
    {"model": "bust", "T": 50000, "V": 16, "L": 3627404, "R": 4.2, "C": 3, "B": 4,
     "one_rms": 0.1025, "c_rms": 0.0839, "p_rms": 0.0583, "f_rms": 0.0581},
]
COLUMNS = ["T", "V", "L", "R", "C", "B", "one_rms", "c_rms", "p_rms", "f_rms"]
HEADERS = ["T", "V", "L", "R", "C", "B", "1-RMS", "C-RMS", "P-RMS", "F-RMS"]
CLUSTER_COLOURS = np.array([[230, 159, 0], [86, 180, 233], [0, 158, 115], [240, 228, 66],
                            [0, 114, 178], [213, 94, 0], [204, 121, 167], [120, 120, 120]])


def cluster_map(cluster: np.ndarray) -> np.ndarray:
    """An 8-bit image (H, W, 3) of a cluster map: one colour per cluster, black off the
    mesh, magenta where unknown on it is not distinguished here (see base colour)."""
    out = np.zeros((*cluster.shape, 3), dtype=np.uint8)
    valid = cluster >= 0
    out[valid] = CLUSTER_COLOURS[cluster[valid].astype(int) % len(CLUSTER_COLOURS)]
    return out


def lobe_plot(bases: np.ndarray) -> bytes:
    """PNG of each cluster's BRDF (its first basis function) in the plane of incidence:
    f_r cos(theta_i) against the viewing angle for light at 30 and 60 degrees."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from reconstruct.lafortune import reflectance

    theta_o = np.radians(np.linspace(-85, 85, 341))
    fig, axes = plt.subplots(1, len(bases), figsize=(3.2 * len(bases), 2.8), squeeze=False)
    for j, ax in enumerate(axes[0]):
        for theta_i, style in ((30, "-"), (60, "--")):
            ti = np.radians(theta_i)
            u = np.array([np.sin(ti), 0.0, np.cos(ti)])
            v = np.stack([-np.sin(theta_o), np.zeros_like(theta_o), np.cos(theta_o)], 1)
            f = reflectance(bases[j][0], np.full(len(v), u[2]), v[:, 2], v @ u)
            for c, colour in enumerate(("tab:red", "tab:green", "tab:blue")):
                ax.plot(np.degrees(theta_o), f[:, c], style, color=colour, lw=1)
        ax.set_title(f"cluster {j}")
        ax.set_xlabel("view angle, deg (mirror > 0)")
        ax.set_yscale("log")
    axes[0][0].set_ylabel("f_r cos(theta_i), 1/sr")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    plt.close(fig)
    return buffer.getvalue()


def _img(data: bytes, alt: str) -> str:
    return (f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,'
            f'{base64.b64encode(data).decode()}"><figcaption>{html.escape(alt)}</figcaption>'
            "</figure>")


def _cell(key: str, value: Any) -> str:
    if value is None:
        return "<td>-</td>"
    if key in ("R",):
        return f"<td>{value:.1f}</td>"
    if key.endswith("rms"):
        return f"<td>{value:.4f}</td>"
    return f"<td>{value}</td>"


def write_report(out: Path, summary: dict[str, Any], config: dict[str, Any],
                 renders: list[tuple[str, Path, float | None]]) -> tuple[Path, Path]:
    """Write ``report.json`` and ``report.html`` into ``out`` from the reconstruction's
    ``summary``, its resolved ``config`` and ``renders`` (name, compare PNG, RMS)."""
    out = Path(out)
    ours = {"model": "this run", **{k: summary.get(k) for k in COLUMNS}}
    doc = {
        "format_version": FORMAT_VERSION, "software": {"lumirig": __version__},
        "config": config, "table": [ours, *SEED_ROWS],
        "rms_units": "1/sr (f_r cos(theta_i)); the seed's are in its own image units",
        "ratios": {"p_over_c": _ratio(summary.get("p_rms"), summary.get("c_rms")),
                   "seed_bird_p_over_c": 0.0387 / 0.0627},
        "heldout": {k: summary.get(k) for k in ("heldout_rms", "heldout_rms_rel",
                                                "heldout_samples", "heldout_views")},
        "textures": {k: summary.get(k) for k in ("texture_size", "texels_on_mesh",
                                                 "texels_unknown", "faces_unknown")},
        "renders": [{"name": n, "compare": str(p.relative_to(out)), "rms_dn_per_s": r}
                    for n, p, r in renders],
        "summary": summary,
    }
    json_path = out / "report.json"
    write_atomic(json_path, json.dumps(doc, indent=1, default=float).encode() + b"\n")
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>lumirig reconstruction</title>
<style>{STYLE}</style></head><body>
<h1>Reconstruction</h1>
{body(out, doc)}
</body></html>
"""
    html_path = out / "report.html"
    write_atomic(html_path, page.encode())
    return json_path, html_path


STYLE = ("body{font-family:sans-serif;margin:2em;max-width:1400px}"
         "table{border-collapse:collapse;margin:0.5em 0}"
         "td,th{border:1px solid #999;padding:3px 8px;text-align:right}"
         "figure{display:inline-block;margin:0.5em;vertical-align:top}img{max-width:100%}")


def body(out: Path, doc: dict[str, Any]) -> str:
    """The report's sections as HTML (error table with the seed's rows, held-out relighting,
    pictures) from a reconstruction folder ``out`` and its ``report.json`` content ``doc``;
    the demo's page embeds them too."""
    from rig.exr import read_exr

    out = Path(out)
    summary = doc["summary"]
    rows = "".join("<tr>" + f"<td>{html.escape(str(r['model']))}</td>"
                   + "".join(_cell(k, r.get(k)) for k in COLUMNS) + "</tr>"
                   for r in doc["table"])
    bases = np.array(json.loads((out / "bases.json").read_text())["bases"])
    channels, _ = read_exr(out / "textures.exr")
    pictures = [_img((out / "base_colour.png").read_bytes(),
                     "diffuse albedo over the UV atlas (magenta: no view saw it)"),
                _img(png_bytes(cluster_map(channels["cluster"])), "cluster membership"),
                _img(lobe_plot(bases), "each cluster's BRDF in the plane of incidence, light "
                                       "at 30 deg (solid) and 60 deg (dashed)")]
    pictures += [_img((out / r["compare"]).read_bytes(), f"{r['name']}: captured | rendered | "
                      "error x4" + (f" (RMS {r['rms_dn_per_s']:.4g} DN/s)"
                                     if r["rms_dn_per_s"] is not None else ""))
                 for r in doc["renders"]]
    held = doc["heldout"]
    heldout_line = ("no images held out" if not held.get("heldout_samples") else
                    f"{len(held['heldout_views'])} images held out of fitting; prediction RMS "
                    f"{held['heldout_rms']:.4f} 1/sr ({held['heldout_rms_rel']:.3f} relative) "
                    f"over {held['heldout_samples']} samples")
    return f"""<p>lumirig {html.escape(doc['software']['lumirig'])}; {summary.get('L')}
lumitexels on {summary.get('T')} triangles from {summary.get('V')} views; {summary.get('C')}
clusters, {summary.get('B')} BRDFs per basis; {summary.get('texels_unknown')} texels no view
saw.</p>{_unphysical(summary.get("unphysical_remark"))}
<h2>Error table (after Lensch et al.)</h2>
<table id="errors"><tr><th>model</th>{''.join(f'<th>{h}</th>' for h in HEADERS)}</tr>{rows}
</table><p>RMS of f_r cos(theta_i) in 1/sr here; the seed's rows in its own units. P-RMS /
C-RMS: {_fmt(doc['ratios']['p_over_c'])} (seed's bird: 0.62).</p>
<h2>Held-out relighting</h2><p>{html.escape(heldout_line)}</p>
{_material_count(summary.get("material_count"))}
{_fit_by_light(summary.get("fit_by_light"))}
<h2>Pictures</h2>{''.join(pictures)}"""


def _material_count(count: dict[str, Any] | None) -> str:
    """Each split's projected residual and the share it explained better: where the
    material count came from."""
    if not count:
        return ""
    rule = count["rule"]
    rows = "".join(
        f"<tr><td>{r['clusters']}</td><td>{_fmt(r['misfit_mean'])}</td>"
        f"<td>{_fmt(r['misfit_median'])}</td><td>{r['p_rms_rel']:.4f}</td>"
        f"<td>{_share(r['better_share'])}</td>"
        f"<td>{'yes' if r['new_material'] else ''}</td></tr>" for r in count["splits"])
    given = count["given"]
    source = (f"M = {count['chosen']} from the data" if given is None else
              f"M = {given} given; the data show {'at least ' if count['at_least'] else ''}"
              f"{count['found']}")
    return (f"<h2>Material count</h2><p>{source}: a split is a new material when, projected "
            f"onto their clusters' bases, a net {rule['share']:.0%} of the clustering "
            f"subset's lumitexels fall by more than {rule['gain']:g} noise variances per "
            f"sample channel.</p><table id=\"materials\"><tr><th>clusters</th>"
            f"<th>residual (noise variances, mean)</th><th>median</th><th>P-RMS (rel)</th>"
            f"<th>explained better</th><th>new material</th></tr>{rows}</table>")


def _unphysical(remark: str | None) -> str:
    """The warning on clusters whose BRDF is not physical, above the figures it spoils."""
    return "" if not remark else f'<p id="unphysical"><strong>warning: {html.escape(remark)}' \
        "</strong></p>"


def _fit_by_light(check: dict[str, Any] | None) -> str:
    """The fit per light: a light far worse than the others points at its calibration."""
    if not check or not check.get("per_light"):
        return ""
    from reconstruct.fit_check import misfit_line

    rows = "".join(f"<tr><td>{html.escape(k)}</td><td>{v['samples']}</td>"
                   f"<td>{_fmt(v['rms_rel'])}</td><td>{_fmt(v['rms_sigma'])}</td></tr>"
                   for k, v in check["per_light"].items())
    line = misfit_line(check)
    verdict = (f"<p><strong>{html.escape(line)}</strong></p>" if line else
               "<p>Every light is fitted alike (none above 0.15 and 4 times the median).</p>")
    return (f"<h2>Fit per light</h2><table id=\"lights\"><tr><th>light</th><th>samples</th>"
            f"<th>RMS (rel)</th><th>RMS (noise sigmas)</th></tr>{rows}</table>{verdict}")


def _share(x: float | None) -> str:
    return "-" if x is None else f"{x:.1%}"


def _ratio(a: float | None, b: float | None) -> float | None:
    return a / b if a is not None and b else None


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"
