"""Compressing whole HDF5 chunks off the main thread, for the writer of large swarms.

HDF5 compresses a chunk while the writing thread waits: at 10^5 chains a second of positions
and statuses takes about 0.2 s, which would stall a 20 Hz loop once a second. For such sizes
the writer hands a full time-chunk to ``ChunkCompressor``, which applies the file's own filters
(shuffle, then deflate, exactly as HDF5 does) in a worker thread (zlib releases the GIL); the
writer then stores the bytes with a direct chunk write. No h5py here: only numpy and zlib.
"""

from __future__ import annotations

import zlib
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np


def encode_chunks(block: np.ndarray, chunks: tuple[int, ...], fill, level: int
                  ) -> list[tuple[tuple[int, ...], bytes]]:
    """(offset within the block, filtered bytes) of every chunk of a block one chunk long in
    time; chunks at the particle end are padded with the fill value, as HDF5 stores them."""
    out = []
    across = chunks[1] if block.ndim > 1 and len(chunks) > 1 else None
    starts = range(0, block.shape[1], across) if across else [None]
    for p0 in starts:
        if p0 is None:
            part, offset = block, (0,) * block.ndim
        else:
            part = block[:, p0:p0 + across]
            offset = (0, p0) + (0,) * (block.ndim - 2)
        if part.shape != chunks:
            padded = np.full(chunks, fill, dtype=block.dtype)
            padded[tuple(slice(0, s) for s in part.shape)] = part
            part = padded
        raw = np.ascontiguousarray(part)
        size = raw.dtype.itemsize
        shuffled = raw.view(np.uint8).reshape(-1, size).T.tobytes() if size > 1 else raw.tobytes()
        out.append((offset, zlib.compress(shuffled, level)))
    return out


class ChunkCompressor:
    """One worker thread that encodes the chunks of one time-chunk of every dataset."""

    def __init__(self):
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="swarm-log")

    def submit(self, blocks: dict[str, np.ndarray], layout: dict[str, tuple], level: int
               ) -> Future:
        """blocks: name -> array (copied by the caller); layout: name -> (chunks, fill)."""
        def work():
            return {name: encode_chunks(b, layout[name][0], layout[name][1], level)
                    for name, b in blocks.items()}
        return self._pool.submit(work)

    def shutdown(self) -> None:
        self._pool.shutdown(wait=True)
