"""``lumirig reprocess`` on a real Dask cluster (LocalCluster, worker processes): the same
files as the single-machine commands, a worker killed mid-run, one capture's failure."""

from __future__ import annotations

import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from reconstruct.chunk_map import InProcess
from reconstruct.config import ReconstructConfig
from rig.cli.main import main
from rig.cli.reprocess_cmd import local_cluster
from rig.exr import read_exr
from tests.rigs import calibration_session

distributed = pytest.importorskip("distributed")

RECONSTRUCT = """kind = "reconstruct"
name = "test"
texture_size = 128
[clustering]
materials = 1
[projection]
basis_size = 3
"""
MESH = "truth/object.ply"  # the simulator's mesh, inside each capture: the scan stand-in


@pytest.fixture(scope="module")
def raw_capture(tmp_path_factory) -> Path:
    """A capture of the 640x480 calibration scene (board, spheres, object), not merged."""
    tmp = tmp_path_factory.mktemp("reprocess")
    rig, plan = calibration_session(tmp)
    out = tmp / "raw"
    assert main(["capture", str(rig), str(plan), "--out", str(out)]) == 0
    (tmp / "reconstruct.toml").write_text(RECONSTRUCT)
    return out


def _configs(raw: Path) -> list[str]:
    return ["--calibration-config", str(raw.parent / "calibration.toml"),
            "--reconstruct-config", str(raw.parent / "reconstruct.toml")]


def _copy(raw: Path, name: str) -> Path:
    dest = raw.parent / name
    shutil.copytree(raw, dest)
    return dest


@pytest.fixture(scope="module")
def reference(raw_capture: Path) -> Path:
    """The capture processed by the single-machine commands."""
    ref = _copy(raw_capture, "reference")
    cfg = raw_capture.parent
    assert main(["hdr", str(ref)]) == 0
    assert main(["calibrate", str(ref), "--config", str(cfg / "calibration.toml")]) == 0
    assert main(["reconstruct", str(ref), "--mesh", str(ref / MESH),
                 "--config", str(cfg / "reconstruct.toml")]) == 0
    return ref


@pytest.fixture(scope="module")
def cluster():
    with local_cluster(2, dashboard_address=":0") as cluster:
        yield cluster


def _exr_pixels(capture: Path) -> dict[str, dict[str, np.ndarray]]:
    return {str(p.relative_to(capture)): read_exr(p)[0]
            for p in sorted((capture / "hdr").rglob("*.exr"))}


def _assert_same_outputs(capture: Path, ref: Path) -> None:
    """Every HDR pixel, the calibration's figures and the reconstruction's arrays as the
    single-process run made them (float reduction order aside)."""
    a, b = _exr_pixels(capture), _exr_pixels(ref)
    assert a.keys() == b.keys() and a
    for name in a:
        for channel in a[name]:
            np.testing.assert_array_equal(a[name][channel], b[name][channel], err_msg=name)
    cal = [json.loads((c / "calibration" / "calibration.json").read_text()) for c in (capture,
                                                                                      ref)]
    for key in ("camera", "turntable", "lights"):
        assert json.dumps(cal[0][key]) == json.dumps(cal[1][key]) or \
            _close(cal[0][key], cal[1][key]), key
    out, ref_out = capture / "reconstruction", ref / "reconstruction"
    for name, keys in (("lumitexels.npz", ("position", "offsets", "value", "view")),
                       ("assignment.npz", ("labels",)),
                       ("projection.npz", ("labels", "weights", "fallback"))):
        with np.load(out / name) as x, np.load(ref_out / name) as y:
            for key in keys:
                np.testing.assert_allclose(x[key], y[key], rtol=1e-6, atol=1e-7,
                                           err_msg=f"{name}: {key}")
    bases = [json.loads((o / "bases.json").read_text())["bases"] for o in (out, ref_out)]
    np.testing.assert_allclose(bases[0], bases[1], rtol=1e-6)
    summaries = [json.loads((o / "report.json").read_text())["summary"] for o in (out,
                                                                                 ref_out)]
    for key in ("L", "C", "one_rms", "c_rms", "p_rms", "f_rms"):
        assert summaries[0][key] == pytest.approx(summaries[1][key], rel=1e-6), key


