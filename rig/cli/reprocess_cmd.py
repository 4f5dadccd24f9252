"""``lumirig reprocess``: HDR merge, calibration and reconstruction of many captures on a
Dask cluster (a local one by default), each stage a task that writes the same files as its
single-machine command; a rerun resumes from what is on disk."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from rig.cli.config_kinds import load_any
from rig.cli.reprocess_stages import STAGES, Job, calibrate, hdr, reconstruct
from rig.errors import ConfigError, LumirigError

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
CONNECT_TIMEOUT_S = 10


class CapturesFailed(LumirigError):
    """One or more captures could not be reprocessed (the others were)."""


def _mesh_for(capture: Path, mesh: Path | None) -> Path | None:
    """``--mesh`` for one capture: a relative path inside the capture if it is there, else
    relative to the current directory; None: the capture's recorded mesh (see the stages)."""
    if mesh is None:
        return None
    if not mesh.is_absolute() and (capture / mesh).is_file():
        return (capture / mesh).resolve()
    if not mesh.is_file():
        raise ConfigError(f"--mesh {mesh}: no such file (in {capture} or here)")
    return mesh.resolve()


def jobs(captures: list[Path], mesh: Path | None, calibration_config: Path | None,
         reconstruct_config: Path | None, force: bool) -> list[Job]:
    """The captures as jobs, checked before anything is submitted: each must be a capture
    directory, named once."""
    from rig.capture_dir import CaptureDir

    _, cal = load_any(calibration_config or CONFIGS / "calibration" / "default.toml",
                      expect="calibration")
    _, rec = load_any(reconstruct_config or CONFIGS / "reconstruct" / "default.toml",
                      expect="reconstruct")
    out, seen = [], set()
    for capture in captures:
        root = capture.resolve()
        if root in seen:
            raise ConfigError(f"{capture}: named twice")
        seen.add(root)
        CaptureDir.open(root)  # a clear error for a folder that is not a capture
        out.append(Job(root, _mesh_for(root, mesh), cal, rec, force))
    return out


