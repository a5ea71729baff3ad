"""Run a sweep on Dask distributed: one task per grid point, results streamed to CSV.

Every finished point appends its rows to ``results.csv`` (flushed and fsynced), so an
interrupted sweep loses nothing done and ``resume`` runs only the missing points. A point that
fails is written to ``failures.csv`` with its parameters and the error; the others go on.
"""

from __future__ import annotations

import csv
import logging
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any

from companion.config import Mission
from companion.errors import CompanionError
from companion.localization import REFERENCES
from companion.simulate.job import experiments
from companion.simulate.monte_carlo import simulate
from companion.simulate.output import summarize
from companion.sweep.spec import GridPoint, Sweep, point_mission

log = logging.getLogger(__name__)

RESULTS = "results.csv"
FAILURES = "failures.csv"


def run_point(mission: Mission, strategies: tuple[str, ...],
              references: tuple[str, ...]) -> list[dict[str, Any]]:
    """One grid point: the same simulate core as `companion simulate` (one process)."""
    loc = mission.localization
    rows: list[dict[str, Any]] = []
    refs = tuple(r for r in REFERENCES if r in references)
    for label, spec in experiments(mission, strategies, refs).items():
        result = simulate(spec, workers=1)
        rows += [asdict(r) for r in summarize(result, label, loc.threshold_m,
                                              loc.reliability_beta_m)]
    return rows


@dataclass
class SweepOutcome:
    """How a sweep ended: points done now, already done before, and failed (id -> error)."""

    ran: int = 0
    skipped: int = 0
    failed: dict[str, str] = field(default_factory=dict)


def done_points(out_dir: Path) -> set[str]:
    """Point ids already in results.csv (a partial last line is ignored)."""
    path = out_dir / RESULTS
    if not path.exists():
        return set()
    with path.open(newline="", encoding="utf-8") as f:
        return {row["point_id"] for row in csv.DictReader(f) if row.get("point_id")
                and row.get("no_fix_fraction") not in (None, "")}


@contextmanager
def dask_client(scheduler: str | None, workers: int) -> Iterator[Any]:
    """A Dask client on a new LocalCluster (loopback only; its HTTP endpoint on a free port) or a
    running scheduler."""
    from dask.distributed import Client, LocalCluster

    if not logging.getLogger().isEnabledFor(logging.DEBUG):
        logging.getLogger("distributed").setLevel(logging.WARNING)  # its INFO chatter
    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      host="127.0.0.1", dashboard_address="127.0.0.1:0") as cluster, \
            Client(cluster) as client:
        yield client


def run_sweep(sweep: Sweep, out_dir: Path, *, workers: int = 2, scheduler: str | None = None,
              resume: bool = False,
              on_point: Callable[[GridPoint, str | None], None] | None = None) -> SweepOutcome:
    """Run every missing point; ``on_point(point, error)`` is called as each one finishes."""
    from dask.distributed import as_completed

    out_dir.mkdir(parents=True, exist_ok=True)
    results = out_dir / RESULTS
    if not resume and results.exists():
        raise CompanionError(f"{results} exists: use --resume to continue it, or another --out")
    done = done_points(out_dir) if resume else set()
    outcome = SweepOutcome(skipped=sum(p.point_id in done for p in sweep.points))
    todo: list[tuple[GridPoint, Mission]] = []
    for point in sweep.points:
        if point.point_id in done:
            continue
        try:
            todo.append((point, point_mission(sweep, point)))
        except CompanionError as e:  # an invalid axis value fails its point only
            _failed(out_dir, point, str(e), outcome, on_point)
    if not todo:
        return outcome
    with dask_client(scheduler, workers) as client, _RowWriter(results, sweep) as writer:
        futures = {client.submit(run_point, mission, sweep.strategies, sweep.references,
                                 key=f"sweep-point-{point.seed}", pure=False): point
                   for point, mission in todo}
        for future in as_completed(futures):
            point = futures[future]
            try:
                rows = future.result()
            except Exception as e:  # a failing task is reported; the others go on
                _failed(out_dir, point, f"{type(e).__name__}: {e}", outcome, on_point)
                continue
            writer.write(point, rows)
            outcome.ran += 1
            if on_point:
                on_point(point, None)
    return outcome


def _failed(out_dir: Path, point: GridPoint, error: str, outcome: SweepOutcome,
            on_point: Callable[[GridPoint, str | None], None] | None) -> None:
    log.warning("sweep point %s failed: %s", point.point_id, error)
    outcome.failed[point.point_id] = error
    path = out_dir / FAILURES
    new = not path.exists()
    with path.open("a", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        if new:
            out.writerow(["point_id", "seed", "error"])
        out.writerow([point.point_id, point.seed, error])
    if on_point:
        on_point(point, error)


def _drop_partial_line(path: Path) -> None:
    """Cut a last line left without its newline by an interrupted write."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        path.write_bytes(data[: data.rfind(b"\n") + 1])


class _RowWriter:
    """Appends one point's rows at a time to results.csv, durably."""

    def __init__(self, path: Path, sweep: Sweep) -> None:
        self.path, self.axes = path, list(sweep.axes)
        self._file: IO[str] | None = None
        self._writer: csv.DictWriter[str] | None = None

    def __enter__(self) -> _RowWriter:
        return self

    def write(self, point: GridPoint, rows: list[dict[str, Any]]) -> None:
        if self._writer is None:
            _drop_partial_line(self.path)
            new = not self.path.exists() or self.path.stat().st_size == 0
            self._file = self.path.open("a", newline="", encoding="utf-8")
            columns = ["point_id", "seed", *self.axes, *rows[0].keys()]
            self._writer = csv.DictWriter(self._file, fieldnames=columns)
            if new:
                self._writer.writeheader()
        assert self._file is not None
        assert self._writer is not None
        for row in rows:
            self._writer.writerow({"point_id": point.point_id, "seed": point.seed,
                                   **point.values, **row})
        self._file.flush()
        os.fsync(self._file.fileno())

    def __exit__(self, *exc: object) -> None:
        if self._file is not None:
            self._file.close()