def _close(a, b) -> bool:
    return np.allclose(np.asarray(_numbers(a)), np.asarray(_numbers(b)), rtol=1e-7, atol=1e-9)


def _numbers(doc) -> list[float]:
    if isinstance(doc, dict):
        return [x for k in sorted(doc) for x in _numbers(doc[k])]
    if isinstance(doc, list):
        return [x for v in doc for x in _numbers(v)]
    return [float(doc)] if isinstance(doc, int | float) and not isinstance(doc, bool) else []


def _kill_a_busy_worker(client, killed: list[str], stop: threading.Event) -> None:
    """SIGKILL the first worker seen running a reconstruction piece or stage (its nanny
    starts a new one)."""
    while not stop.is_set() and not killed:
        for worker, keys in client.processing().items():
            busy = [k for k in keys if "reconstruct" in str(k) or "_sampling" in str(k)
                    or "_visibility" in str(k)]
            if busy:
                pid = client.run(os.getpid, workers=[worker])[worker]
                os.kill(pid, signal.SIGKILL)
                killed.append(f"{worker} (pid {pid}) running {busy[0]}")
                return
        time.sleep(0.05)


@pytest.mark.timeout(400)
def test_three_captures_with_a_worker_killed_give_the_single_process_outputs(
        raw_capture: Path, reference: Path, cluster) -> None:
    captures = [_copy(raw_capture, f"dask{i}") for i in range(3)]
    killed: list[str] = []
    stop = threading.Event()
    with distributed.Client(cluster) as client:
        watcher = threading.Thread(target=_kill_a_busy_worker, args=(client, killed, stop))
        watcher.start()
        try:
            code = main(["reprocess", *map(str, captures), "--scheduler",
                         cluster.scheduler_address, "--mesh", MESH, *_configs(raw_capture)])
        finally:
            stop.set()
            watcher.join()
    assert killed, "no worker was killed while it worked"
    assert code == 0
    for capture in captures:
        _assert_same_outputs(capture, reference)


def test_pieces_on_the_cluster_give_the_in_process_numbers(reference: Path, cluster,
                                                           monkeypatch) -> None:
    """Resampling, assignment and projection cut into many pieces (small sample chunks),
    run as tasks, against the same run in this process."""
    import reconstruct.cluster
    from reconstruct.reconstruction import run
    from rig.cli.dask_chunks import DaskChunks

    monkeypatch.setattr(reconstruct.cluster, "CHUNK_SAMPLES", 3000)
    config = ReconstructConfig(name="t", texture_size=64, clustering={"materials": 1},
                               projection={"basis_size": 3})
    mesh = reference / MESH
    with distributed.Client(cluster):
        dask_out = run(config, reference, mesh, reference.parent / "pieces_dask",
                       chunks=DaskChunks(5))
    local_out = run(config, reference, mesh, reference.parent / "pieces_local",
                    chunks=InProcess())
    with np.load(dask_out.lumitexels) as a:
        assert len(np.unique(np.searchsorted(a["offsets"], np.arange(0, a["offsets"][-1],
                                                                     3000)))) > 3
    for name in ("lumitexels.npz", "assignment.npz", "projection.npz"):
        with np.load(dask_out.lumitexels.parent / name) as a, \
                np.load(local_out.lumitexels.parent / name) as b:
            for key in a.files:
                if key != "meta_json":
                    np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name}: {key}")
    assert dask_out.summary["f_rms"] == local_out.summary["f_rms"]


