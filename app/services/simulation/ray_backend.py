"""Trials as Ray tasks (``jpal simulate --backend ray``, ``jpal sweep --backend ray``).

Ray is an optional extra (``pip install '.[ray]'``) imported only here, and only when this backend
is used. Trials go in batches of consecutive indices, one task per batch, so that the task
overhead stays small next to trials of about a second; each task runs with one torch thread, as
the local workers do. Trial i depends only on (seed, i), so the per-trial results are the local
backend's whichever node runs them.
"""

from __future__ import annotations

import logging
import math
import re
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from app.errors import Unavailable

# torch loads only where trials run, so that a bad flag is answered at once
if TYPE_CHECKING:
    from app.core.trial import TrialResult
    from app.services.simulation.batches import OnTrialDone, SimulationPlan

INSTALL_HINT = "the ray backend needs Ray: pip install 'jpal-ha-lab[ray]' (in a checkout: pip install '.[ray]')"
TASKS_PER_CPU = 4  # enough batches to even out slow and fast trials, few enough to keep overhead small
CONNECT_TIMEOUT = 5.0  # seconds for the reachability check of HOST:PORT
_HOST_PORT = re.compile(r"^(?:ray://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


class RayUnavailable(Unavailable):
    """Ray is not installed; the message says how to install it."""


class RayClusterError(ConnectionError):
    """The cluster cannot be reached or failed under the run; the message is one line."""


def check_address(address: str) -> str:
    """``address`` if Ray can take it: auto, local, HOST:PORT or ray://HOST:PORT (no Ray needed)."""
    if address in ("auto", "local"):
        return address
    match = _HOST_PORT.match(address)
    if match is None or not 1 <= int(match.group(2)) <= 65535:
        raise ValueError(f"must be auto, local, HOST:PORT or ray://HOST:PORT, got {address!r}")
    return address


def import_ray() -> ModuleType:
    """The ``ray`` module, or ``RayUnavailable`` with the install hint."""
    try:
        import ray
    except ImportError:
        raise RayUnavailable(INSTALL_HINT) from None
    return ray


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split()) or type(error).__name__


def _bootstrap_address(ray: ModuleType, address: str | None) -> str | None:
    """HOST:PORT where ``ray.init(address)`` will connect, or None for a new local Ray."""
    if address is not None and address.startswith("ray://"):
        return address.removeprefix("ray://")
    # auto and None go through RAY_ADDRESS and the file the last `ray start` here wrote; resolve
    # them as ray.init does (a private helper: with a Ray without it, only HOST:PORT is checked)
    resolve = getattr(getattr(ray, "_private", None), "services", None)
    resolve = getattr(resolve, "canonicalize_bootstrap_address", None)
    if resolve is None:
        return None if address in (None, "auto", "local") else address
    target: str | None = resolve(address)
    return target


def _check_reachable(target: str, address: str | None) -> None:
    # ray.init retries an address where no Ray listens for about 14 minutes; a plain TCP connect
    # tells a wrong host or port, or a cluster that has gone, at once.
    match = _HOST_PORT.match(target)
    if match is None:
        return
    host, port = match.group(1).strip("[]"), int(match.group(2))
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT):
            pass
    except OSError as error:
        origin = "" if address == target else f" (from {address or 'RAY_ADDRESS or the last ray start here'})"
        raise RayClusterError(f"cannot reach Ray at {target}{origin}: {error.strerror or _one_line(error)}") from None


def runtime_env() -> dict[str, Any]:
    """Ship this process's ``app`` package to the workers, so that every node runs the same code
    as the driver (the nodes still need the dependencies: torch, numpy, gymnasium...)."""
    import app

    return {"py_modules": [str(Path(app.__file__).parent)]}


