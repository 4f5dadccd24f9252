"""The seed's table beside a demo's row: the seed's rows as its paper prints them, the
ordering its columns show, and the truth columns per material."""

from __future__ import annotations

from rig.cli.seed_table import HEADER, SEED_ROWS, seed_table, table_rows, truth_rows


def _reconstruction(**changes) -> dict:
    rec = {"T": 164916, "V": 20, "L": 222573, "R": 14.7, "C": 5, "B": 4, "one_rms": 0.0794,
           "c_rms": 0.0169, "p_rms": 0.0140, "f_rms": 0.0130, "materials_true": 3,
           "cluster_ari": 0.728, "brdf_err_rel": [0.08, 0.12, 0.105],
           "brdf_err_lumitexel_by_material": [0.047, 0.079, None],
           "brdf_err_lumitexel_median": 0.07, "brdf_err_lumitexel_p90": 0.26,
           "heldout_rms": 0.0163, "noise_floor_rms": 0.0041}
    return {**rec, **changes}


def test_the_seed_rows_hold_its_ordering_and_ours_is_judged_alike() -> None:
    for row in SEED_ROWS.values():
        assert row["one_rms"] > row["c_rms"] > row["p_rms"] >= row["f_rms"]
    table = seed_table("bird", _reconstruction(), 13924, ["lafortune", "ggx", "lafortune"])
    rows = table_rows(table)
    assert [r[0] for r in rows] == ["seed: bird", "lumirig: bird"]
    assert all(len(r) == len(HEADER) for r in rows) and rows[1][-1] == "yes"
    assert abs(table["truth"]["heldout_vs_floor"] - 0.0163 / 0.0041) < 1e-12
    unordered = seed_table("bird", _reconstruction(p_rms=0.02), 13924, ["lafortune"] * 3)
    assert table_rows(unordered)[1][-1] == "no"
    assert table_rows(seed_table("default", _reconstruction(), 20480, ["lafortune"] * 3))[0][0] \
        == "lumirig: default"
    assert truth_rows(table) == [["material 0", "lafortune", "8.00%", "4.70%"],
                                 ["material 1", "ggx", "12.00%", "7.90%"],
                                 ["material 2", "lafortune", "10.50%", "-"]]
