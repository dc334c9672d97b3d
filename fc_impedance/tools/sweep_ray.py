"""The sweep's cases as Ray tasks: on a Ray started here (loopback only) or on an existing cluster.

Local (no address): ``ray.init(num_cpus=N, include_dashboard=False, _node_ip_address='127.0.0.1')``. Ray on Linux
replaces a loopback node address with the machine's outward one (services.resolve_ip_for_localhost) unless it runs
as a single-machine instance, which RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 selects (ray_constants.ENABLE_RAY_CLUSTER);
with it, every Ray process binds and connects on 127.0.0.1, which the session checks before any task runs. Usage
statistics stay off (RAY_USAGE_STATS_ENABLED=0); the workers run at the driver's priority (RAY_worker_niceness=0:
Ray's default of 15 starves them behind any other load); the token Ray's authentication needs lives in this
process's environment only (RAY_AUTH_TOKEN, passed on to the Ray processes it starts; nothing written to ~/.ray).

A worker process that dies (killed, out of memory) has its task run again by Ray, up to TASK_RETRIES times;
results are taken as they finish (ray.wait), not in submission order.
"""

import logging
import math
import os
import secrets
import signal
import sys
import threading
import time
from pathlib import Path

from fc_impedance.core.errors import ConfigurationError

LOOPBACK = '127.0.0.1'
#: Ray's default for tasks (worker deaths only; a case's own failure is a row, never an exception to retry).
TASK_RETRIES = 3
#: Tasks kept in flight per CPU of the cluster: enough to hide the round trip, few enough to stop quickly.
IN_FLIGHT_PER_CPU = 2
#: Niceness of the local Ray's workers (Ray's own default is 15).
WORKER_NICENESS = 0


class RayUnavailableError(ConfigurationError):
    """Ray cannot be started here, or the cluster named cannot be joined."""


#: The local cluster's token, one per process: Ray's token loader keeps the first one it reads.
_PROCESS_TOKEN = secrets.token_hex(32)


def _single_machine_environment() -> dict:
    """Environment for a Ray that stays on this machine's loopback; returns the previous values to restore."""
    wanted = {'RAY_USAGE_STATS_ENABLED': '0', 'RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER': '0',
              # Ray runs its workers at nice 15, below everything else on the machine; a sweep's cases compete
              # like the serial loop's (and fc-reproduce's workers) unless the environment says otherwise.
              'RAY_worker_niceness': os.environ.get('RAY_worker_niceness', str(WORKER_NICENESS))}
    if 'RAY_AUTH_MODE' not in os.environ and 'RAY_AUTH_TOKEN' not in os.environ:
        # Ray then turns token mode on itself (and refreshes its own configuration, also when imported earlier)
        wanted['RAY_AUTH_TOKEN'] = _PROCESS_TOKEN
    previous = {name: os.environ.get(name) for name in (*wanted, 'RAY_AUTH_MODE')}
    os.environ.update(wanted)
    constants = sys.modules.get('ray._private.ray_constants')
    if constants is not None:  # Ray imported before the variable was set: the constant was read at import
        previous['_constant'] = constants.ENABLE_RAY_CLUSTER
        constants.ENABLE_RAY_CLUSTER = False
    return previous


def _restore_environment(previous: dict) -> None:
    constant = previous.pop('_constant', None)
    if constant is not None:
        sys.modules['ray._private.ray_constants'].ENABLE_RAY_CLUSTER = constant
    for name, value in previous.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value


