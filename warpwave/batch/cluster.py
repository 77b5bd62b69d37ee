"""The Dask cluster a batch runs on: a local one sized to this machine, or an existing one.

Local default: one single-threaded worker process per core (the SciPy reference is single-threaded,
so a process per core is the parallelism), all bound to 127.0.0.1 (the scheduler's HTTP
endpoints too, on a free port). For GPU work
(``device = "cuda"``): one worker per GPU, each started with ``CUDA_VISIBLE_DEVICES`` set to its own
GPU (plain Dask sets none; ``"cuda"`` in that worker is then its GPU) and a ``GPU`` resource, which the
retargeting tasks ask for so they only run there. An attached cluster (``--scheduler``) is used as it
is: for GPU work its workers must declare a ``GPU`` resource (``dask worker ... --resources GPU=1``, or
dask-cuda's ``LocalCUDACluster`` / dask-jobqueue with that option).
"""
from __future__ import annotations

import os

__all__ = ["local_cluster", "worker_spec", "available_cores", "cuda_device_count", "gpu_workers"]

GPU = "GPU"       # the Dask resource name a GPU worker declares and a GPU task asks for
# The scheduler's HTTP endpoints (health, the dashboard where bokeh is installed): this machine only,
# a free port (without it the scheduler listens on every interface at :8787).
LOCAL_HTTP = "127.0.0.1:0"


def available_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def cuda_device_count() -> int:
    """CUDA devices visible here (0 without a GPU or without Warp's CUDA support)."""
    try:
        import warp
        if hasattr(warp, "LOG_WARNING"):
            warp.config.log_level = warp.LOG_WARNING
        warp.config.quiet = True
        warp.init()
        return int(warp.get_cuda_device_count()) if warp.is_cuda_available() else 0
    except Exception:  # noqa: BLE001 - any failure to load CUDA means no GPU for us
        return 0


def worker_spec(cpu_workers: int, gpus: int = 0) -> dict:
    """SpecCluster worker specs: ``gpu-i`` pinned to GPU i with a GPU resource, then ``cpu-i``; each
    one Nanny-managed process with one thread, bound to 127.0.0.1."""
    from distributed import Nanny

    spec = {}
    for i in range(gpus):
        spec[f"gpu-{i}"] = {"cls": Nanny, "options": {
            "nthreads": 1, "host": "127.0.0.1", "resources": {GPU: 1},
            "env": {"CUDA_VISIBLE_DEVICES": str(i)}}}
    for i in range(cpu_workers):
        spec[f"cpu-{i}"] = {"cls": Nanny, "options": {"nthreads": 1, "host": "127.0.0.1"}}
    return spec


def local_cluster(n_workers: int | None = None, *, gpu: bool = False, processes: bool = True):
    """A cluster on this machine: ``n_workers`` (default: one per core) single-threaded workers, or
    with ``gpu`` one worker per GPU (at most ``n_workers``). ValueError if ``gpu`` and none exists."""
    from distributed import LocalCluster, Scheduler, SpecCluster

    if n_workers is not None and n_workers < 1:
        raise ValueError(f"workers must be at least 1, got {n_workers}")
    if not gpu:
        return LocalCluster(n_workers=n_workers or available_cores(), threads_per_worker=1, processes=processes,
                            host="127.0.0.1", dashboard_address=LOCAL_HTTP)
    gpus = cuda_device_count()
    if gpus == 0:
        raise ValueError("device = \"cuda\": no CUDA device is available here (use device = \"cpu\")")
    return SpecCluster(workers=worker_spec(0, min(gpus, n_workers or gpus)),
                       scheduler={"cls": Scheduler, "options": {"host": "127.0.0.1", "dashboard_address": LOCAL_HTTP}})


def gpu_workers(client) -> int:
    """Workers of the cluster behind ``client`` that declare a GPU resource."""
    info = client.scheduler_info(n_workers=-1) if "n_workers" in _params(client.scheduler_info) \
        else client.scheduler_info()
    return sum(1 for w in info.get("workers", {}).values() if w.get("resources", {}).get(GPU, 0) > 0)


def _params(fn) -> set:
    import inspect
    try:
        return set(inspect.signature(fn).parameters)
    except (TypeError, ValueError):  # pragma: no cover
        return set()
