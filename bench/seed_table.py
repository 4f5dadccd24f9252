"""The seed's results table, reproduced on its three objects with the truth beside it.

Runs ``lumirig demo --scene S --seed N`` for each scene (bird, angels, bust by default) and
seed, each in its own process (a rerun into the same folder resumes and redoes nothing), and
prints for each: the seed's row and lumirig's (T, V, L, R, C, B, 1-/C-/P-/F-RMS) with the
ratios C/1 and P/C of both (the seed's RMS values are in its images' units, lumirig's in 1/sr:
the ratios compare, the values do not); the truth columns (adjusted Rand index, each
material's BRDF error and its lumitexels' median, held-out relighting against the noise
floor); each stage's time and peak memory; the acceptance of issue 24 line by line; and the
same assignment handed the truth's own materials (``bench/assignment_oracle.py``, decision
0036), the index these samples allow under the pipeline's assignment rule (its seconds are
not counted in the runs' total; ``--no-oracle`` leaves it out).

Run: .venv/bin/python bench/seed_table.py [--out /tmp/seed_table] [--scenes bird angels bust]
     [--seeds 0 1] [--no-oracle]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from assignment_oracle import oracle  # noqa: E402

from rig.cli.seed_table import HEADER, SEED_ROWS, table_rows  # noqa: E402

STAGES = ("capture", "hdr", "calibrate", "register", "reconstruct")


def run_scene(scene: str, seed: int, out: Path) -> tuple[dict, float]:
    """metrics.json of the demo of ``scene`` at ``seed`` in ``out`` and its wall seconds."""
    start = time.monotonic()
    env = {**os.environ, "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM", "egl")}
    subprocess.run([str(ROOT / ".venv" / "bin" / "lumirig"), "demo", "--scene", scene,
                    "--seed", str(seed), "--out", str(out)], check=True, env=env,
                   stdout=subprocess.DEVNULL)
    return json.loads((out / "metrics.json").read_text()), time.monotonic() - start


def _ratio(row: dict, a: str, b: str) -> str:
    return f"{row[a] / row[b]:.2f}" if row[b] else "-"


def acceptance(metrics: dict) -> list[tuple[str, bool, str]]:
    """Issue 24's lines for one run: (line, holds, figure)."""
    rec, table = metrics["reconstruction"], metrics["seed_table"]
    truth = table["truth"]
    errors = truth["lumitexel_brdf_err_median_by_material"] or []
    lafortune = [e for e, family in zip(errors, truth["families"], strict=True)
                 if e is not None and family == "lafortune"]
    ratio = truth["heldout_vs_floor"]
    return [
        ("C = 2M - 1", rec["C"] == 2 * rec["materials_true"] - 1,
         f"C {rec['C']}, M {rec['materials_true']}"),
        ("adjusted Rand index >= 0.95", truth["cluster_ari"] >= 0.95,
         f"{truth['cluster_ari']:.4f}"),
        ("1-RMS > C-RMS > P-RMS >= F-RMS", table["lumirig"]["ordered"],
         " > ".join(f"{rec[k]:.4f}" for k in ("one_rms", "c_rms", "p_rms", "f_rms"))),
        ("Lafortune materials within 3% (median of their lumitexels)",
         bool(lafortune) and max(lafortune) <= 0.03,
         ", ".join(f"{family} " + ("-" if e is None else f"{e * 100:.2f}%")
                   for e, family in zip(errors, truth["families"], strict=True))),
        ("held-out relighting <= 1.5x the noise floor", ratio is not None and ratio <= 1.5,
         "-" if ratio is None else f"{ratio:.2f}x"),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("/tmp/seed_table"))
    parser.add_argument("--scenes", nargs="+", default=list(SEED_ROWS),
                        choices=list(SEED_ROWS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--no-oracle", action="store_true",
                        help="leave out the assignment given the true materials")
    args = parser.parse_args()
    total = 0.0
    for scene in args.scenes:
        for seed in args.seeds:
            metrics, wall = run_scene(scene, seed, args.out / f"{scene}_seed{seed}")
            total += wall
            table = metrics["seed_table"]
            print(f"\n== {scene}, seed {seed}: {wall:.0f} s wall in this run ==")
            print(" | ".join([*HEADER, "C/1", "P/C"]))
            rows = [table["seed"], table["lumirig"]] if table["seed"] else [table["lumirig"]]
            for cells, row in zip(table_rows(table), rows, strict=True):
                print(" | ".join([*cells, _ratio(row, "c_rms", "one_rms"),
                                  _ratio(row, "p_rms", "c_rms")]))
            truth = table["truth"]
            print(f"truth: ARI {truth['cluster_ari']:.4f}; material BRDFs (cluster) "
                  + ", ".join("-" if e is None else f"{e * 100:.2f}%"
                              for e in truth["material_brdf_err_rel"])
                  + f"; lumitexels median {truth['lumitexel_brdf_err_median'] * 100:.2f}%, "
                  f"p90 {truth['lumitexel_brdf_err_p90'] * 100:.2f}%")
            done = metrics.get("timings_s", {})
            peak = metrics.get("peak_memory_mb", {})
            print("stages: " + ", ".join(
                f"{s} {done.get(s, float('nan')):.0f} s / {peak.get(s, float('nan')):.0f} MB"
                for s in STAGES))
            for line, holds, figure in acceptance(metrics):
                print(f"  [{'ok' if holds else 'NO'}] {line}: {figure}")
            if not args.no_oracle:
                start = time.monotonic()
                limit = oracle(args.out / f"{scene}_seed{seed}" / "capture")
                print(f"  assignment given the true materials: index "
                      f"{limit['oracle']['index']:.4f}, the pipeline's "
                      f"{limit['pipeline']['index']:.4f} "
                      f"({time.monotonic() - start:.0f} s, not counted)")
    print(f"\nall runs: {total:.0f} s wall in this run (a resumed run counts only its checks)")


if __name__ == "__main__":
    main()
