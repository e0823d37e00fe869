"""The ModelUpdate checksum, defined once for the trainer that writes it and the agent that checks it."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

__all__ = ['model_checksum']


def model_checksum(tensors: Mapping[str, NDArray[np.float32]]) -> str:
    """Return the SHA-256 hex digest of named tensors, in their mapping order.

    Each tensor contributes its UTF-8 name, a NUL byte, its shape as little-endian uint32 values
    and its data as little-endian float32 values, so a change of name, order, shape or any value
    changes the digest.

    Args:
        tensors: Tensor name to array; arrays are converted to float32.

    """
    digest = hashlib.sha256()
    for name, value in tensors.items():
        array = np.ascontiguousarray(value, dtype='<f4')
        digest.update(name.encode('utf-8'))
        digest.update(b'\0')
        digest.update(np.asarray(array.shape, dtype='<u4').tobytes())
        digest.update(array.tobytes())
    return digest.hexdigest()
