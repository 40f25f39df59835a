"""``relvis batch``: many videos on Ray Data into one hive-partitioned dataset, nothing lost, nothing redone.

Example::

    from relvis_warp.batch import open_dataset, resolve_inputs, run_batch
    from relvis_warp.pipeline import PipelineConfig

    result = run_batch(resolve_inputs(["videos/"]), "out", PipelineConfig(out="out", plots=False), workers=2)
    table = open_dataset("out").to_table()

:mod:`.inputs` resolves INPUTS (files, globs, folders, manifests) to jobs, :mod:`.runner` runs them on Ray Data
(the ``scale`` extra), :mod:`.outputs` owns the output layout and ``videos.parquet``. Importing this package does
not import Ray.
"""

from .inputs import Job, batch_id, read_manifest, resolve_inputs
from .outputs import STATUSES, open_dataset, part_path, read_videos
from .runner import BatchResult, VideoWorker, process_video, run_batch

__all__ = ["STATUSES", "BatchResult", "Job", "VideoWorker", "batch_id", "open_dataset", "part_path",
           "process_video", "read_manifest", "read_videos", "resolve_inputs", "run_batch"]
