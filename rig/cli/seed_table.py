"""The seed's results table (Lensch et al., "Results") with a demo's row beside it, and the
columns the seed could not have: how close the clusters and BRDFs are to the truth."""

from __future__ import annotations

from typing import Any

SEED_ROWS: dict[str, dict[str, float]] = {
    "angels": {"T": 47000, "V": 27, "L": 1606223, "R": 7.6, "C": 9, "B": 6,
               "one_rms": 0.2953, "c_rms": 0.1163, "p_rms": 0.1113, "f_rms": 0.1111},
    "bird": {"T": 14000, "V": 25, "L": 1917043, "R": 6.3, "C": 5, "B": 4,
             "one_rms": 0.1513, "c_rms": 0.0627, "p_rms": 0.0387, "f_rms": 0.0387},
    "bust": {"T": 50000, "V": 16, "L": 3627404, "R": 4.2, "C": 3, "B": 4,
             "one_rms": 0.1025, "c_rms": 0.0839, "p_rms": 0.0583, "f_rms": 0.0581},
}
COLUMNS = ("T", "V", "L", "R", "C", "B", "one_rms", "c_rms", "p_rms", "f_rms")
HEADER = ["row", "T", "V", "L", "R", "C", "B", "1-RMS", "C-RMS", "P-RMS", "F-RMS",
          "1 > C > P >= F"]


def _ordered(row: dict[str, Any]) -> bool:
    return bool(row["one_rms"] > row["c_rms"] > row["p_rms"] >= row["f_rms"])


def seed_table(scene: str, reconstruction: dict[str, Any], object_triangles: int,
               families: list[str]) -> dict[str, Any]:
    """The table of ``metrics.json``: the seed's row for ``scene`` (None for a scene the seed
    did not have), lumirig's row from the demo's ``reconstruction`` metrics (T the triangles
    of the mesh reconstructed on; ``object_triangles`` those of the simulated object) and the
    truth columns, with the true materials' ``families`` (their BRDF models). The seed's RMS
    values are in its images' units, lumirig's in 1/sr: compare their ratios, not their
    values."""
    ours = {k: reconstruction[k] for k in COLUMNS}
    seed = SEED_ROWS.get(scene)
    rec = reconstruction
    return {
        "scene": scene,
        "seed": None if seed is None else {**seed, "ordered": _ordered(seed)},
        "lumirig": {**ours, "ordered": _ordered(ours), "object_triangles": object_triangles},
        "truth": {
            "materials_true": rec["materials_true"],
            "families": families,
            "cluster_ari": rec["cluster_ari"],
            "material_brdf_err_rel": rec["brdf_err_rel"],
            "lumitexel_brdf_err_median_by_material": rec.get("brdf_err_lumitexel_by_material"),
            "lumitexel_brdf_err_median": rec["brdf_err_lumitexel_median"],
            "lumitexel_brdf_err_p90": rec["brdf_err_lumitexel_p90"],
            "heldout_rms": rec["heldout_rms"],
            "noise_floor_rms": rec["noise_floor_rms"],
            "heldout_vs_floor": None if not rec["heldout_rms"] or not rec["noise_floor_rms"]
            else rec["heldout_rms"] / rec["noise_floor_rms"],
        },
    }


def _row(name: str, row: dict[str, Any]) -> list[str]:
    return [name, f"{int(row['T'])}", f"{int(row['V'])}", f"{int(row['L'])}",
            f"{row['R']:.1f}", f"{int(row['C'])}", f"{int(row['B'])}",
            *(f"{row[k]:.4f}" for k in ("one_rms", "c_rms", "p_rms", "f_rms")),
            "yes" if row["ordered"] else "no"]


def table_rows(table: dict[str, Any]) -> list[list[str]]:
    """The seed's row (when there is one) and lumirig's, as text cells under ``HEADER``."""
    rows = [] if table["seed"] is None else [_row(f"seed: {table['scene']}", table["seed"])]
    return [*rows, _row(f"lumirig: {table['scene']}", table["lumirig"])]


def truth_rows(table: dict[str, Any]) -> list[list[str]]:
    """One row per true material: its BRDF model, its cluster BRDF's error and the median of
    its lumitexels' own BRDF errors, percent."""
    truth = table["truth"]
    families = truth["families"]
    by_material = truth["lumitexel_brdf_err_median_by_material"] or [None] * len(families)

    def pct(x: float | None) -> str:
        return "-" if x is None else f"{x * 100:.2f}%"

    return [[f"material {m}", families[m], pct(truth["material_brdf_err_rel"][m]),
             pct(by_material[m])] for m in range(len(families))]
