"""Demonstration data: the on-disk trajectory format, its importers, and the view policies train on.

* :mod:`camp.data.trajectory`: the one on-disk format (ManiSkill's trajectory layout):
  :class:`Episode`, :class:`Dataset`, :class:`DatasetWriter`, :func:`load_dataset`.
* :mod:`camp.data.zarr_import`: Diffusion Policy's zarr replay buffers.
* :mod:`camp.data.normalize`: the per-dimension normalization stored with a policy.
* :mod:`camp.data.flat`: a dataset as the flat per-step tensors a policy trains on.

This package imports the format only (h5py, numpy); the torch-based modules load on use.
"""

from camp.data.trajectory import (FORMAT_NAME, FORMAT_VERSION, READABLE_VERSIONS, Dataset,
                                  DatasetError, DatasetWriter, Episode, json_path_for,
                                  load_dataset, read_meta, stack_steps, versions)
from camp.data.zarr_import import import_diffusion_policy_zarr

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "READABLE_VERSIONS", "Dataset", "DatasetError",
           "DatasetWriter", "Episode", "import_diffusion_policy_zarr", "json_path_for",
           "load_dataset", "read_meta", "stack_steps", "versions"]
