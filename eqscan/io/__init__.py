"""Results on disk: atomic self-describing HDF5 files, provenance, resumable checkpoints."""

from eqscan.io.checkpoint import (CheckpointError, ChunkStore, config_fingerprint,
                                  partial_path, run_chunks)
from eqscan.io.hdf5 import (atomic_h5, flag_meanings, make_dimension, read_config, read_group,
                            read_json_attr, set_attrs, write_array, write_config,
                            write_json_attr, write_mask, write_table)
from eqscan.io.provenance import provenance, write_provenance

__all__ = ["CheckpointError", "ChunkStore", "atomic_h5", "config_fingerprint", "flag_meanings",
           "make_dimension", "partial_path", "provenance", "read_config", "read_group",
           "read_json_attr", "run_chunks", "set_attrs", "write_array", "write_config",
           "write_json_attr", "write_mask", "write_provenance", "write_table"]