class RaySession:
    """A Ray connection for one sweep: ``with RaySession(address, workers, temp_dir) as ray_session: ...``.

    address None starts Ray here with ``workers`` CPUs (default: every core) and shuts it down at the end; 'auto',
    'HOST:PORT' or 'ray://HOST:10001' join a running cluster (``workers`` then caps the tasks in flight)."""

    def __init__(self, address: str | None = None, workers: int | None = None, temp_dir: Path | None = None):
        if workers is not None and workers < 1:
            raise RayUnavailableError(f'--workers must be >= 1, got {workers}')
        self.address, self.workers, self.temp_dir = address, workers, temp_dir
        self._previous = None
        self._sigterm = None
        self.startup_s = math.nan

    def __enter__(self):
        start = time.perf_counter()
        # ray.init replaces the process's SIGTERM handler (sys.exit); the caller's comes back with the session.
        self._sigterm = signal.getsignal(signal.SIGTERM) if threading.current_thread() is threading.main_thread() \
            else None
        if self.address is None:
            self._previous = _single_machine_environment()
        else:
            os.environ.setdefault('RAY_USAGE_STATS_ENABLED', '0')
        try:
            import ray
        except ImportError:
            self._restore()
            raise RayUnavailableError('Ray is not installed: pip install -r requirements.txt (or use --serial)') \
                from None
        if ray.is_initialized():
            self._restore()
            raise RayUnavailableError('Ray is already initialised in this process: one sweep session at a time')
        # Ray says, as a warning, that it turned token authentication on: that is the intended set-up here.
        logging.getLogger('ray._private.authentication.authentication_token_setup').setLevel(logging.ERROR)
        try:
            if self.address is None:
                context = ray.init(num_cpus=self.workers or len(os.sched_getaffinity(0)), include_dashboard=False,
                                   _node_ip_address=LOOPBACK,
                                   _temp_dir=None if self.temp_dir is None else str(self.temp_dir),
                                   log_to_driver=False, logging_level='warning')
                node, gcs = context.address_info['node_ip_address'], context.address_info['gcs_address']
                if node != LOOPBACK or not gcs.startswith(f'{LOOPBACK}:'):
                    raise RayUnavailableError(f'Ray started on {node} (GCS {gcs}), not on {LOOPBACK}: refusing to '
                                              'run off the loopback interface')
            else:
                ray.init(address=self.address, log_to_driver=False, logging_level='warning')
        except RayUnavailableError:
            ray.shutdown()
            self._restore()
            raise
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as error:
            ray.shutdown()
            self._restore()
            where = 'start Ray on this machine' if self.address is None else f'join the Ray cluster at {self.address}'
            raise RayUnavailableError(f'cannot {where}: {str(error).splitlines()[0] if str(error) else error!r}') \
                from None
        self.startup_s = time.perf_counter() - start
        return self

    def _restore(self):
        if self._sigterm is not None:
            signal.signal(signal.SIGTERM, self._sigterm)
            self._sigterm = None
        if self._previous is not None:
            _restore_environment(self._previous)
            self._previous = None

    def __exit__(self, *exc):
        import ray
        ray.shutdown()
        self._restore()
        return False

    def capacity(self) -> int:
        """Tasks in flight: ``workers`` if given, else the cluster's CPUs."""
        import ray
        cpus = int(ray.cluster_resources().get('CPU', 1))
        return max(1, min(cpus, self.workers) if self.workers else cpus)

    def run(self, payloads, columns, on_row, in_flight: int | None = None) -> None:
        """Run every payload as a task; ``on_row(row)`` as each one finishes (completion order).

        A task whose worker died more than TASK_RETRIES times gives an ``error`` row. Ctrl-C (KeyboardInterrupt)
        returns at once; the tasks in flight are left to end with the session (its shutdown, or the driver's exit
        on a cluster): ray.cancel(force=True) racing a task that completes aborts the driver in Ray 2.60
        (task_manager.cc: "Tried to complete task that was not pending")."""
        import ray

        from fc_impedance.tools.sweep_case import empty_row

        task = ray.remote(num_cpus=1, max_retries=TASK_RETRIES, retry_exceptions=False)(_run_case_task)
        columns_ref = ray.put(list(columns))
        if in_flight is None:  # on a cluster, --workers is the most cases at once; else a queue per CPU
            in_flight = self.workers if self.address and self.workers else IN_FLIGHT_PER_CPU * self.capacity()
        limit = in_flight
        queue = list(payloads)[::-1]
        pending = {}
        while queue or pending:
            while queue and len(pending) < limit:
                payload = queue.pop()
                ref = task.options(name=f"fc-sweep case {payload['index']}").remote(payload, columns_ref)
                pending[ref] = payload
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            if ready:
                ready, _ = ray.wait(list(pending), num_returns=len(pending), timeout=0)
            for ref in ready:
                payload = pending.pop(ref)
                try:
                    row = ray.get(ref)
                except ray.exceptions.RayError as error:
                    row = empty_row(payload, columns)
                    row.update(status='error', message=f'{type(error).__name__}: '
                                                       f'{str(error).splitlines()[0] if str(error) else ""}')
                on_row(row)


def _run_case_task(payload, columns):
    """Body of the Ray task (a module-level function: workers import it by name)."""
    from fc_impedance.tools.sweep_case import run_case
    return run_case(payload, columns)
