"""Sampling campaigns: a design of FE cases run in parallel into one HDF5 store.

* Experiments: ``transit`` (capillary transit, inputs (1/G*, R*, a*, γ*)) and ``indent``
  (the Worthen indentation, inputs the similarity groups λV/R_cell and γ/(G R_cell) of
  the indentation protocol of Bathe et al. 2002, realised in SI with G = ``oracle.experiments.indent.G_REF``).
* Designs: scrambled Sobol or Latin hypercube over a box of the inputs
  (``TRANSIT_BOX``: 1/G*, R*, log a*, γ*; ``INDENT_BOX``: log λV/R, log γ/(GR)), or points
  from a CSV file (transit: columns R_star, a_star, gamma_star and optionally
  inv_G_star or G_star; indent: lam_V_over_R, gamma_over_GR).
* Executors: local worker processes (``workers``), or a Dask distributed scheduler
  (``scheduler`` address, or a ``distributed.Client``).
* Resume: every run is keyed by its inputs, the oracle settings and the oracle version
  (``oracle.store.compute_key``); finished keys already in the store are skipped, so a
  campaign restarted after a crash or kill -9 only loses the runs that were in flight.
* One writer: the driver holds an exclusive lock on ``<store>.lock`` for the whole
  campaign (a second campaign on the same store is refused with a clear message) and
  opens the store only for each append (atomic, see ``oracle.store``), so readers can
  open it between appends.
* A run that raises is recorded as ``failed`` with the exception as its reason, never
  dropped; so is a run whose Dask worker died under it (``KilledWorker``), and the
  campaign goes on with the other runs.
* No orphans: local pool workers end within about a second of the driver's death
  (:func:`exit_with_parent`); Dask's worker processes already watch their parent (the
  nanny, or the driver of a LocalCluster). A driver killed with SIGKILL leaves no worker.
"""

from __future__ import annotations

import errno
import math
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import TransitError
from .status import Status
from .store import RunRecord, SampleStore, StoreError, compute_key
from .units import ParameterError, TransitGroups
from .experiments.protocol import CAMPAIGN_EXPERIMENTS, INDENT_BOX, TRANSIT_BOX, CampaignExperiment, campaign_experiment

# the libraries whose versions can change a run's numbers: a remesh made by another gmsh
# moves a default-resolution indentation stiffness by ~0.6 % (docs/validation/indent_table1.md)
NUMERIC_PACKAGES = ("numpy", "scipy", "scikit-fem", "gmsh", "qdldl")


def environment() -> dict:
    """Python and the numeric libraries' versions, for a store's provenance."""
    from importlib import metadata

    out = {"python": sys.version.split()[0]}
    for name in NUMERIC_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out

BOXES = {"transit": TRANSIT_BOX, "indent": INDENT_BOX}  # each experiment's CAMPAIGN.box

# Dask settings for workers that run FE jobs (``dask.config.set(DASK_WORKER_CONFIG)`` before
# starting a cluster; as YAML or DASK_* variables on a real one). Measured in
# docs/validation/benchmark_campaign.md: with Dask's defaults the runs took 1.36x as long
# as in local worker processes. The nanny's default MALLOC_TRIM_THRESHOLD_=65536 switches
# off glibc's dynamic mmap threshold, so every NumPy temporary above 128 KiB is mapped and
# unmapped again; and the workers' statistical profiler samples the FE thread every 10 ms.
# Both off, the Dask path costs a few per cent.
DASK_WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.nanny.pre-spawn-environ": {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1},
}
EXPERIMENTS = CAMPAIGN_EXPERIMENTS


def slurm_job_prologue() -> list[str]:
    """Shell lines for a batch job that starts Dask workers (``dask_jobqueue``'s
    ``job_script_prologue``): one BLAS thread, and ``DASK_WORKER_CONFIG`` as ``DASK_*``
    variables. A dict in ``DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON`` is merged with
    Dask's defaults, so the default ``MALLOC_TRIM_THRESHOLD_`` is named with ``None``, which
    the nanny drops."""
    pre = {"MALLOC_TRIM_THRESHOLD_": None, **DASK_WORKER_CONFIG["distributed.nanny.pre-spawn-environ"]}
    literal = "{" + ", ".join(f'"{k}": {v!r}' for k, v in pre.items()) + "}"  # a Python literal, for Dask
    profile = DASK_WORKER_CONFIG["distributed.worker.profile.enabled"]
    return ["export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1",
            "unset MALLOC_TRIM_THRESHOLD_",
            f"export DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON='{literal}'",
            f"export DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED={profile}"]


