"""The Ray engine of `wmrtrack sweep`: each cell one Ray task, on a local instance or a cluster.

Every call into Ray is in this module (its API moves between releases, as rerun's does: an
upgrade touches one file), and ``ray`` is imported only when the engine is chosen: it is an
optional extra, ``pip install 'wmrtrack[ray]'``.

Ray schedules and retries; nothing here does. A task whose worker process dies (the OOM
killer, a node lost) is re-run by Ray up to :data:`MAX_RETRIES` times (``max_retries``);
re-running a cell is safe because a cell is a deterministic function of its arguments. A
cell that raises is not retried: it would raise again. The cells' scenarios travel with the
tasks (put once into Ray's object store), so the workers of a cluster need wmrtrack, of the
same version as the driver, but not the spec's files.

References: Ray Core, "Task fault tolerance" (``max_retries``, ``retry_exceptions``) and
``ray.init`` / ``ray.wait`` in the Ray 2.61 API reference, docs.ray.io.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any
from urllib.parse import urlsplit

from wmrtrack.app.errors import UserError

INSTALL_HINT = "pip install 'wmrtrack[ray]'"
# [re-runs] of a task whose worker died; Ray's own default, written out because the
# sweep's promise ("a worker lost mid-sweep is retried") rests on it
MAX_RETRIES = 3
EXIT_UNREACHABLE = 4  # the exit code of hardware that is not reachable (app/errors.py)
# Ray starts its workers at niceness 15 (its `worker_niceness` config, read by the raylet
# from RAY_worker_niceness), so on a busy machine the cells get a few per cent of a core:
# a 32-cell sweep took 410 s beside two busy loops instead of 21 s, its workers at 4 % CPU.
# A local instance's workers run at the sweep's own priority, as the local engine's do (a
# user who wants them lower runs the sweep under `nice`, or sets the variable).
NICENESS_ENV = "RAY_worker_niceness"


def check_available() -> None:
    """UserError (exit 2) naming the extra when Ray is not installed."""
    try:
        # imported, not only looked up (importlib.util.find_spec): an install that is there
        # but does not load is as good as none; run_tasks imports it again to use it
        import ray  # noqa: F401
    except ImportError:
        raise UserError(f"--engine ray needs Ray, which is not installed: {INSTALL_HINT}") from None


def check_address(address: str) -> None:
    """UserError (exit 2) unless ``address`` is ``ray://HOST:PORT``, Ray Client's form.

    A bare ``HOST:PORT`` (a cluster's GCS, for a driver on a cluster node) is refused: when
    nothing answers there, ``ray.init`` waits minutes before giving up, where Ray Client
    gives up after its connection timeout (about 30 s).
    """
    try:
        parts = urlsplit(address)
        port = parts.port
    except ValueError:  # a port out of range or not a number
        port = None
        parts = None
    if (
        parts is None
        or parts.scheme != "ray"
        or not parts.hostname
        or port is None
        or parts.path not in ("", "/")
        or parts.query
        or parts.fragment
    ):
        shown = address if len(address) <= 60 else address[:59] + "…"
        raise UserError(f"--address must be ray://HOST:PORT, got {shown!r}")


@contextlib.contextmanager
def _sigterm_kept() -> Iterator[None]:
    """ray.init installs its own SIGTERM handler (sys.exit); the CLI's (unwind, exit 143,
    nothing half-written) is put back."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.getsignal(signal.SIGTERM)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextlib.contextmanager
def _worker_niceness_default(value: str) -> Iterator[None]:
    """RAY_worker_niceness for the raylet that ``ray.init`` starts, unless the user set it;
    the process's environment is as it was afterwards."""
    if NICENESS_ENV in os.environ:
        yield
        return
    os.environ[NICENESS_ENV] = value
    try:
        yield
    finally:
        os.environ.pop(NICENESS_ENV, None)


