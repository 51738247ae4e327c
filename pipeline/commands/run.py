"""``mlo run INPUT... --out DIR``: the whole pipeline on XTF legs.

Exit status: 0 when every leg completed, 1 when some legs failed (the others'
results are written and the failures are listed in ``summary.json``), 2 on bad
arguments or inputs.

Everything that can be checked is checked before any work (:func:`check_execution_options`):
the configuration, the scheduler (a ``tcp://`` address must answer), the output
and cache folders (they must be folders this process can write into), and no
other run may be writing into the output folder (:class:`pipeline.outdir.RunLock`).
``--workers`` is lowered to what the machine and the survey can use (:func:`cap_workers`).

The legs' own warnings (:class:`mlo.errors.MLOWarning`: navigation repaired, ...)
are recorded in ``summary.json`` and printed once, by the summary
(``warning LEG: MESSAGE``): while the survey runs they are not shown again, neither
here nor by the workers of the local cluster (:func:`dask_setup`, a worker preload).

The analyst's review (:mod:`pipeline.review`) is carried over to the new targets
after the run (:func:`carry_over_review`): from ``--review FILE``, else from
``OUT/review.csv`` of an earlier run in the folder; the result replaces
``OUT/review.csv`` and the summary says ``review: N labels carried over, M unmatched``.
"""

from __future__ import annotations

import argparse
import socket
import struct
import sys
import warnings
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

from mlo.errors import ConfigError, MLOError, MLOWarning
from pipeline.cores import cpu_cores
from pipeline.outdir import RunLock, check_out_dir

if TYPE_CHECKING:  # imported lazily at run time, so that 'mlo --help' stays fast
    from pipeline.config import PipelineConfig
    from pipeline.report import RunSummary

__all__ = [
    "DEFAULT_SCHEDULER_PORT",
    "SCHEDULER_PROBE_TIMEOUT",
    "WORKER_MEMORY_BYTES",
    "add_arguments",
    "add_execution_arguments",
    "cap_workers",
    "carry_over_review",
    "check_execution_options",
    "check_scheduler_reachable",
    "config_from_args",
    "dask_setup",
    "default_scheduler",
    "execute",
    "load_review",
    "run",
]

#: Memory set aside per worker process by :func:`cap_workers`: a worker holds one
#: leg at a time; a simulated 2-leg survey peaks at 0.27 GB in one process
#: (``--scheduler synchronous``), a real leg of a few thousand pings at a few times that.
WORKER_MEMORY_BYTES = 1 << 30

#: Seconds :func:`check_scheduler_reachable` waits for a scheduler to accept a connection.
SCHEDULER_PROBE_TIMEOUT = 3.0

#: The port of ``tcp://HOST`` without one (``distributed``'s default scheduler port).
DEFAULT_SCHEDULER_PORT = 8786


def add_execution_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``mlo run`` and ``mlo demo``: config, scheduler, cache, progress."""
    parser.add_argument(
        "--config", type=Path, default=None, metavar="FILE", help="TOML configuration file"
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="worker processes of a local dask.distributed cluster "
        "(default: one per CPU core, at most one per leg)",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="a running dask scheduler 'tcp://HOST:PORT', or a local dask scheduler: "
        "'threads', 'processes' or 'synchronous'",
    )
    parser.add_argument(
        "--cache-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="where per-leg results are cached (default OUT/.cache)",
    )
    parser.add_argument(
        "--no-cache", action="store_true", help="recompute everything and cache nothing"
    )
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress display (legs done, each running leg's stage, time left; there is "
        "none anyway when the output is not a terminal: a redrawn display would flood a log file)",
    )
    parser.add_argument(
        "--print-config",
        action="store_true",
        help="print the configuration in effect (TOML, defaults included) and exit",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mlo run``."""
    parser.add_argument(
        "inputs", nargs="+", type=Path, metavar="INPUT", help="XTF files or folders of them"
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--review",
        type=Path,
        default=None,
        metavar="FILE",
        help="an analyst's review.csv to carry over to the new targets (matched by position) "
        "into OUT/review.csv (default: OUT/review.csv of an earlier run, if there is one)",
    )
    add_execution_arguments(parser)


def config_from_args(args: argparse.Namespace) -> PipelineConfig:
    """The PipelineConfig from ``--config`` and ``--no-cache``."""
    from pipeline.config import PipelineConfig

    config = PipelineConfig() if args.config is None else PipelineConfig.from_toml(args.config)
    if args.no_cache:
        config = config.replace(cache={"enabled": False})
    return config


