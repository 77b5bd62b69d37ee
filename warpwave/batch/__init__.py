"""Farm-scale batches: many shots onto many characters on Dask, resumable, one bad file never stops the rest.

``warpwave batch MANIFEST`` / :func:`run` retargets every shot (an animation of the source face) onto
every target face named in a manifest, on a Dask cluster (the ``batch`` extra: ``dask[distributed]``).

Manifest (TOML; JSON with the same keys is accepted for a ``.json`` name). Paths are relative to the
manifest's folder::

    [source]
    neutral = "actor_neutral.obj"     # the face the shots animate (any mesh format warpwave reads)
    # landmarks = "actor_landmarks.json"   # {name: vertex index}; built in for the ICT face
    # levels = 3                      # subdivision levels of the source remesh (default 3)
    # base_faces = 180                # approximate base-mesh faces (default: the remesher's)
    # allow_bad_remesh = false        # go on when the remesh fails its quality check

    [[targets]]
    name = "hero"                     # used in the output names: letters, digits, - and _ are safest
    neutral = "hero_neutral.obj"      # the source's topology, or another one with landmarks
    # landmarks = "hero_landmarks.json"   # needed for another topology: {name: vertex index}
    # scale = "length"                # "length" | "area" | a positive number
    # details = "global"              # "global" | "local"
    # frames = "region"               # "region" | "principal" | "edge"
    # residual = true                 # carry the residual level (docs/design.md §10)
    # levels = 3                      # a remesh of the source at these levels for this target

    [[shots]]
    files = "shots/*.pc2"             # a glob or a list of paths/globs; the shot name is the file stem
    # targets = ["hero"]              # only onto these targets (default: all)

    [output]
    pattern = "out/{target}/{shot}.pc2"   # {shot} and {target}; the extension picks the format:
                                          # .pc2 .mdd .npy .npz .usd .glb (one file per shot)
    # report = "out/batch-report.json"    # default: batch-report.json in the outputs' common folder

    [options]
    # backend = "auto"                # "auto" (scipy on cpu, warp on cuda) | "scipy" | "warp"
    # device = "cpu"                  # "cpu" | "cuda" (GPU tasks run only on workers with a GPU resource)
    # chunk_frames = 1000             # a longer shot is split into tasks of about this many frames
    # io_frames = 128                 # frames read / retargeted / written at a time inside a task
    # retries = 2                     # Dask retries of a task that raised (a bad input is not retried)
    # cache = ".warpwave-cache"       # remeshes and plans kept on disk for later batches; false: none
    # scale, details, frames, residual: defaults for every target

How it runs. The remesh of the source (once per levels / base size) and the retargeting plan of each
(source, target) pair are one Dask task each; every shot task takes the plan's future, so Dask sends
each plan to a worker once and keeps it there (never recomputed per shot); worker processes also keep
the last few plans by content key for later batches on the same cluster, and the folder ``cache``
(default ``.warpwave-cache`` beside the manifest) keeps them on disk for the next ``warpwave batch``
(a fresh local cluster each time): a rerun after one shot changed does not remesh again. A shot of at most
``chunk_frames`` frames is one task that writes its output directly; a longer one is split into
frame ranges on several workers, each written to its own part file (``.<output>.parts/``, npy in
the pipeline's precision), and one writer task streams the parts in order into the output. Part files
rather than one preallocated file shared by the workers: each part is written atomically by one
process, so a retried or rescheduled range simply rewrites its own part, nothing depends on several
hosts writing into one file over a network file system, and the final output can be any format
(PC2, MDD, npz and USD cannot be written at an offset). The extra I/O is one write and read of the
frames on local or shared disk, small against the retargeting. Every output is written atomically
(temporary file + rename): a failed, killed or cancelled job leaves no file under an output name.

Resuming. Beside each output ``O`` a side file ``O.warpwave.json`` records what produced it (see
:mod:`warpwave.batch.records`); a rerun skips a job whose output is complete and whose inputs, options
and warpwave version are unchanged, and redoes the rest; ``force=True`` (``--force``) redoes every
job. An existing output without a side file is not replaced without ``--force``.

Failures. A shot that cannot be read, has the wrong vertex count, no frames, or a NaN/inf frame fails
its own jobs (state ``failed``, a one-line reason naming the file and frame); everything else goes on.
A task that raises otherwise is retried by Dask (``retries``); a killed worker's tasks are rescheduled.

Report (JSON, also the :class:`BatchReport` returned): ``summary`` (done, skipped, failed,
cancelled), ``plans`` (seconds per target plan) and ``jobs``: for every (shot, target) its ``state``,
``reason``, ``frames``, ``chunks`` and ``seconds`` of worker time split into read, retarget, write.
"""
from .cluster import local_cluster, worker_spec
from .manifest import Manifest, ManifestError, load_manifest, parse_manifest
from .runner import DEFAULT_REPORT, BatchReport, JobRecord, run

__all__ = ["run", "load_manifest", "parse_manifest", "Manifest", "ManifestError", "BatchReport", "JobRecord",
           "local_cluster", "worker_spec", "DEFAULT_REPORT"]