@contextlib.contextmanager
def cluster_client(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A Dask client: of the scheduler at ``scheduler``, or of a new local cluster of
    ``workers`` processes (default: one per core) with one thread each."""
    import distributed

    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: no Dask scheduler answered within "
                              f"{CONNECT_TIMEOUT_S} s ({exc}); start one with `dask scheduler` "
                              "and workers with `dask worker ADDRESS`") from None
        with client:
            yield client
        return
    import dask

    from reconstruct.threads import cores

    logging.getLogger("distributed").setLevel(logging.ERROR)
    n = workers or cores()
    # Dask gives each worker one BLAS/OpenMP thread; a stage uses the worker's share of the
    # cores, as the single-machine command uses them all. Dask's eager malloc trimming
    # (MALLOC_TRIM_THRESHOLD_) is left out: stages allocate and free large arrays all the
    # time, and returning each to the system made them slower (bench/reprocess.py).
    share = str(max(1, cores() // n))
    environ = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ").items()
               if k != "MALLOC_TRIM_THRESHOLD_"}
    environ.update({k: share for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS",
                                       "OPENBLAS_NUM_THREADS")})
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}), \
            local_cluster(n) as cluster, distributed.Client(cluster) as c:
        yield c


@contextlib.contextmanager
def local_cluster(workers: int, **options: Any) -> Iterator[Any]:
    """A Dask LocalCluster of ``workers`` processes with one thread each (``options`` passed
    on), closed on exit. Dask gives each worker 5 s to stop; on a machine busy with other work
    that can pass while the results are all in, and the close's TimeoutError would turn a
    finished run into a traceback: the workers are then left to end with this process."""
    import distributed

    cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1,
                                       processes=True, **options)
    try:
        yield cluster
    finally:
        try:
            cluster.close()
        except TimeoutError:
            logging.getLogger("lumirig.reprocess").warning(
                "reprocess: the local Dask workers were slow to stop (a busy machine); they "
                "end with this command")


def run_jobs(client: Any, todo: list[Job], console: Console) -> dict[str, dict[str, Any]]:
    """Submit every capture's stages (each after the one before) and wait for all; a failed
    stage fails its capture's later stages only. Returns per capture its stages' results or
    the error that stopped it."""
    import distributed

    futures: dict[Any, tuple[Job, str]] = {}
    for job in todo:
        f_hdr = client.submit(hdr, job, pure=False, key=f"hdr-{job.name}-{id(job)}")
        f_cal = client.submit(calibrate, job, f_hdr, pure=False,
                              key=f"calibrate-{job.name}-{id(job)}")
        f_rec = client.submit(reconstruct, job, f_cal, pure=False,
                              key=f"reconstruct-{job.name}-{id(job)}")
        for f, stage in ((f_hdr, "hdr"), (f_cal, "calibrate"), (f_rec, "reconstruct")):
            futures[f] = (job, stage)
    results: dict[str, dict[str, Any]] = {str(j.capture): {"stages": {}, "error": None}
                                          for j in todo}
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn())
    with Progress(*columns, console=console) as bar:
        task = bar.add_task("reprocessing", total=len(futures))
        for future in distributed.as_completed(list(futures)):
            job, stage = futures[future]
            entry = results[str(job.capture)]
            if future.status == "finished":
                entry["stages"][stage] = future.result()
            elif entry["error"] is None:  # the first stage that failed; later ones follow it
                exc = future.exception()
                entry["error"] = {"stage": stage, "message": str(exc) or type(exc).__name__,
                                  "bad_input": isinstance(exc, LumirigError)}
            bar.advance(task)
            bar.update(task, description=f"{job.name}: {stage} {future.status}")
    return results


def reprocess(
    captures: Annotated[list[Path], typer.Argument(help="capture directories")],
    scheduler: Annotated[str | None, typer.Option(
        help="address of a running Dask scheduler (tcp://host:8786); default: a local "
             "cluster")] = None,
    workers: Annotated[int | None, typer.Option(
        min=1, help="worker processes of the local cluster (default: one per core)")] = None,
    mesh: Annotated[Path | None, typer.Option(
        help="mesh to reconstruct on (a relative path is looked up inside each capture "
             "first); default: the mesh of each capture's last reconstruction")] = None,
    calibration_config: Annotated[Path | None, typer.Option(
        help="calibration config (default configs/calibration/default.toml)")] = None,
    reconstruct_config: Annotated[Path | None, typer.Option(
        help="reconstruction config (default configs/reconstruct/default.toml)")] = None,
    force: Annotated[bool, typer.Option(help="redo every stage even when up to date")] = False,
) -> None:
    """Merge HDR, calibrate and reconstruct every capture on a Dask cluster, with the same
    files as the single-machine commands; a capture that fails does not stop the others."""
    console = Console(soft_wrap=True)
    if scheduler is not None and workers is not None:
        raise ConfigError("--workers: only for the local cluster; a cluster given with "
                          "--scheduler has the workers started on it")
    todo = jobs(captures, mesh, calibration_config, reconstruct_config, force)
    with cluster_client(scheduler, workers) as client:
        where = scheduler or f"a local cluster of {len(client.nthreads())} workers"
        console.print(f"{len(todo)} captures on {where}; dashboard: {client.dashboard_link}")
        results = run_jobs(client, todo, console)
    _print(console, todo, results)
    failed = [(c, r["error"]) for c, r in results.items() if r["error"] is not None]
    if failed:
        first, error = failed[0]
        more = f" (and {len(failed) - 1} more captures)" if len(failed) > 1 else ""
        message = (f"{first}: {error['stage']} failed: {error['message']}{more}; the other "
                   "captures are done: fix it and rerun the same command")
        if all(e["bad_input"] for _, e in failed):
            raise CapturesFailed(message)
        Console(stderr=True, soft_wrap=True).print(f"[bold red]error:[/] {message}")
        raise typer.Exit(1)


def _print(console: Console, todo: list[Job], results: dict[str, dict[str, Any]]) -> None:
    table = Table(title="reprocessing")
    table.add_column("capture")
    for stage in STAGES:
        table.add_column(stage)
    for job in todo:
        entry = results[str(job.capture)]
        cells = []
        for stage in STAGES:
            done = entry["stages"].get(stage)
            error = entry["error"]
            if done is not None:
                cells.append(f"{done['did']} ({done['seconds']:.1f} s)")
            elif error is not None and error["stage"] == stage:
                cells.append(f"[red]failed[/]: {error['message']}")
            else:
                cells.append("-")
        table.add_row(str(job.capture), *cells)
    console.print(table)