class CampaignError(TransitError):
    """A campaign cannot start (bad design, store in use, ...)."""


# --------------------------------------------------------------------------- designs


def box_design(n: int, kind: str = "sobol", box: dict | None = None, seed: int = 0) -> list[dict]:
    """n points of a scrambled Sobol or Latin-hypercube design over ``box`` (name ->
    (lo, hi)); names starting with ``log_`` are sampled in log and returned without the
    prefix, exponentiated."""
    from scipy.stats import qmc

    box = dict(TRANSIT_BOX if box is None else box)
    if not (isinstance(n, int) and n > 0):
        raise CampaignError(f"design size must be a positive integer, got {n!r}")
    for name, (lo, hi) in box.items():
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise CampaignError(f"bad range for {name}: ({lo}, {hi})")
    d = len(box)
    if kind == "sobol":
        sampler = qmc.Sobol(d, scramble=True, seed=seed)
        m = int(math.ceil(math.log2(n)))
        u = sampler.random_base2(m)[:n]
    elif kind == "lhs":
        u = qmc.LatinHypercube(d, seed=seed).random(n)
    else:
        raise CampaignError(f"unknown design {kind!r} (choose sobol or lhs)")
    lo = np.array([v[0] for v in box.values()])
    hi = np.array([v[1] for v in box.values()])
    x = lo + u * (hi - lo)
    out = []
    for row in x:
        p = {}
        for name, v in zip(box, row):
            if name.startswith("log_"):
                p[name[4:]] = float(math.exp(v))
            else:
                p[name] = float(v)
        out.append(p)
    return out


def csv_design(path: str, experiment: str = "transit") -> list[dict]:
    """Points from a CSV file with a header row: transit R_star, a_star, gamma_star and
    optionally one of inv_G_star or G_star (empty = Newtonian); indent lam_V_over_R,
    gamma_over_GR. Raises :class:`CampaignError` for an unreadable, binary or non-UTF-8
    file, missing or conflicting columns, a non-number, a short row or a repeated point."""
    from .tables import read_table, refuse_duplicates

    kind = _experiment(experiment)
    rows, _, header = read_table(path, kind.columns, CampaignError, "design (CSV)")
    if {"inv_G_star", "G_star"} <= set(header):
        raise CampaignError(f"{path}: give one of inv_G_star or G_star, not both")
    out = []
    for r in rows:
        try:
            p = kind.read_point(r)
        except (ValueError, ZeroDivisionError):
            raise CampaignError(f"{path}:{r['_line']}: not a number in {', '.join(f'{k}={r[k]!r}' for k in header)}") from None
        if not all(math.isfinite(v) for v in p.values()):
            raise CampaignError(f"{path}:{r['_line']}: a value is not finite ({p})")
        r["_point"] = tuple(sorted(p.items()))
        out.append(p)
    refuse_duplicates(path, rows, lambda r: r["_point"], CampaignError, "design point")
    return out


def _experiment(name: str) -> CampaignExperiment:
    """The campaign view of experiment ``name``; CampaignError if campaigns cannot run it."""
    try:
        return campaign_experiment(name)
    except KeyError:
        raise CampaignError(f"unknown experiment {name!r} (choose {', '.join(EXPERIMENTS)})") from None


def transit_groups(point: dict) -> TransitGroups:
    """The groups of a transit design point (``oracle.experiments.transit.point_groups``)."""
    from .experiments.transit import point_groups

    return point_groups(point)


# --------------------------------------------------------------------------- jobs


@dataclass(frozen=True)
class Job:
    experiment: str
    point: dict
    resolution: str
    key: str = ""


def make_job(point: dict, resolution: str, experiment: str = "transit") -> Job:
    """The job of one design point, keyed by the record its run will have (the key is
    computed before the run, so a campaign skips what its store holds). Raises
    ParameterError / ValueError for a point outside the experiment's domain."""
    kind = _experiment(experiment)
    probe = kind.record(point, resolution, Status.FAILED, "probe")
    return Job(experiment, dict(point), resolution, compute_key(probe))


def failed_record(job: Job, reason: str, wall_s: float = 0.0) -> RunRecord:
    """The ``failed`` record of a job that produced no result (its worker died, ...), with
    the same inputs, settings and so the same key as the run would have had."""
    return _experiment(job.experiment).failed_record(job.point, job.resolution, reason, wall_s)


# --------------------------------------------------------------------------- orphan workers

PARENT_POLL_S = 0.5


