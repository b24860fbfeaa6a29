"""Runs a sweep's pending cases on Dask distributed, batch by batch, into a :class:`SweepFolder`.

* No ``--scheduler``: an embedded ``LocalCluster`` on 127.0.0.1, one worker process per core
  (``threads_per_worker=1``: the kernel is single-threaded numba, and a process per core
  sidesteps the GIL), dashboard off unless ``--dashboard PORT`` (then on 127.0.0.1:PORT).
* ``--scheduler tcp://HOST:8786``: an existing cluster (``dask scheduler`` + ``dask worker``,
  or dask-jobqueue on SLURM/PBS); its workers must import this package.
* Each task is one batch of cases; the scheduler hands them out and, when a worker is lost,
  runs its batches again on another (``distributed.scheduler.allowed-failures``, default 3).
  A batch that killed workers that often is recorded as ERROR rows, never aborting the sweep.
* Results come back to the client, which writes one Parquet file per batch (store.py), so the
  folder needs no shared file system, and a batch is written exactly once.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

from .cases import Case
from .progress import Progress
from .runner import ERROR, METRICS, WarmKernels, run_batch
from .store import SweepFolder

#: cases per task when the spec names no batch_size: about this many tasks per worker, so the
#: load balances while the scheduling overhead (~1 ms a task) stays small next to the cases
TASKS_PER_WORKER = 8
MAX_BATCH = 64


@dataclass(frozen=True)
class SweepOutcome:
    total: int
    skipped: int
    ran: int
    failed: int
    errors: int


def batch_size_for(n_cases: int, n_workers: int, asked: int | None) -> int:
    if asked:
        return asked
    return max(1, min(MAX_BATCH, math.ceil(n_cases / (max(1, n_workers) * TASKS_PER_WORKER))))


@contextlib.contextmanager
def dask_client(scheduler: str | None, n_workers: int | None, dashboard_port: int | None):
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler, timeout="30s") as client:
            yield client
        return
    # Without --dashboard the scheduler still serves its small HTTP API (health, metrics), by
    # default on 8787 with a "Perhaps you already have a cluster running?" warning when a second
    # sweep or a dashboard holds it: a free loopback port instead, and no dashboard
    http = ({"dashboard": False, "dashboard_address": "127.0.0.1:0"} if dashboard_port is None
            else {"dashboard": True, "dashboard_address": f"127.0.0.1:{dashboard_port}"})
    with LocalCluster(n_workers=n_workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                      host="127.0.0.1", scheduler_port=0, scheduler_kwargs=http,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        yield client


def _lost_batch_rows(batch: list[Case], exc: BaseException) -> list[tuple[dict, None]]:
    why = f"{type(exc).__name__}: {exc}"[:300]
    rows = []
    for case in batch:
        row = {name: None for name, _ in METRICS}
        row.update(exit_reason=ERROR, error=why)
        rows.append(({"case_id": case.case_id, "seed": case.seed, **case.inputs, **row}, None))
    return rows


def run_sweep(spec, cases: list[Case], out: Path, *, scheduler: str | None = None, n_workers: int | None = None,
              keep_tables: bool = False, mcap_writer=None, dashboard_port: int | None = None,
              progress: str = "auto", say=print) -> SweepOutcome:
    """``keep_tables``: each case's state table as Parquet; ``mcap_writer`` (store.TableWriter):
    also, or only, as an MCAP log (``sweep --mcap``)."""
    from distributed import as_completed

    with SweepFolder(out, spec, cases, parquet_tables=keep_tables, mcap_writer=mcap_writer) as folder:
        done = folder.done_ids()
        pending = [c for c in cases if c.case_id not in done]
        skipped = len(cases) - len(pending)
        if skipped:
            say(f"sweep: {skipped} of {len(cases)} cases already in {out}: skipped")
        if not pending:
            return SweepOutcome(len(cases), skipped, 0, 0, 0)
        with dask_client(scheduler, n_workers, dashboard_port) as client:
            workers = len(client.scheduler_info().get("workers", {})) or (n_workers or os.cpu_count() or 1)
            if client.dashboard_link and (scheduler or dashboard_port is not None):
                say(f"sweep: Dask dashboard {client.dashboard_link}")
            client.register_plugin(WarmKernels(), name=WarmKernels.name)
            size = batch_size_for(len(pending), workers, spec.batch_size)
            batches = [pending[i:i + size] for i in range(0, len(pending), size)]
            keys = ["sweep-batch-" + hashlib.sha256(",".join(c.case_id for c in b).encode()).hexdigest()[:16]
                    for b in batches]
            say(f"sweep: {len(pending)} cases in {len(batches)} batches of up to {size} on {workers} workers")
            futures = client.map(run_batch, batches, keep_tables=keep_tables or mcap_writer is not None, key=keys,
                                 pure=False)
            batch_of = {f.key: b for f, b in zip(futures, batches)}
            failed = errors = 0
            with Progress(len(cases), skipped, progress) as bar:
                for future in as_completed(futures):
                    try:
                        results = future.result()
                    except Exception as exc:  # KilledWorker after allowed-failures, or a lost batch
                        results = _lost_batch_rows(batch_of[future.key], exc)
                    folder.write_batch(results)
                    e = sum(1 for r, _ in results if r["exit_reason"] == ERROR)
                    f = sum(1 for r, _ in results if r["exit_reason"] not in ("COMPLETED", ERROR))
                    errors += e
                    failed += f
                    bar.update(len(results), f, e)
                    future.release()
        return SweepOutcome(len(cases), skipped, len(pending), failed, errors)