@contextmanager
def ray_connection(address: str | None) -> Iterator[int]:
    """Connected to Ray for the block; yields the cluster's CPU count. ``address``: auto (a running
    cluster), HOST:PORT, ray://HOST:PORT, local (a new Ray on this machine) or None (``RAY_ADDRESS``,
    else the cluster of the last ``ray start`` here, else a new Ray). An existing connection of
    this process is used as it is and left open."""
    ray = import_ray()
    started = not ray.is_initialized()
    if started:
        _init(ray, address)
    try:
        yield cluster_cpus(ray)
    finally:
        if started:
            ray.shutdown()


def _init(ray: ModuleType, address: str | None) -> None:
    try:
        target = _bootstrap_address(ray, None if address is None else check_address(address))
    except Exception as error:  # e.g. ConnectionError: auto, and no cluster found
        raise RayClusterError(f"cannot connect to Ray at {address}: {_one_line(error)}") from None
    if target is not None:
        _check_reachable(target, address)
    try:
        ray.init(
            address=address,
            include_dashboard=False,
            logging_level=logging.WARNING,
            log_to_driver=False,  # stdout may carry the JSON report; the tasks print nothing useful
            runtime_env=runtime_env(),
        )
    except Exception as error:  # Ray raises ConnectionError, ValueError, RuntimeError... for what it cannot use
        what = f"connect to Ray at {address}" if address else "start Ray on this machine"
        raise RayClusterError(f"cannot {what}: {_one_line(error)}") from None


def cluster_cpus(ray: ModuleType) -> int:
    """The cluster's CPUs now (at least 1: an autoscaling cluster may start with none)."""
    return max(1, int(ray.cluster_resources().get("CPU", 0)))


def default_batch_size(trials: int, cpus: int) -> int:
    """ceil(trials / (TASKS_PER_CPU x cpus)): about four tasks per CPU."""
    return max(1, math.ceil(trials / (TASKS_PER_CPU * cpus)))


def batches(trials: int, batch_size: int) -> list[range]:
    """Consecutive trial indices, ``batch_size`` at a time (the last batch may be shorter)."""
    if batch_size < 1:
        raise ValueError("batch size must be at least 1")
    return [range(start, min(start + batch_size, trials)) for start in range(0, trials, batch_size)]


def run_batch(plan: SimulationPlan, start: int, stop: int) -> list[TrialResult]:
    """Trials ``start`` to ``stop - 1`` of ``plan`` (the body of one Ray task)."""
    import torch

    from app.services.simulation.batches import run_one

    torch.set_num_threads(1)  # as the local workers: tiny networks, one CPU per task
    return [run_one(plan, index) for index in range(start, stop)]


@cache
def _batch_task(ray: ModuleType) -> Any:
    return ray.remote(num_cpus=1)(run_batch)


@dataclass(frozen=True)
class RayBackend:
    """Trials as Ray tasks on the cluster this process is connected to (``ray_connection``).
    ``batch_size`` None: ``default_batch_size`` for the cluster's CPUs."""

    batch_size: int | None = None

    def run(self, plan: SimulationPlan, on_trial_done: OnTrialDone | None = None) -> list[TrialResult]:
        """All trials of ``plan``, ordered by index; ``on_trial_done`` is called for each trial of a
        batch as the batch finishes."""
        ray = import_ray()
        size = self.batch_size or default_batch_size(plan.trials, cluster_cpus(ray))
        plan_ref = ray.put(plan)  # sent once, not with every task
        task = _batch_task(ray)
        pending = [task.remote(plan_ref, batch.start, batch.stop) for batch in batches(plan.trials, size)]
        results: list[TrialResult] = []
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for result in _get(ray, done[0]):
                results.append(result)
                if on_trial_done:
                    on_trial_done(result)
        return sorted(results, key=lambda r: r.index)


def _get(ray: ModuleType, ref: Any) -> list[TrialResult]:
    try:
        return list(ray.get(ref))
    except ray.exceptions.RayTaskError:
        raise  # an error in the trial code itself, with the remote traceback
    except ray.exceptions.RayError as error:  # a worker or node died, an object was lost...
        raise RayClusterError(f"the Ray cluster failed during the run: {_one_line(error)}") from None
