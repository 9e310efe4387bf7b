"""Dataset readers: each turns one on-disk layout into validated :class:`~acvg_rl.data.episode.Episode` s.

Every reader is ``reader(root) -> Iterator[Episode]``, yields an episode only once all of it has been
read and checked, raises :class:`~acvg_rl.data.errors.DataError` (naming the file) on bad input and
never drops short episodes (the dataset builder does that). Each module's docstring documents its layout.
"""

from collections.abc import Callable, Iterator

from acvg_rl.data.episode import Episode
from acvg_rl.data.readers.npz import read_npz
from acvg_rl.data.readers.png_csv import read_png_csv
from acvg_rl.data.readers.roam_raw import read_roam_raw, read_roam_raw_sequences
from acvg_rl.data.readers.roam_tfrecord import read_roam_tfrecord, read_roam_tfrecord_records
from acvg_rl.data.readers.tensor_proto import parse_tensor_proto
from acvg_rl.data.readers.tfrecord import iter_tfrecord, parse_example

#: Format name (as the build CLI spells it) -> reader.
READERS: dict[str, Callable[..., Iterator[Episode]]] = {
    "roam-tfrecord": read_roam_tfrecord,
    "roam-raw": read_roam_raw,
    "npz": read_npz,
    "png-csv": read_png_csv,
}

__all__ = [
    "READERS",
    "iter_tfrecord",
    "parse_example",
    "parse_tensor_proto",
    "read_npz",
    "read_png_csv",
    "read_roam_raw",
    "read_roam_raw_sequences",
    "read_roam_tfrecord",
    "read_roam_tfrecord_records",
]