def exit_with_parent(parent_pid: int | None = None, poll_s: float = PARENT_POLL_S) -> None:
    """Start a daemon thread that ends this process (``os._exit(70)``) as soon as its parent
    is no longer ``parent_pid`` (default: the current parent), i.e. the parent died and the
    process was re-parented. Worker processes call it so that a driver killed with SIGKILL
    leaves no worker behind (a multiprocessing pool's workers hold their own copy of the
    task pipe and would wait on it for ever)."""
    import threading

    parent = os.getppid() if parent_pid is None else int(parent_pid)

    def watch():
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(70)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _pool_worker_init(parent_pid: int) -> None:
    exit_with_parent(parent_pid)


def run_job(job: Job) -> RunRecord:
    """Run one job in a worker; an exception becomes a ``failed`` record with its reason."""
    return _experiment(job.experiment).run_recorded(job.point, job.resolution)


# --------------------------------------------------------------------------- driver


# flock errors that mean "this filesystem cannot lock", not "another process holds the lock"
_NO_FLOCK = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL} | (
    {errno.ENOTSUP} if hasattr(errno, "ENOTSUP") else set())


class _WriterLock:
    """Exclusive advisory lock on <store>.lock for the duration of a campaign."""

    def __init__(self, store_path: str):
        self.path = os.fspath(store_path) + ".lock"
        self._fh = None

    def __enter__(self):
        import fcntl

        self._fh = open(self.path, "a+")
        try:
            fcntl.flock(self._fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in _NO_FLOCK:
                self._fh.close()
                raise CampaignError(
                    f"{self.path[:-5]}: the filesystem of this store does not support file locks (flock: "
                    f"{errno.errorcode.get(exc.errno, exc.errno)}), as on some Lustre or NFS mounts; the campaign's "
                    "one-writer guarantee needs them: put the store on a local disk or a filesystem mounted with "
                    "flock support (Lustre: -o flock) and copy it afterwards") from None
            self._fh.seek(0)
            who = self._fh.read().strip() or "another process"
            self._fh.close()
            raise CampaignError(f"{self.path[:-5]}: another campaign is writing to this store ({who}); "
                                "only one writer at a time") from None
        self._fh.seek(0)
        self._fh.truncate()
        self._fh.write(f"pid {os.getpid()}")
        self._fh.flush()
        return self

    def __exit__(self, *exc):
        import fcntl

        try:
            fcntl.flock(self._fh, fcntl.LOCK_UN)
        finally:
            self._fh.close()
            try:
                os.remove(self.path)
            except OSError:
                pass


@dataclass
class CampaignSummary:
    total: int = 0
    skipped: int = 0
    run: int = 0
    by_status: dict = field(default_factory=dict)
    wall_s: float = 0.0
    interrupted: bool = False

    def as_dict(self) -> dict:
        """The summary in JSON types (``by_status`` keyed by the statuses' text)."""
        return dict(total=self.total, skipped=self.skipped, run=self.run,
                    by_status={str(k): v for k, v in self.by_status.items()},
                    wall_s=self.wall_s, interrupted=self.interrupted)


class _Progress:
    def __init__(self, n: int, stream=None):
        self.n, self.k, self.t0 = n, 0, time.perf_counter()
        self.stream = stream if stream is not None else sys.stderr
        self.counts: dict[str, int] = {}

    def update(self, status: str):
        self.k += 1
        self.counts[status] = self.counts.get(status, 0) + 1
        el = time.perf_counter() - self.t0
        eta = el / self.k * (self.n - self.k)
        width = 24
        filled = int(width * self.k / max(self.n, 1))
        c = " ".join(f"{s} {v}" for s, v in sorted(self.counts.items()))
        end = "\r" if getattr(self.stream, "isatty", lambda: False)() and self.k < self.n else "\n"
        self.stream.write(f"[{'#' * filled}{'.' * (width - filled)}] {self.k}/{self.n}  {c}  "
                          f"elapsed {el:.0f} s  ETA {eta:.0f} s{end}")
        self.stream.flush()


def append_record(store_path, rec: RunRecord, overwrite: bool = False, retries: int = 100,
                  pause: float = 0.1) -> None:
    """Append one record (an already stored key is kept unless ``overwrite``), retrying
    briefly while another process holds the file at that moment."""
    for i in range(retries):
        try:
            with SampleStore(store_path, "a") as st:
                if overwrite or compute_key(rec) not in st:
                    st.append(rec, overwrite=overwrite)
            return
        except StoreError as exc:
            if "lock" not in str(exc).lower() or i == retries - 1:
                raise
            time.sleep(pause)


def run_campaign(points: list[dict], store: str, resolution: str = "default", workers: int = 1,
                 scheduler=None, progress: bool = True, experiment: str = "transit",
                 limit: int | None = None) -> CampaignSummary:
    """Run every point not yet in ``store`` (at most ``limit`` of them: a chunk of a long
    campaign); returns the summary. ``scheduler``: a Dask scheduler address or a
    ``distributed.Client`` (then ``workers`` is ignored)."""
    _experiment(experiment)
    if not (isinstance(workers, int) and workers >= 1):
        raise CampaignError(f"workers must be a positive integer, got {workers!r}")
    try:
        jobs = [make_job(p, resolution, experiment) for p in points]  # validate everything first
    except (ParameterError, ValueError, KeyError) as exc:
        raise CampaignError(f"bad design point: {exc}") from None
    summary = CampaignSummary(total=len(jobs))
    t0 = time.perf_counter()
    with _WriterLock(store):
        done = set()
        if os.path.exists(store):
            with SampleStore(store, "r") as st:
                done = set(st.keys())
        else:
            with SampleStore(store, "a"):
                pass
        seen = set()
        todo = []
        for j in jobs:
            if j.key in done or j.key in seen:
                summary.skipped += 1
            else:
                seen.add(j.key)
                todo.append(j)
        if limit is not None:
            todo = todo[: max(int(limit), 0)]
        bar = _Progress(len(todo)) if progress and todo else None

        def finished(rec):
            append_record(store, rec)
            summary.run += 1
            summary.by_status[rec.status] = summary.by_status.get(rec.status, 0) + 1
            if bar:
                bar.update(rec.status)

        try:
            if not todo:
                pass
            elif scheduler is not None:
                _run_dask(todo, scheduler, finished)
            elif workers == 1:
                for j in todo:
                    finished(run_job(j))
            else:
                _run_local(todo, workers, finished)
        except KeyboardInterrupt:
            summary.interrupted = True
    summary.wall_s = time.perf_counter() - t0
    return summary


def spawn_pool(workers: int):
    """A spawn-context multiprocessing pool whose workers end within ``PARENT_POLL_S`` of
    this process's death (:func:`exit_with_parent`)."""
    from multiprocessing import get_context

    return get_context("spawn").Pool(workers, initializer=_pool_worker_init, initargs=(os.getpid(),))


def _run_local(todo, workers, finished):
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    pool = spawn_pool(workers)
    try:
        for rec in pool.imap_unordered(run_job, todo):
            finished(rec)
        pool.close()
    except BaseException:
        pool.terminate()  # workers in flight are lost; everything finished is stored
        raise
    finally:
        pool.join()


def _worker_settings() -> dict:
    """On a Dask worker: the settings that slow FE runs down (see DASK_WORKER_CONFIG)."""
    import dask

    return dict(malloc_trim=os.environ.get("MALLOC_TRIM_THRESHOLD_"),
                profile=bool(dask.config.get("distributed.worker.profile.enabled", True)))


def _slow_workers(settings: dict) -> list:
    """Workers (address -> :func:`_worker_settings`) whose settings slow FE runs down."""
    return [w for w, s in settings.items() if s.get("malloc_trim") is not None or s.get("profile")]


def _run_dask(todo, scheduler, finished):
    try:
        from distributed import Client, as_completed
        from distributed.scheduler import KilledWorker
    except ImportError:  # pragma: no cover
        raise CampaignError("the Dask executor needs 'distributed' (pip install -e '.[cluster]')") from None
    own = not isinstance(scheduler, Client)
    client = Client(scheduler) if own else scheduler
    try:
        slow = _slow_workers(client.run(_worker_settings))
        if slow:
            import warnings

            warnings.warn(f"Dask workers {sorted(slow)[:4]} run with MALLOC_TRIM_THRESHOLD_ set or their profiler on: "
                          "FE runs take about 1.3x as long there (docs/campaigns.md); start the workers with "
                          "oracle.campaign.DASK_WORKER_CONFIG", RuntimeWarning)
        futures = {client.submit(run_job, j, key=f"{j.experiment}-{j.key}", pure=False): j for j in todo}
        for fut in as_completed(list(futures)):
            try:
                rec = fut.result()
            except KilledWorker as exc:  # the worker died running it (OOM, segfault, node lost): record, go on
                rec = failed_record(futures[fut], f"KilledWorker: the Dask worker died while running this job "
                                                  f"({exc})")
            finished(rec)
    finally:
        if own:
            client.close()
