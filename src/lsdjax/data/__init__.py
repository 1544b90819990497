"""Test recordings: reading, checking and writing the exchange format.

``lsdjax.data`` reads and writes datasets in the format of
``shared/DATA_FORMAT.md`` (``format = "lsd-recordings/1"``) and prepares
measured signals.  It knows nothing of JAX or the physics: it hands numpy
float64 arrays in immutable records upward.

Reading and writing
    :func:`load_dataset`, :func:`write_dataset`, :func:`load_truth`
Records
    :class:`Dataset`, :class:`QuasiStaticTest`, :class:`DropTest`
Errors
    :class:`RecordingError` (every fault of a dataset), :class:`PrepError`
Noise model
    :func:`estimate_noise`, :class:`ChannelNoise`, :func:`free_fall_end_s`, :func:`free_fall_mask`, :func:`noise_rms`, :func:`long_run_covariance`, :func:`series_covariance`;
    transducer zeros :func:`free_fall_offsets`, :func:`remove_offsets`, :class:`Offset`; force gains
    :class:`Gain`, :func:`remove_gains`
Signal preparation
    :func:`savgol_stroke_velocity`, :func:`rrms`, :func:`residual_table`,
    :func:`format_residual_table`, :class:`ResidualRow`
Importing rig exports
    :func:`import_raw` (a mapping file turns raw CSV files into a dataset),
    :class:`ImportMapError`, :class:`ImportResult`; see ``docs/data_import.md``
Command line
    ``python -m lsdjax.data check DIR``,
    ``python -m lsdjax.data import RAW --map MAP.toml --out DIR``
"""

from ._errors import PrepError, RecordingError
from ._import import ImportMapError, ImportResult, import_raw
from ._offsets import Gain, Offset, free_fall_offsets, remove_gains, remove_offsets
from ._noise import MAX_ORDER, ChannelNoise, estimate_noise, free_fall_end_s, free_fall_mask, long_run_covariance, noise_rms, series_covariance
from ._prep import (
    ResidualRow,
    format_residual_table,
    residual_table,
    rrms,
    savgol_stroke_velocity,
)
from ._reader import load_dataset, load_truth
from ._records import FORMAT, Dataset, DropTest, QuasiStaticTest
from ._summary import summarize_dataset
from ._writer import check_target, write_dataset

__all__ = [
    "FORMAT",
    "ChannelNoise",
    "Offset",
    "free_fall_offsets",
    "remove_offsets",
    "Gain",
    "remove_gains",
    "MAX_ORDER",
    "estimate_noise",
    "free_fall_end_s",
    "free_fall_mask",
    "long_run_covariance",
    "series_covariance",
    "noise_rms",
    "Dataset",
    "DropTest",
    "ImportMapError",
    "ImportResult",
    "PrepError",
    "QuasiStaticTest",
    "RecordingError",
    "check_target",
    "ResidualRow",
    "format_residual_table",
    "import_raw",
    "load_dataset",
    "load_truth",
    "residual_table",
    "rrms",
    "savgol_stroke_velocity",
    "summarize_dataset",
    "write_dataset",
]