def _first_line(exc: BaseException, limit: int = 300) -> str:
    """Ray's message on one line: its first line, and its last where it runs on (a server's
    traceback after "Initialization failure from server:")."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if not lines:
        return type(exc).__name__
    text = lines[0] if len(lines) == 1 else f"{lines[0]} … {lines[-1]}"
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _connect(ray: Any, address: str | None, jobs: int) -> None:
    # warnings and Ray's INFO lines would break the one-line error and the progress line
    quiet = {"logging_level": logging.ERROR, "log_to_driver": False}
    with _sigterm_kept(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if address is None:
            # "local": a new instance even when RAY_ADDRESS or a `ray start` cluster exists,
            # so that --jobs is what it says. Its processes address one another on the
            # loopback, not on the machine's network address (Ray's servers still listen on
            # every interface, behind Ray's token authentication, on by default in 2.61)
            try:
                with _worker_niceness_default("0"):
                    ray.init(
                        address="local",
                        num_cpus=jobs,
                        include_dashboard=False,
                        _node_ip_address="127.0.0.1",
                        **quiet,
                    )
            except Exception as exc:
                # Ray gives its processes fixed deadlines to start (30 s for the raylet,
                # less for its agents), which a machine starved of CPU misses; Ray raises a
                # bare Exception then. What it started ends with this process
                with contextlib.suppress(Exception):
                    ray.shutdown()
                raise UserError(
                    f"the local Ray instance did not start: {_first_line(exc)} "
                    "(Ray's logs: /tmp/ray/session_latest/logs)",
                    exit_code=EXIT_UNREACHABLE,
                ) from None
            return
        try:
            ray.init(address=address, **quiet)
        except ConnectionError as exc:  # no answer in time; ray.exceptions.AuthenticationError
            raise UserError(
                f"--address {address}: cannot connect to the Ray cluster: {_first_line(exc)}",
                exit_code=EXIT_UNREACHABLE,
            ) from None


def run_tasks(
    fn: Callable[..., dict[str, Any]],
    tasks: Sequence[tuple[str, Any, str, int, dict[str, Any]]],
    *,
    jobs: int,
    address: str | None,
    progress: Callable[[int], None] | None,
    describe: Callable[[int], str],
) -> list[dict[str, Any]]:
    """``fn(*task)`` for every task as Ray tasks; the results in the order of ``tasks``.

    ``tasks`` are (name, scenario, camera, seed, cell); the scenario (the second item) goes
    into the object store once per name. Without ``address`` a local instance of ``jobs``
    CPUs is started, and shut down at the end like a connection to a cluster is closed.
    ``progress(done)`` is called as tasks finish, in any order. Raises UserError: exit 4
    when the cluster cannot be reached or a cell lost its worker more than
    :data:`MAX_RETRIES` times; a cell's own UserError as it raised it.
    """
    import ray
    import ray.exceptions

    _connect(ray, address, jobs)
    pending: list[Any] = []
    try:
        if progress is not None:
            cpus = ray.cluster_resources().get("CPU", 0)
            where = f"at {address}" if address else "local instance"
            print(f"sweep: {len(tasks)} cells on Ray ({where}, {cpus:g} CPUs)", flush=True)
        remote = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(fn)
        scenarios = {}
        for name, scenario, *_ in tasks:
            if name not in scenarios:
                scenarios[name] = ray.put(scenario)
        refs = [remote.remote(name, scenarios[name], *rest) for name, _, *rest in tasks]
        index = {ref: i for i, ref in enumerate(refs)}
        rows: list[dict[str, Any] | None] = [None] * len(refs)
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                i = index[ref]
                try:
                    rows[i] = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    if isinstance(exc.cause, UserError):
                        raise exc.cause from None
                    raise
                except ray.exceptions.RayError as exc:  # worker, node or object lost
                    raise UserError(
                        f"cell {describe(i)} failed on Ray ({type(exc).__name__}; a cell whose "
                        f"worker dies is re-run {MAX_RETRIES} times): {_first_line(exc)}",
                        exit_code=EXIT_UNREACHABLE,
                    ) from None
            if progress is not None:
                progress(len(refs) - len(pending))
        return [r for r in rows if r is not None]
    except ConnectionError as exc:  # a cluster that went away mid-sweep (Ray Client)
        where = f"the Ray cluster at {address}" if address else "the local Ray instance"
        raise UserError(
            f"lost {where} mid-sweep: {_first_line(exc)}", exit_code=EXIT_UNREACHABLE
        ) from None
    finally:
        # Once a Ray Client connection is lost, any ray.* call would start a connection of
        # its own (Ray's auto-init) to the last cluster `ray start` left on this machine,
        # and wait minutes there: only a live connection is cleaned up
        if ray.is_initialized():
            for ref in pending:  # a failed or interrupted sweep stops what it started
                with contextlib.suppress(Exception):
                    ray.cancel(ref)
            with _sigterm_kept(), contextlib.suppress(Exception):
                ray.shutdown()
