"""Checkpoint files: named arrays plus JSON metadata in one NumPy ``.npz``, written atomically.

Loading never unpickles: arrays are read with ``allow_pickle=False`` and the metadata is JSON, so
a checkpoint from a user or the network cannot run code. A write goes to a temporary file in the
same directory, is flushed to disk and then renamed over the target, so a crash mid-write leaves
the previous checkpoint intact.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ['ArchiveError', 'read_archive', 'write_archive']

_METADATA = '__metadata__'
_FORMAT = 'liom-archive'


class ArchiveError(ValueError):
    """A checkpoint file is missing, unreadable, of another kind, or does not fit the model."""


def write_archive(
    path: Path, kind: str, arrays: Mapping[str, NDArray[Any]], metadata: Mapping[str, Any]
) -> None:
    """Atomically write ``arrays`` and JSON-serialisable ``metadata`` as a ``kind`` archive."""
    if _METADATA in arrays:
        msg = f'array name {_METADATA!r} is reserved'
        raise ValueError(msg)
    header = json.dumps({'format': _FORMAT, 'kind': kind, 'metadata': dict(metadata)}, sort_keys=True)
    payload = {**arrays, _METADATA: np.frombuffer(header.encode(), dtype=np.uint8)}
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    try:
        with temporary.open('wb') as stream:
            np.savez(stream, allow_pickle=False, **payload)
            stream.flush()
            os.fsync(stream.fileno())
        temporary.replace(path)
    finally:
        temporary.unlink(missing_ok=True)


def read_archive(path: Path, kind: str) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """Read a ``kind`` archive: its arrays and its metadata.

    Raises:
        ArchiveError: The file does not exist, is not a LIOM archive (or is damaged), or holds
            another kind of archive.
    """
    if not path.is_file():
        msg = f'{path}: no such checkpoint file'
        raise ArchiveError(msg)
    arrays: dict[str, NDArray[Any]] | None = None
    try:
        loaded = np.load(path, allow_pickle=False)
        if isinstance(loaded, np.lib.npyio.NpzFile):
            with loaded as archive:
                arrays = {name: archive[name] for name in archive.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as error:
        # NumPy's own message for a non-archive suggests loading it with pickle, which a
        # checkpoint loader must never do: say what the file is not, in our words.
        reason = 'not an .npz archive' if 'pickle' in str(error) else f'{type(error).__name__}: {error}'
        msg = f'{path}: not a readable checkpoint ({reason}); is it truncated or another kind of file?'
        raise ArchiveError(msg) from error
    if arrays is None:
        msg = f'{path}: not a LIOM checkpoint (a single array, not an archive)'
        raise ArchiveError(msg)
    try:
        header = json.loads(arrays.pop(_METADATA).tobytes().decode())
    except (KeyError, UnicodeDecodeError, json.JSONDecodeError) as error:
        msg = f'{path}: not a LIOM checkpoint (no readable metadata)'
        raise ArchiveError(msg) from error
    if not isinstance(header, dict) or header.get('format') != _FORMAT:
        msg = f'{path}: not a LIOM checkpoint'
        raise ArchiveError(msg)
    if header.get('kind') != kind:
        msg = f'{path}: is a {header.get("kind")!r} checkpoint, expected {kind!r}'
        raise ArchiveError(msg)
    return arrays, dict(header['metadata'])