def _available_memory() -> int | None:
    """Bytes of memory available to new processes, or None when unknown."""
    try:
        import psutil
    except ImportError:
        pass
    else:
        return int(psutil.virtual_memory().available)
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def cap_workers(
    requested: int,
    n_legs: int,
    *,
    cores: int | None = None,
    available_bytes: int | None = None,
    worker_bytes: int = WORKER_MEMORY_BYTES,
) -> tuple[int, str | None]:
    """The number of local worker processes to start for ``--workers requested``.

    At most one per CPU core this process may use, one per leg (a leg is one
    task: a worker more has nothing to do) and one per ``worker_bytes`` of
    available memory; never fewer than one.

    Parameters
    ----------
    requested : int
        ``--workers``, >= 1.
    n_legs : int
        Legs in the survey.
    cores : int, optional
        CPU cores to allow for; default those of this process's affinity mask
        (``os.sched_getaffinity``), else ``os.cpu_count()``.
    available_bytes : int, optional
        Available memory; default psutil's ``virtual_memory().available``, else
        ``MemAvailable`` of ``/proc/meminfo``; no memory limit when neither is known.
    worker_bytes : int, default WORKER_MEMORY_BYTES
        Memory to set aside per worker.

    Returns
    -------
    n : int
        Workers to start, ``1 <= n <= requested``.
    reason : str or None
        Why ``n < requested``: the limits that set ``n`` (e.g. ``"2 CPU cores"``,
        ``"1 CPU core, 1 leg"``); None when the request stands.
    """
    cores = cpu_cores() if cores is None else cores
    available_bytes = _available_memory() if available_bytes is None else available_bytes
    limits = [(max(1, cores), _plural(cores, "CPU core")), (max(1, n_legs), _plural(n_legs, "leg"))]
    if available_bytes is not None:
        by_memory = max(1, available_bytes // worker_bytes)
        limits.append(
            (
                by_memory,
                f"{available_bytes / 2**30:.1f} GiB of memory available "
                f"for {worker_bytes / 2**30:g} GiB per worker",
            )
        )
    n = min([requested] + [limit for limit, _ in limits])
    if n >= requested:
        return requested, None
    return n, ", ".join(why for limit, why in limits if limit == n)


def check_scheduler_reachable(address: str, *, timeout: float = SCHEDULER_PROBE_TIMEOUT) -> None:
    """Refuse a ``tcp://HOST:PORT`` scheduler address where no dask scheduler answers.

    A plain TCP connection, closed again at once (no dask client): nothing
    listening, an unknown host or no answer fail within ``timeout`` seconds
    rather than after ``distributed``'s 30 s connect timeout. A dask server sends
    its handshake as soon as it accepts a connection (``distributed.comm``: an
    8-byte frame length, then the frames), so a service that accepts but sends
    nothing, closes, or sends something else (a web server, the scheduler's
    dashboard port) is refused too: a dask client would wait on it forever or
    fail on its bytes. Addresses of other protocols (``tls://``, ``inproc://``,
    ...) are not probed.

    Parameters
    ----------
    address : str
        ``tcp://HOST:PORT`` (``tcp://HOST`` means port 8786, distributed's default).
    timeout : float, default SCHEDULER_PROBE_TIMEOUT
        Seconds to wait for the connection, and again for the handshake.

    Raises
    ------
    ConfigError
        When the address has no host or a port that is not a number.
    MLOError
        ``cannot reach the dask scheduler at ADDRESS (why)``: connection refused,
        no answer, unknown host, unreachable network; or ``no dask scheduler
        answers at ADDRESS (why)``: something else listens there.
    """
    parts = urlsplit(address)
    if parts.scheme != "tcp":
        return
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host = port = None
    if not host or (port is None and parts.netloc.endswith(":")):
        msg = f"a scheduler address is 'tcp://HOST:PORT', got {address!r}"
        raise ConfigError(msg)
    port = DEFAULT_SCHEDULER_PORT if port is None else port
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            not_dask = _dask_handshake_problem(sock, timeout)
    except ConnectionRefusedError:
        why = "connection refused"
    except TimeoutError:
        why = f"no answer within {timeout:g} s"
    except socket.gaierror:
        why = f"unknown host {host!r}"
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
    else:
        if not_dask is None:
            return
        msg = f"no dask scheduler answers at {address} ({not_dask})"
        raise MLOError(msg)
    msg = f"cannot reach the dask scheduler at {address} ({why})"
    raise MLOError(msg)


def _dask_handshake_problem(sock: socket.socket, timeout: float) -> str | None:
    """Why what answers on ``sock`` is not a dask server, or None when it looks like one."""
    sock.settimeout(timeout)
    head = b""
    try:
        while len(head) < 8:
            chunk = sock.recv(8 - len(head))
            if not chunk:
                return "it accepted the connection and closed it"
            head += chunk
    except TimeoutError:
        return f"it accepted the connection but sent no dask handshake within {timeout:g} s"
    (n_bytes,) = struct.unpack("Q", head)  # distributed.comm.tcp: native-order uint64
    if not 0 < n_bytes < 1 << 24:  # a handshake is a few hundred bytes
        return (
            "it accepted the connection but does not speak dask's protocol; "
            f"a scheduler's default port is {DEFAULT_SCHEDULER_PORT}"
        )
    return None


def check_execution_options(args: argparse.Namespace, out: Path) -> PipelineConfig:
    """Check the execution options before any work; return the PipelineConfig.

    The configuration, ``--workers`` (>= 1), ``--scheduler`` (a known name, or an
    address that answers: :func:`check_scheduler_reachable`), then the output
    folder and, when caching is on, the cache folder (each created if absent and
    proven writable: :func:`pipeline.outdir.check_out_dir`).

    Raises
    ------
    MLOError
        On the first problem found (:class:`~mlo.errors.ConfigError` for a bad option).
    """
    from pipeline.graph import check_scheduler

    config = config_from_args(args)
    workers, scheduler = args.workers, args.scheduler
    if workers is not None and workers < 1:
        msg = f"--workers must be >= 1, got {workers}"
        raise ConfigError(msg)
    try:
        check_scheduler(workers, scheduler)
    except ValueError as exc:  # an unknown scheduler name
        raise ConfigError(str(exc)) from None
    if isinstance(scheduler, str) and "://" in scheduler:
        check_scheduler_reachable(scheduler)
    check_out_dir(out)
    if config.cache.enabled:
        cache_dir = out / ".cache" if args.cache_dir is None else args.cache_dir
        check_out_dir(cache_dir, what="cache folder")
    return config


def _drop_mlo_warnings(fallback):
    """A :func:`warnings.showwarning` that drops MLOWarnings and passes the rest on."""

    def show(message, category, filename, lineno, file=None, line=None):
        if not issubclass(category, MLOWarning):
            fallback(message, category, filename, lineno, file, line)

    return show


def _preloads() -> list[str]:
    """The worker preloads already configured (a string or a list in dask's config)."""
    import dask

    worker = dask.config.config.get("distributed", {}).get("worker", {})
    value = worker.get("preload", []) if isinstance(worker, dict) else []
    value = value or []
    return [value] if isinstance(value, str) else [p for p in value if p != __name__]


def dask_setup(worker: object) -> None:
    """Worker preload of ``mlo run``'s local cluster: the legs' MLOWarnings are not printed.

    A leg's warnings are recorded in its result and printed by the run's summary;
    printed by the worker process as well, each would reach the terminal twice.
    Only :func:`warnings.showwarning` of the worker process is replaced (filters
    are untouched); other warnings are shown as before.
    """
    warnings.showwarning = _drop_mlo_warnings(warnings.showwarning)


def _read_targets(path: Path):
    """``targets.csv`` as written by the run (ids unescaped), or None when absent or unreadable."""
    import pandas as pd

    from pipeline.report import csv_restore

    try:
        return csv_restore(pd.read_csv(path, dtype={"target_id": str}))
    except pd.errors.EmptyDataError:
        return pd.DataFrame(columns=["target_id", "lat", "lon", "decision"])
    except (OSError, ValueError):
        return None


def load_review(out: Path, review: Path | None = None):
    """The review to carry over into ``out``, read and checked before the run; or None.

    ``review`` (``--review FILE``), else ``out/review.csv`` when it exists. Accepted
    rows are pinned to the decision they accepted (:func:`pipeline.review.pin_accepted`)
    from the ``targets.csv`` next to the review file, the targets it was made on.

    Raises
    ------
    pipeline.review.ReviewError
        An unreadable or invalid review file (the row named).
    """
    from pipeline.review import REVIEW_FILE, pin_accepted, read_review

    path = out / REVIEW_FILE if review is None else review
    if review is None and not path.is_file():
        return None
    table = read_review(path)
    reviewed = _read_targets(path.parent / "targets.csv")
    return table if reviewed is None else pin_accepted(table, reviewed)


def carry_over_review(review, out: Path, *, gate_m: float | None = None) -> str:
    """Carry ``review`` over to ``out/targets.csv``, write ``out/review.csv``; the summary line.

    Matching: :func:`pipeline.review.carry_over` within ``gate_m`` metres (default
    :data:`pipeline.review.GATE_M`). Without a ``targets.csv`` nothing is written.
    """
    from pipeline.review import GATE_M, REVIEW_FILE, carry_over, write_review

    targets = _read_targets(out / "targets.csv")
    if targets is None:
        return "review: not carried over (no readable targets.csv)"
    carried = carry_over(review, targets, gate_m=GATE_M if gate_m is None else gate_m)
    write_review(carried, out / REVIEW_FILE)
    n_matched = int((carried["status"] == "matched").sum())
    return (
        f"review: {n_matched} labels carried over, {len(carried) - n_matched} unmatched "
        f"(gate {GATE_M if gate_m is None else gate_m:g} m) -> {out / REVIEW_FILE}"
    )


def default_scheduler(n_legs: int) -> tuple[int | None, str | None, str]:
    """Workers and scheduler of a run given neither ``--workers`` nor ``--scheduler``.

    One leg runs on dask's local threads: a cluster's start-up (a scheduler and worker
    processes, each importing the stack: several seconds) costs more than one leg's
    work on a small survey, and one worker would run the leg's tasks one after another
    anyway, while the threads let the leg's own dask arrays use every core. More legs
    run on a local cluster of one single-threaded worker process per leg, at most one
    per CPU core (each worker holds one leg: the memory bound of the pipeline).

    Returns
    -------
    workers : int or None
    scheduler : str or None
    why : str
        Said after the scheduler on the start line.
    """
    if n_legs <= 1:
        return None, "threads", " (one leg: no cluster to start; --workers N for one)"
    return max(1, min(cpu_cores(), n_legs)), None, ""


def execute(
    args: argparse.Namespace, paths: list[Path], out: Path, *, review: Path | None = None
) -> RunSummary:
    """Run the survey as the options say; print and return the RunSummary.

    The inputs and options are checked first (:func:`check_execution_options`),
    and the review to carry over (``review``, else ``out/review.csv``: :func:`load_review`),
    then ``out`` is locked (:class:`pipeline.outdir.RunLock`) for the whole run,
    the carry-over (:func:`carry_over_review`) included.
    """
    from pipeline.graph import expand_inputs, run_survey

    legs = expand_inputs(paths)
    config = check_execution_options(args, out)
    previous_review = load_review(out, review)
    workers, scheduler = args.workers, args.scheduler
    chosen = ""
    if workers is None and scheduler is None:
        workers, scheduler, chosen = default_scheduler(len(legs))
    elif workers is not None:
        capped, reason = cap_workers(workers, len(legs))
        if reason is not None:
            print(
                f"mlo {args.command}: warning: --workers {workers} lowered to {capped} ({reason})",
                file=sys.stderr,
                flush=True,
            )
        workers = capped
    with RunLock(out):
        how = f"{workers} local worker(s)" if scheduler is None else f"scheduler {scheduler}"
        print(f"mlo: {len(legs)} leg(s) -> {out} on {how}{chosen}", flush=True)
        import dask
        import distributed  # noqa: F401  (its config defaults, before the set below)

        preload = {"distributed.worker.preload": [*_preloads(), __name__]}
        with warnings.catch_warnings(), dask.config.set(preload):
            # the legs' warnings are in the summary, printed below
            warnings.filterwarnings("ignore", category=MLOWarning)
            summary = run_survey(
                legs,
                out,
                config,
                workers=workers,
                scheduler=scheduler,
                cache_dir=args.cache_dir,
                progress=not args.no_progress and sys.stdout.isatty(),
            )
        review_line = None
        if previous_review is not None:
            review_line = carry_over_review(previous_review, out)
    print(summary.format())
    if review_line is not None:
        print(review_line)
    print(f"outputs in {out}: {outputs_line(summary.outputs)}")
    return summary


def outputs_line(outputs: Iterable[str]) -> str:
    """The run's output files, a folder of many files (``snippets/``) as its count."""
    files, folders = [], Counter()
    for name in sorted(outputs):
        folder, _, rest = name.partition("/")
        if rest and folder in _COUNTED_FOLDERS:
            folders[folder] += 1
        else:
            files.append(name)
    counted = [f"{folder}/ ({n} files)" for folder, n in sorted(folders.items())]
    return ", ".join([*files, *counted, "summary.json"])


#: Output folders listed by their number of files (one picture per view).
_COUNTED_FOLDERS = frozenset({"snippets"})


def run(args: argparse.Namespace) -> int:
    """Run the pipeline; 0 if every leg completed, 1 if some failed."""
    if args.print_config:
        print(config_from_args(args).to_toml(), end="")
        return 0
    summary = execute(args, list(args.inputs), args.out, review=args.review)
    return 0 if summary.n_failed == 0 else 1