def test_a_failing_capture_does_not_stop_the_others(cli, reference: Path) -> None:
    done = _copy(reference, "done")
    no_mesh = _copy(reference, "no_mesh")
    shutil.rmtree(no_mesh / "reconstruction")
    before = {p: p.stat().st_mtime_ns for p in done.rglob("*") if p.is_file()}
    code, out, err = cli("reprocess", str(done), str(no_mesh), "--workers", "1",
                         *_configs(reference.parent / "raw"))
    assert code == 2
    assert f"{no_mesh}: reconstruct failed: " in err and "no mesh: give --mesh" in err
    assert "dashboard: http" in out
    assert "up to date" in out
    after = {p: p.stat().st_mtime_ns for p in done.rglob("*") if p.is_file()}
    assert before == after  # the up-to-date capture: nothing rewritten (the mesh recorded)
    assert (no_mesh / "calibration" / "calibration.json").is_file()


def test_bad_arguments_are_one_line_and_exit_2(cli, raw_capture: Path, monkeypatch) -> None:
    from rig.cli import reprocess_cmd

    code, _, err = cli("reprocess", str(raw_capture.parent / "reprocess_nothing_here"))
    assert code == 2 and "reprocess_nothing_here" in err
    code, _, err = cli("reprocess", str(raw_capture), str(raw_capture))
    assert code == 2 and "named twice" in err
    code, _, err = cli("reprocess", str(raw_capture), "--mesh", "missing.ply")
    assert code == 2 and "--mesh missing.ply: no such file" in err
    monkeypatch.setattr(reprocess_cmd, "CONNECT_TIMEOUT_S", 1)
    t0 = time.monotonic()
    code, _, err = cli("reprocess", str(raw_capture), "--scheduler", "tcp://127.0.0.1:9",
                       "--mesh", MESH)
    assert code == 2 and "no Dask scheduler answered" in err
    assert time.monotonic() - t0 < 15


def test_hdr_on_a_capture_another_command_holds_is_refused(cli, raw_capture: Path) -> None:
    """Two merges (or a merge beside a capture) on one capture would write the same EXR
    files at once: the second is one line naming the holder, exit 2, and merges nothing."""
    import os

    from rig.lock_file import directory_lock

    before = sorted(p.name for p in (raw_capture / "hdr").rglob("*.exr")) \
        if (raw_capture / "hdr").exists() else []
    with directory_lock(raw_capture, "capture"):
        code, _, err = cli("hdr", str(raw_capture))
    assert code == 2 and f"is in use by pid {os.getpid()} (lumirig capture)" in err, err
    after = sorted(p.name for p in (raw_capture / "hdr").rglob("*.exr")) \
        if (raw_capture / "hdr").exists() else []
    assert after == before


def test_a_view_merged_with_another_shutter_precision_is_merged_again(raw_capture: Path,
                                                                      tmp_path: Path) -> None:
    """A merged view is up to date only for the same raws, noise model and shutter precision:
    a rig config whose ``shutter_rel`` changed (its sigma depends on it) merges it again, and
    so does a merged file cut short (its header, all that the up-to-date test reads, intact)."""
    from rig.capture_dir import CaptureDir
    from rig.exr import read_exr
    from rig.hdr import NoiseModel, hdr_path, merge_view

    copy = tmp_path / "capture"
    shutil.copytree(raw_capture, copy, ignore=shutil.ignore_patterns("hdr", ".lumirig.lock"))
    cap = CaptureDir.open(copy)
    view, records = next((v, r) for v, r in sorted(cap.brackets().items(),
                                                   key=lambda item: str(item[0]))
                         if v.part == "object")
    assert merge_view(cap, view, records, NoiseModel(), shutter_rel=0.0)
    assert not merge_view(cap, view, records, NoiseModel(), shutter_rel=0.0)
    before = read_exr(hdr_path(cap, view))[0]["sigma"]
    assert merge_view(cap, view, records, NoiseModel(), shutter_rel=0.01)
    after = read_exr(hdr_path(cap, view))[0]["sigma"]
    lit = before > 0
    assert (after[lit] >= before[lit]).all() and (after[lit] > before[lit]).any()
    path = hdr_path(cap, view)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])  # a copy cut short
    assert merge_view(cap, view, records, NoiseModel(), shutter_rel=0.01)
    np.testing.assert_array_equal(read_exr(path)[0]["sigma"], after)
