"""Running batches of sweep runs on Ray: a local Ray instance, or the cluster at an address.

Ray is an optional extra (`pip install 'shieldlang[ray]'`) and is imported only here. One Ray
task runs a whole batch of runs: Ray's cost per task (scheduling, a round trip to the object
store) is far above what one short tabular run takes. A task carries its runs' spec text, so the
machines of a cluster need shieldlang installed but none of the spec files.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any

from shieldlang.errors import DataError, ShieldlangError
from shieldlang.sweep.runs import RunJob, RunRecord, run_batch

INSTALL_HINT = "pip install 'shieldlang[ray]' (Ray is an optional extra), or run without --ray"


def require_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise DataError("--ray needs Ray, which is not installed", hint=INSTALL_HINT) from None
    return ray


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast on a cluster address nobody answers at (Ray itself retries for minutes);
    `auto` and `local` are Ray's own to resolve."""
    import socket
    from urllib.parse import urlsplit

    if address in ("auto", "local"):
        return
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or port is None:
        raise DataError(
            f"not a Ray address: {address!r}", hint="HOST:PORT (the head's GCS, port 6379), ray://HOST:10001, or auto", where="--ray"
        )
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as error:
        raise DataError(
            f"no Ray cluster answers at {address}: {error.strerror or error}",
            hint="start it with `ray start --head` (then --ray auto on that machine), or check the host and port",
            where="--ray",
        ) from None


class RaySession:
    """Connects to (or starts) Ray on entry; shuts down on exit what it started itself. A Ray
    already initialised in this process (a test, a notebook) is used as it is and left running."""

    def __init__(self, address: str | None, num_cpus: int | None) -> None:
        self.address = address or None
        self.num_cpus = num_cpus
        self.ray = require_ray()
        self._started = False

    def __enter__(self) -> RaySession:
        ray = self.ray
        if not ray.is_initialized():
            options: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING, "log_to_driver": False}
            if self.address is None and self.num_cpus is not None:
                options["num_cpus"] = self.num_cpus
            if self.address is not None:
                _check_reachable(self.address)
            try:
                ray.init(address=self.address, **options)
            except ConnectionError as error:
                raise DataError(
                    f"cannot reach the Ray cluster: {error}",
                    hint="start it with `ray start --head`, or check the address (ray://HOST:10001, or auto)",
                    where=self.address,
                ) from None
            self._started = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._started:
            self.ray.shutdown()

    def cpus(self) -> int:
        """The CPUs of the cluster (of this machine for a local Ray)."""
        return max(1, int(self.ray.cluster_resources().get("CPU", 1)))

    def run(self, batches: list[list[RunJob]], curves: bool) -> Iterator[list[RunRecord]]:
        """Each batch's records as its task finishes; the rest cancelled if the caller stops."""
        ray = self.ray
        remote = ray.remote(num_cpus=1, max_retries=2)(run_batch)
        pending = [remote.remote(batch, curves) for batch in batches]
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                try:
                    yield ray.get(ready[0])
                except ray.exceptions.RayTaskError as error:
                    cause = getattr(error, "cause", None)
                    if isinstance(cause, ShieldlangError):
                        raise cause from None
                    raise
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
