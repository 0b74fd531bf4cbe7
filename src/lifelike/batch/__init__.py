"""Batch: many photos -> one output folder each, on all cores or on a Dask / Ray cluster.

The thesis's first application is 3D face data in bulk (section 1.2.5). One pure per-photo job,
:func:`process_photo` (path + options -> the same output folder as ``lifelike reconstruct`` + a
small :class:`PhotoSummary`), runs through joblib: the local process pool (loky) by default, or
the ``dask`` (``distributed``) and ``ray`` joblib back-ends, which connect to a cluster by address
or start a local one. No scheduler of our own.

Never losing or duplicating work rests on three things:

* each photo's folder is staged in a hidden sibling and renamed into place when complete
  (:func:`lifelike.outputs.write_outputs`), so ``OUTDIR/<name>/`` is whole or absent;
* ``OUTDIR/manifest.jsonl`` gets one line per finished photo, written only by the driver as one
  ``O_APPEND`` write followed by ``fsync``; a line torn by a kill is skipped by the reader and
  closed with a newline before the next run appends;
* ``resume`` skips a photo only if its last manifest line is ``ok``, its input's sha256 is
  unchanged and its folder is complete; stale staging folders are removed first. A lock on the
  manifest keeps two batches out of one OUTDIR.
"""

from __future__ import annotations

from lifelike.batch.backends import BACKENDS
from lifelike.batch.inputs import IMAGE_SUFFIXES, LIST_SUFFIXES, BatchJob, discover_inputs, file_sha256, output_name, plan_jobs
from lifelike.batch.job import Driver, process_photo
from lifelike.batch.manifest import (MANIFEST, MANIFEST_SCHEMA, PhotoSummary, append_manifest, outputs_complete, read_manifest,
                                     remove_stale_staging)
from lifelike.batch.run import EXIT_SOME_FAILED, BatchProgress, BatchReport, run_batch

__all__ = [
    "IMAGE_SUFFIXES", "LIST_SUFFIXES", "BACKENDS", "MANIFEST", "MANIFEST_SCHEMA", "EXIT_SOME_FAILED",
    "BatchJob", "Driver", "PhotoSummary", "BatchProgress", "BatchReport", "discover_inputs", "output_name",
    "plan_jobs", "file_sha256", "process_photo", "append_manifest", "read_manifest",
    "outputs_complete", "remove_stale_staging", "run_batch",
]
