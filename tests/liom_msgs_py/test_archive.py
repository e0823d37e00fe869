"""Checkpoint archives: exact round trips, atomic replacement, and refusal of anything else."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from liom_msgs_py.archive import ArchiveError, read_archive, write_archive


def sample_arrays() -> dict[str, np.ndarray[Any, Any]]:
    rng = np.random.default_rng(0)
    return {
        'weights': rng.normal(size=(4, 3)).astype(np.float32),
        'steps': rng.integers(-(2**40), 2**40, size=7, dtype=np.int64),
        'codes': rng.integers(0, 256, size=(2, 5), dtype=np.uint8),
        'scalar': np.asarray(2.5, np.float32),
    }


METADATA: dict[str, Any] = {
    'config': {'latent_dim': 8, 'action_sizes': [5, 5], 'local_inputs': {'reward': False}},
    'version': 12,
    'learning_rate': 0.0003,
    'note': 'unicode ✓',
    'missing': None,
}


class Trap:
    """Unpickling this object creates ``marker``: proof that a loader ran pickled code."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, tuple[Path]]:
        return Path.touch, (self.marker,)


def test_round_trip_is_bit_identical(tmp_path):
    path = tmp_path / 'model.npz'
    arrays = sample_arrays()
    write_archive(path, 'liom-test', arrays, METADATA)
    loaded, metadata = read_archive(path, 'liom-test')
    assert sorted(loaded) == sorted(arrays)
    for name, array in arrays.items():
        assert loaded[name].dtype == array.dtype, name
        assert loaded[name].shape == array.shape, name
        assert np.array_equal(loaded[name], array), name
    assert metadata == METADATA


def test_writing_creates_missing_directories(tmp_path):
    path = tmp_path / 'a' / 'b' / 'model.npz'
    write_archive(path, 'k', {'x': np.arange(3, dtype=np.float32)}, {})
    arrays, metadata = read_archive(path, 'k')
    np.testing.assert_array_equal(arrays['x'], [0, 1, 2])
    assert metadata == {}


def test_wrong_kind_is_refused(tmp_path):
    path = tmp_path / 'model.npz'
    write_archive(path, 'liom-execution', sample_arrays(), METADATA)
    with pytest.raises(ArchiveError, match=r"is a 'liom-execution' checkpoint, expected 'liom-training'"):
        read_archive(path, 'liom-training')


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(ArchiveError, match='no such checkpoint file'):
        read_archive(tmp_path / 'absent.npz', 'k')


def test_directory_is_refused(tmp_path):
    with pytest.raises(ArchiveError, match='no such checkpoint file'):
        read_archive(tmp_path, 'k')


@pytest.mark.parametrize('content', [b'garbage\n', np.random.default_rng(1).bytes(4096)])
def test_random_bytes_are_refused_without_advice_to_unpickle(tmp_path, content):
    path = tmp_path / 'noise.npz'
    path.write_bytes(content)
    with pytest.raises(ArchiveError, match='not a readable checkpoint') as refused:
        read_archive(path, 'k')
    assert 'pickle' not in str(refused.value)


@pytest.mark.parametrize('keep', [0.0, 0.01, 0.5, 0.9, 0.999])
def test_truncated_archive_is_refused(tmp_path, keep):
    path = tmp_path / 'model.npz'
    write_archive(path, 'k', sample_arrays(), METADATA)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(ArchiveError, match='not a readable checkpoint'):
        read_archive(path, 'k')


def test_plain_npy_file_is_refused(tmp_path):
    # A single .npy array is a NumPy file but not an archive.
    path = tmp_path / 'model.npz'
    with path.open('wb') as stream:
        np.save(stream, np.arange(5, dtype=np.float32))
    with pytest.raises(ArchiveError):
        read_archive(path, 'k')


def real_metadata_entry(tmp_path: Path, kind: str = 'k') -> np.ndarray[Any, Any]:
    source = tmp_path / 'real.npz'
    write_archive(source, kind, {'x': np.zeros(2, np.float32)}, METADATA)
    with np.load(source, allow_pickle=False) as archive:
        entry: np.ndarray[Any, Any] = archive['__metadata__']
    return entry


def write_object_archive(path: Path, marker: Path, metadata: np.ndarray[Any, Any]) -> None:
    objects = np.empty(1, dtype=object)
    objects[0] = Trap(marker)
    with path.open('wb') as stream:
        np.savez(stream, allow_pickle=True, weights=objects, __metadata__=metadata)


def test_object_arrays_are_refused_without_unpickling(tmp_path):
    path = tmp_path / 'evil.npz'
    marker = tmp_path / 'unpickled'
    write_object_archive(path, marker, real_metadata_entry(tmp_path))
    with pytest.raises(ArchiveError, match='not a readable checkpoint'):
        read_archive(path, 'k')
    assert not marker.exists()


def test_the_object_archive_really_runs_code_when_unpickled(tmp_path):
    # Control for the test above: the trap works, so its absence there means no unpickling.
    path = tmp_path / 'evil.npz'
    marker = tmp_path / 'unpickled'
    write_object_archive(path, marker, real_metadata_entry(tmp_path))
    with np.load(path, allow_pickle=True) as archive:
        archive['weights']
    assert marker.exists()


def test_npz_without_metadata_is_refused(tmp_path):
    path = tmp_path / 'plain.npz'
    np.savez(path, weights=np.zeros(3, np.float32))
    with pytest.raises(ArchiveError, match='no readable metadata'):
        read_archive(path, 'k')


@pytest.mark.parametrize(
    'header',
    [b'not json', b'[1, 2]', b'{"format": "other", "kind": "k", "metadata": {}}', b'\xff\xfe'],
)
def test_npz_with_foreign_metadata_is_refused(tmp_path, header):
    path = tmp_path / 'foreign.npz'
    np.savez(path, weights=np.zeros(3, np.float32), __metadata__=np.frombuffer(header, np.uint8))
    with pytest.raises(ArchiveError, match='not a LIOM checkpoint'):
        read_archive(path, 'k')


def test_writing_over_an_archive_replaces_it_and_leaves_no_temporary_files(tmp_path):
    path = tmp_path / 'model.npz'
    write_archive(path, 'old', sample_arrays(), {'version': 1})
    new_arrays = {'only': np.full((2, 2), 7, np.int64)}
    write_archive(path, 'new', new_arrays, {'version': 2})
    arrays, metadata = read_archive(path, 'new')
    assert list(arrays) == ['only']
    np.testing.assert_array_equal(arrays['only'], new_arrays['only'])
    assert metadata == {'version': 2}
    assert [p.name for p in tmp_path.iterdir()] == ['model.npz']


def test_failed_write_keeps_the_previous_archive(tmp_path):
    path = tmp_path / 'model.npz'
    write_archive(path, 'k', sample_arrays(), {'version': 1})
    with pytest.raises(TypeError):
        write_archive(path, 'k', sample_arrays(), {'version': object()})
    _, metadata = read_archive(path, 'k')
    assert metadata == {'version': 1}
    assert [p.name for p in tmp_path.iterdir()] == ['model.npz']


def test_reserved_array_name_is_rejected(tmp_path):
    path = tmp_path / 'model.npz'
    with pytest.raises(ValueError, match="array name '__metadata__' is reserved"):
        write_archive(path, 'k', {'__metadata__': np.zeros(2, np.uint8)}, {})
    assert list(tmp_path.iterdir()) == []


def test_archive_error_is_a_value_error():
    assert issubclass(ArchiveError, ValueError)
